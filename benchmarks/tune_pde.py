"""Hand-tune PDE's fixed rates on the quadruped: a crossover x mutation grid in one compiled study.

PDE's fixed rates live in its genomes' delta and eta (children keep their main parent's), so the
whole grid is one PDE group: its seeds are the grid points x the tuning seeds, each lane's
genomes get that grid point's rates after init, and lanes of the same seed start from the same
genomes and keys. All lanes are evaluated together each generation. The score of a pair is the
mean over seeds and architectures of the final best f1 (the thesis compares algorithms on f1);
the JSON keeps every run's value so the choice can be checked.

  python -m benchmarks.tune_pde --out benchmarks/results/tune_pde_cpu.json
"""

import argparse
import itertools
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.loop import study_config
from benchmarks.throughput import emit, header
from evoloco import creature, physics, study


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--crossover", type=float, nargs="+", default=[0.1, 0.5, 0.9])
    parser.add_argument("--mutation", type=float, nargs="+", default=[0.01, 0.05, 0.2])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--architectures", nargs="+", default=["NNType0", "NNType3"])
    parser.add_argument("--population", type=int, default=20)
    parser.add_argument("--generations", type=int, default=8)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--num-hidden", type=int, default=15)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    grid = list(itertools.product(args.crossover, args.mutation))
    config = study_config(
        creature.QuadrupedSpec(),
        physics.Settings(),
        args.population,
        tuple(range(args.seeds)) * len(grid),  # lane (grid point, seed), seed-minor
        args.steps,
        args.generations,
        args.architectures,
        ("pde",),
        args.num_hidden,
    )
    num_t, num_s = len(args.architectures), args.seeds
    lane_rates = np.tile(np.repeat(np.asarray(grid, np.float32), num_s, axis=0), (num_t, 1))
    t0 = time.perf_counter()
    s = study.make_study(config)
    state = s.init()
    (pde_state,) = state.alg
    pop = pde_state.population._replace(
        delta=jnp.broadcast_to(lane_rates[:, :1], pde_state.population.delta.shape),
        eta=jnp.broadcast_to(lane_rates[:, 1:], pde_state.population.eta.shape),
    )
    state = state._replace(alg=(pde_state._replace(population=pop),))
    state, hist = s.advance(state, args.generations)
    final = study.populations(state)
    # (T, grid x seeds) -> (grid, T, seeds)
    best = np.asarray(jax.device_get(hist.best_distance))[-1, 0]
    best = best.reshape(num_t, len(grid), num_s).transpose(1, 0, 2)
    rates = np.asarray(final.delta).reshape(num_t, len(grid), num_s, -1)[0, :, 0, 0]
    assert np.allclose(rates, [c for c, _ in grid])  # the rates stayed fixed
    seconds = time.perf_counter() - t0
    rows = [
        {
            "crossover_rate": c,
            "mutation_rate": m,
            "mean_best_f1": float(best[i].mean()),
            "sd_best_f1": float(best[i].std(ddof=1)),
            "best_f1": best[i].tolist(),  # [architecture][seed]
        }
        for i, (c, m) in enumerate(grid)
    ]
    winner = max(rows, key=lambda r: r["mean_best_f1"])
    result = {
        **header("tune_pde"),
        "tuned_on": (
            f"the quadruped (QuadrupedSpec defaults), architectures {args.architectures}, "
            f"seeds 0..{args.seeds - 1}, population {args.population}, {args.generations} "
            f"generations of {args.steps} control steps, H = {args.num_hidden}; score: mean "
            "final best f1 over architectures and seeds"
        ),
        "seconds_including_compile": seconds,
        "rows": rows,
        "best": {k: winner[k] for k in ("crossover_rate", "mutation_rate", "mean_best_f1")},
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
