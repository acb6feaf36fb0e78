"""Wall time of the thesis design in one program: 4 algorithms x 4 architectures x 10 seeds,
population 30, 500 steps; compile time separately; per-generation time extrapolated to 1000.

  python -m benchmarks.study_time --impl jax --generations 5 --out results.json
"""

import argparse
import json

from benchmarks.loop import bench_loop, study_config
from benchmarks.throughput import header
from evoloco import rollout, study

ALGORITHMS = ("spann", "pde", "sde", "weighted_sum")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--impl", default="jax", choices=("jax", "warp"))
    parser.add_argument("--generations", type=int, default=5, help="timed generations")
    parser.add_argument("--population", type=int, default=30)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    config = study_config(
        *rollout.options(impl=args.impl),
        args.population,
        range(args.seeds),
        args.steps,
        args.generations,
        architectures=study.ARCHITECTURES,
        algorithms=ALGORITHMS,
    )
    timing = bench_loop(config)
    experiments = len(ALGORITHMS) * len(study.ARCHITECTURES) * args.seeds
    result = {
        **header("study_time"),
        "impl": args.impl,
        "experiments": experiments,
        "population": args.population,
        "steps": args.steps,
        "batch": experiments * args.population,
        **timing,
        "extrapolated_1000_generations_s": timing["seconds_per_generation"] * 1000,
    }
    print(json.dumps(result, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
