"""The best genomes of a run replayed in plain MuJoCo (C, float64) on the CPU (issues 20, 21).

Each experiment's best genome (best_genomes.npz of a run directory) runs one episode of the run's
length in C MuJoCo with the controller in NumPy (tests.reference.c_episode: an implementation of
the equations independent of evoloco's), from the run's own creature config. Per experiment: the
recorded f1, the f1 in C, their relative difference, and the share within 10%.

  python -m benchmarks.replay_c --run benchmarks/results/thesis_warp_h200_150gen --out replay.json
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from benchmarks.throughput import header
from evoloco import creature, rundir
from tests.reference import c_episode


def replay(run: Path, limit: int | None = None) -> dict:
    z = np.load(run / "best_genomes.npz")
    config = rundir.load_run_config(run)  # a run of any age: older keys moved (config.MOVED)
    spec = config.creature
    model = creature.build_model(spec)
    steps = config.evolution.steps
    lead = z["rho"].shape[:-1]
    names = list(z["axis_architectures"])
    rows = []
    t0 = time.perf_counter()
    for i, index in enumerate(np.ndindex(lead)):
        if limit is not None and i >= limit:
            break
        a, t, s = index
        qpos, *_, finite = c_episode(
            model,
            z["omega"][index].astype(np.float64),
            z["rho"][index],
            int(names[t][-1]),
            steps,
            spec.substeps,
        )
        c_f1 = float(np.linalg.norm(qpos[-1, :2] - qpos[0, :2])) if finite else 0.0
        recorded = float(z["distance"][index])
        rows.append(
            {
                "algorithm": str(z["axis_algorithms"][a]),
                "architecture": str(names[t]),
                "seed": int(z["axis_seeds"][s]),
                "recorded_f1": recorded,
                "c_f1": c_f1,
                "relative_difference": (c_f1 - recorded) / max(abs(recorded), 1e-12),
            }
        )
    rel = np.array([abs(r["relative_difference"]) for r in rows])
    worst = sorted(rows, key=lambda r: -abs(r["relative_difference"]))[:5]
    return {
        "run": str(run),
        "experiments": len(rows),
        "steps": steps,
        "seconds": time.perf_counter() - t0,
        "share_within_10pct": float((rel <= 0.10).mean()),
        "median_abs_relative_difference": float(np.median(rel)),
        "mean_recorded_f1": float(np.mean([r["recorded_f1"] for r in rows])),
        "mean_c_f1": float(np.mean([r["c_f1"] for r in rows])),
        "worst": worst,
        "rows": rows,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", default="benchmarks/results/thesis_warp_h200_150gen")
    parser.add_argument("--limit", type=int, default=None, help="first experiments only")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    result = {**header("replay_c"), **replay(Path(args.run), args.limit)}
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
    print(
        f"{result['experiments']} experiments: {result['share_within_10pct']:.0%} within 10% of "
        f"the recorded f1 in C; mean recorded {result['mean_recorded_f1']:.4f} m, in C "
        f"{result['mean_c_f1']:.4f} m ({result['seconds']:.0f} s)"
    )
    for r in result["worst"]:
        print(f"  {r}")
    return result


if __name__ == "__main__":
    main()
