"""The full loop: SPANN generations (selection, variation, simulation, bookkeeping) against
`evaluate` alone at the same batch, and the latency of a generation at the thesis's own scale.

Each shape POPxEXPERIMENTS is one study of EXPERIMENTS SPANN experiments (NNType3, seeds
0..E-1) of POP creatures each, so its batch is POP x E creatures per generation:
  30x1      one thesis experiment: bound by the latency of a control step, not by throughput
  30x160    the thesis design's 4,800 creatures
  32x2048   65,536 creatures as a sweep of 2,048 experiments
  65536x1   one population of 65,536

  python -m benchmarks.loop --impl warp --shapes 30x1,30x160,32x2048 --steps 500 --out loop.json
"""

import argparse
import json
import time
import types

import jax

from benchmarks.throughput import bench_evaluate, header
from evoloco import physics, rollout, study


def study_config(
    spec,
    settings,
    population,
    seeds,
    steps,
    generations,
    architectures=("NNType3",),
    algorithms=("spann",),
    num_hidden=15,
):
    """The parts of an evoloco Config that `study.make_study` reads, for a benchmark's study."""
    return types.SimpleNamespace(
        creature=spec,
        physics=settings,
        evolution=types.SimpleNamespace(
            population=population, generations=generations, steps=steps, num_hidden=num_hidden
        ),
        study=types.SimpleNamespace(
            seeds=tuple(seeds), architectures=tuple(architectures), algorithms=tuple(algorithms)
        ),
        algorithms={},
    )


def bench_loop(config):
    """Time one study (a `study_config`): init (compile + first evaluation), advance's compile,
    then generations."""
    steps, generations = config.evolution.steps, config.evolution.generations
    s = study.make_study(config)
    t0 = time.perf_counter()
    state = jax.block_until_ready(s.init())
    init_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(s.advance(state, generations))
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, hist = jax.block_until_ready(s.advance(state, generations))
    run_s = time.perf_counter() - t0
    per_gen = run_s / generations
    plan = config.study
    batch = config.evolution.population * len(plan.seeds)
    batch *= len(plan.architectures) * len(plan.algorithms)
    return {
        "init_compile_and_run_s": init_s,
        "advance_compile_s": first_s - run_s,
        "seconds_per_generation": per_gen,
        "seconds_per_control_step": per_gen / steps,
        "env_steps_per_s": batch * steps / per_gen,
        "failed": int(hist.failed.sum()),
        "best_distance_after": float(hist.best_distance[-1].mean()),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--impl", default="jax", choices=("jax", "warp"))
    parser.add_argument("--shapes", default="30x1,30x160,32x2048", help="POPxEXPERIMENTS,...")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--generations", type=int, default=3, help="timed generations")
    parser.add_argument("--iterations", type=int, default=None, help="solver iterations")
    parser.add_argument("--deterministic", default="none", help="physics.deterministic")
    parser.add_argument("--skip-evaluate", action="store_true", help="skip evaluate alone")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    options = {"impl": args.impl, "deterministic": args.deterministic}
    if args.iterations:
        options["iterations"] = args.iterations
    spec, settings = rollout.options(**options)
    result = {
        **header("loop"),
        "impl": args.impl,
        "iterations": spec.iterations,
        "deterministic": settings.deterministic,
        "steps": args.steps,
        "rows": [],
    }
    for shape in args.shapes.split(","):
        population, experiments = (int(v) for v in shape.split("x"))
        batch = population * experiments
        row = {"population": population, "experiments": experiments, "batch": batch}
        try:
            seeds = range(experiments)
            config = study_config(spec, settings, population, seeds, args.steps, args.generations)
            row["loop"] = bench_loop(config)
            if not args.skip_evaluate:
                engine = physics.prepare(spec, settings, batch)
                ev = bench_evaluate(engine, batch, args.steps, jax.random.key(0), repeats=1)
                engine = None  # its worlds freed before the next shape's
                row["evaluate"] = ev
                row["ratio_loop_evaluate"] = row["loop"]["env_steps_per_s"] / ev["env_steps_per_s"]
        except Exception as err:
            row["error"] = f"{type(err).__name__}: {str(err)[:300]}"
        result["rows"].append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    print(f"\n{result['device']}  impl={args.impl}  steps={args.steps}")
    print(f"{'shape':>10} {'batch':>7} {'s/gen':>8} {'ms/step':>8} {'M/s loop':>9} {'ratio':>6}")
    nan = float("nan")
    for row in result["rows"]:
        lp = row.get("loop", {})
        print(
            f"{row['population']:>5}x{row['experiments']:<4} {row['batch']:>7} "
            f"{lp.get('seconds_per_generation', nan):>8.3f} "
            f"{lp.get('seconds_per_control_step', nan) * 1e3:>8.3f} "
            f"{lp.get('env_steps_per_s', nan) / 1e6:>9.3f} "
            f"{row.get('ratio_loop_evaluate', nan):>6.2f}"
            + (f"  {row['error'][:60]}" if "error" in row else "")
        )
    return result


if __name__ == "__main__":
    main()
