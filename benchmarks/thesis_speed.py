"""Seconds per generation of the thesis design (configs/thesis.yaml) on this machine, and how busy
its cores are: for each generation, wall time, the process's CPU time (all its threads) over the
wall time, and the load average. Generation 0 (init: compile and first evaluation) is timed apart.

The study is built as `evoloco study thesis` builds it (the same config, the same programs), one
generation per device call. Each setting named in --max-batch runs in turn; the state after the
generations is hashed, so settings that must give the same bits can be checked to.

  python -m benchmarks.thesis_speed --generations 2 --max-batch 128,4800 \
      --out benchmarks/results/thesis_speed_c_cpu.json
"""

from __future__ import annotations

import argparse
import hashlib
import os
import time

import jax
import numpy as np

from benchmarks.throughput import emit, header
from evoloco import study
from evoloco.config import load_config


def state_hash(state) -> str:
    """sha256 of every leaf of a study state (the bits of the populations, objectives, rates)."""
    digest = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(jax.device_get(state)):
        digest.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
    return digest.hexdigest()


def timed(fn):
    """(result, wall seconds, process CPU seconds, load average before, load average after)."""
    load0, cpu0, t0 = os.getloadavg()[0], time.process_time(), time.perf_counter()
    out = jax.block_until_ready(fn())
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return out, wall, cpu, load0, os.getloadavg()[0]


def measure(overrides: list[str], generations: int, max_batch: int | None) -> dict:
    config = load_config("thesis", overrides)
    s = study.make_study(config, max_batch=max_batch)
    state, wall, cpu, load0, load1 = timed(s.init)
    row = {
        "max_batch": max_batch,
        "generation_0": {"wall_s": wall, "cpu_s": cpu, "cores": cpu / wall, "load": [load0, load1]},
        "generations": [],
    }
    for g in range(generations):
        (state, _), wall, cpu, load0, load1 = timed(lambda state=state: s.advance(state, 1))
        entry = {"generation": g + 1, "wall_s": wall, "cpu_s": cpu, "cores": cpu / wall}
        row["generations"].append({**entry, "load": [load0, load1]})
        print(
            f"max_batch {max_batch}: generation {g + 1}: {wall:.1f} s, {cpu / wall:.2f} cores, "
            f"load {load0:.2f}-{load1:.2f}",
            flush=True,
        )
    later = row["generations"][1:] or row["generations"]  # the first includes advance's compile
    row["seconds_per_generation"] = float(np.mean([g["wall_s"] for g in later]))
    row["cores_busy"] = float(np.mean([g["cores"] for g in later]))
    row["state_sha256"] = state_hash(state)
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--generations", type=int, default=2, help="timed generations after 0")
    parser.add_argument(
        "--max-batch", default="default", help="comma-separated run.max_batch values ('default')"
    )
    parser.add_argument("--set", action="append", default=[], help="config override KEY=VALUE")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    overrides = ["creature.impl=c", *args.set]
    result = {**header("thesis_speed"), "overrides": overrides, "cpus": os.cpu_count(), "rows": []}
    for value in args.max_batch.split(","):
        max_batch = None if value == "default" else int(value)
        result["rows"].append(measure(overrides, args.generations, max_batch))
    hashes = {row["state_sha256"] for row in result["rows"]}
    result["same_bits_across_settings"] = len(hashes) == 1
    emit(result, args.out)
    return result


if __name__ == "__main__":
    main()
