"""Fidelity of coarser physics steps, in plain MuJoCo (C), against a fine reference.

A control step is 20 ms; it can be simulated as 4 steps of 5 ms (the default), 2 of 10 ms, and so
on. Fewer, longer steps cut the sequential chain of a study, but change the physics. Contact
makes 500-step distances chaotic, so each setting is judged against a fine reference (1 ms x 20,
Newton 100 iterations) by the Spearman rank correlation and the median relative error of f1 over
random NNType3 controllers, next to the chaos floor (0.5 ms x 40 against the same reference).
Both N(0,1) weights and the same weights x20 (extreme controllers) are used.

  python -m benchmarks.timestep --controllers 64 --steps 500 --out timestep_cpu.json
"""

import argparse
import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import scipy.stats

from benchmarks.throughput import header
from evoloco import creature
from tests.reference import c_episode

REFERENCE = (0.001, 20, 100)  # timestep, substeps, iterations
SETTINGS = [
    (0.0005, 40, 100),
    (0.005, 4, 20),
    (0.02 / 3, 3, 20),
    (0.01, 2, 20),
    (0.02, 1, 20),
    (0.005, 4, 4),
]


def distances(setting, omegas, rhos, steps):
    """f1 of each controller under one (timestep, substeps, iterations) setting: (N,), finite."""
    timestep, substeps, iterations = setting
    spec = creature.QuadrupedSpec(
        timestep=timestep,
        substeps=substeps,
        iterations=iterations,
        tolerance=1e-10 if iterations >= 100 else 1e-8,
    )
    model = creature.build_model(spec)
    out, finite = [], []
    for omega, rho in zip(omegas, rhos, strict=True):
        qpos, _, _, _, ok = c_episode(model, omega, rho, 3, steps, substeps)
        out.append(np.linalg.norm(qpos[-1, :2] - qpos[0, :2]))
        finite.append(bool(ok))
    return np.array(out), np.array(finite)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--controllers", type=int, default=64)
    parser.add_argument("--steps", type=int, default=500, help="control steps of 20 ms")
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    h = 15
    omegas = rng.normal(size=(args.controllers, 1 + 12 + h, h + 8))
    rhos = (rng.random((args.controllers, h)) < 0.5).astype(np.float64)
    result = {
        **header("timestep"),
        "controllers": args.controllers,
        "steps": args.steps,
        "reference": {
            "timestep": REFERENCE[0],
            "substeps": REFERENCE[1],
            "iterations": REFERENCE[2],
        },
        "rows": [],
    }
    jobs = [(scale, s) for scale in (1.0, 20.0) for s in [REFERENCE, *SETTINGS]]
    spawn = multiprocessing.get_context("spawn")  # the parent has imported JAX: no fork
    with ProcessPoolExecutor(args.workers, mp_context=spawn) as pool:
        futures = [pool.submit(distances, s, omegas * scale, rhos, args.steps) for scale, s in jobs]
        found = {job: f.result() for job, f in zip(jobs, futures, strict=True)}
    for scale in (1.0, 20.0):
        ref, _ = found[(scale, REFERENCE)]
        for s in SETTINGS:
            d, finite = found[(scale, s)]
            row = {
                "weight_scale": scale,
                "timestep": s[0],
                "substeps": s[1],
                "iterations": s[2],
                "spearman": float(scipy.stats.spearmanr(d, ref).statistic),
                "median_relative_error": float(np.median(np.abs(d - ref) / ref)),
                "all_finite": bool(finite.all()),
                "median_distance_m": float(np.median(d)),
            }
            result["rows"].append(row)
            print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
