"""Fidelity cost: MJX against plain MuJoCo in C at several solver settings.

For each (iterations, ls_iterations[, tolerance]): Spearman rank correlation and median relative
error of the distances of random controllers (MJX evaluate vs the same controllers closed-loop in
C with a NumPy controller), and the time of that evaluate on this device. The tests hold the
default to Spearman >= 0.9; this shows where that stops being true and what each setting costs.

  python -m benchmarks.fidelity --settings 20:10,20:10:1e-5,4:10,2:4 --out results.json
"""

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from benchmarks.throughput import header, timed
from evoloco import creature, genome, physics, rollout
from tests.reference import c_episode


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--settings", default="20:10,4:10,4:4,2:4,1:4")
    parser.add_argument("--controllers", type=int, default=32)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--impl", default="jax", choices=("jax", "warp"))
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    n = args.controllers
    pop = genome.init_population(jax.random.key(1), n)
    arch = jnp.full((n,), 3, jnp.int32)
    rows = []
    c_distance = None
    for setting in args.settings.split(","):
        iterations, ls_iterations, *tol = setting.split(":")
        iterations, ls_iterations = int(iterations), int(ls_iterations)
        tolerance = float(tol[0]) if tol else 1e-8
        spec, settings = rollout.options(
            iterations=iterations, ls_iterations=ls_iterations, tolerance=tolerance, impl=args.impl
        )
        if c_distance is None:  # the C reference at this model's own (converged) defaults
            model = creature.build_model(creature.QuadrupedSpec(iterations=100, tolerance=1e-10))
            c_distance = []
            for k in range(n):
                qpos, *_ = c_episode(
                    model,
                    np.asarray(pop.omega[k], np.float64),
                    np.asarray(pop.rho[k]),
                    3,
                    args.steps,
                    spec.substeps,
                )
                c_distance.append(np.linalg.norm(qpos[-1, :2] - qpos[0, :2]))
            c_distance = np.array(c_distance)
        engine = physics.prepare(spec, settings, n)

        def run(p, engine=engine):
            return rollout._evaluate_jit(engine, p, arch, args.steps, n)

        _, run_s = timed(run, pop)
        fit = rollout._evaluate_jit(engine, pop, arch, args.steps, n)
        distance = np.asarray(fit.distance)
        row = {
            "iterations": iterations,
            "ls_iterations": ls_iterations,
            "tolerance": tolerance,
            "spearman": float(scipy.stats.spearmanr(distance, c_distance).statistic),
            "median_relative_error": float(np.median(np.abs(distance - c_distance) / c_distance)),
            "evaluate_s": run_s,
            "env_steps_per_s": n * args.steps / run_s,
            "failed": int(fit.failed.sum()),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    result = {
        **header("fidelity"),
        "controllers": n,
        "steps": args.steps,
        "reference": "plain MuJoCo in C, float64, Newton 100 iterations, tolerance 1e-10",
        "rows": rows,
    }
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
