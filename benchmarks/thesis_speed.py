"""Seconds per generation of the thesis design (configs/thesis.yaml) on this machine, and how busy
its cores are: for each generation, wall time, the process's CPU time (all its threads) over the
wall time, and the load average. Generation 0 (init: compile and first evaluation) is timed apart.

The study is built as `evoloco study thesis` builds it (the same config, the same programs), one
generation per device call. Each setting named in --max-batch runs in turn; the state after the
generations is hashed, so settings that must give the same bits can be checked to.

  python -m benchmarks.thesis_speed --generations 2 --max-batch 128,4800 \
      --out benchmarks/results/thesis_speed_c_cpu.json

With --watch RUN_DIR it measures a run in progress instead (benchmarks/thesis_cpu.sh's, whose pid
is in RUN_DIR/run.pid): the wall time of each of its next --generations generations (a line of
metrics.jsonl each, at run.chunk 1) and the CPU time its process used meanwhile (/proc).

  python -m benchmarks.thesis_speed --watch benchmarks/results/thesis_c --generations 2 \
      --out benchmarks/results/thesis_speed_c_cpu.json

With --from CHECKPOINT[,CHECKPOINT...] it times generations from each checkpoint of a run (the
config.yaml of --run, benchmarks/results/thesis_c by default), to see whether a generation's cost
changes as the population evolves; the checkpoints of earlier pieces come from git:

  git show de662ec:benchmarks/results/thesis_c/checkpoint.npz >/tmp/g35.npz
  python -m benchmarks.thesis_speed --from /tmp/g10.npz,/tmp/g60.npz --generations 1
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from pathlib import Path

import jax
import numpy as np
import yaml

from benchmarks.throughput import emit, header
from evoloco import rundir, study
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


def measure(
    overrides: list[str],
    generations: int,
    max_batch: int | None,
    checkpoint: Path | None = None,
    run_dir: Path | None = None,
) -> dict:
    """Generation 0 (init) and `generations` more, timed; from `checkpoint`'s state instead of
    init where one is named (its run's config.yaml in run_dir, `overrides` unused)."""
    if checkpoint is None:
        config = load_config("thesis", overrides)
        s = study.make_study(config, max_batch=max_batch)
        state, wall, cpu, load0, load1 = timed(s.init)
        row = {"max_batch": max_batch}
        row["generation_0"] = {"wall_s": wall, "cpu_s": cpu, "cores": cpu / wall}
        row["generation_0"]["load"] = [load0, load1]
    else:
        config = rundir.load_run_config(run_dir)
        s = study.make_study(config, max_batch=max_batch or config.run.max_batch)
        state, _ = rundir.load_checkpoint(checkpoint, jax.eval_shape(s.init), config)
        start = int(jax.device_get(state.generation).max())
        row = {"max_batch": max_batch or config.run.max_batch, "from_generation": start}
    row["generations"] = []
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


def process_cpu_seconds(pid: int) -> float:
    """utime + stime of a process, all its threads (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def watch(run_dir: Path, generations: int, poll: float = 0.2) -> dict:
    """The next `generations` generations of the run in run_dir, timed from outside its process."""
    pid = int((run_dir / "run.pid").read_text())
    metrics = run_dir / "metrics.jsonl"

    def lines() -> int:
        return len(metrics.read_text().splitlines()) if metrics.exists() else 0

    seen = lines()
    while lines() == seen:  # the generation in progress when the watch began is not timed
        time.sleep(poll)
    row = {"pid": pid, "generations": []}
    for _ in range(generations):
        seen, load0 = lines(), os.getloadavg()[0]
        t0, cpu0 = time.perf_counter(), process_cpu_seconds(pid)
        while lines() == seen:
            time.sleep(poll)
        wall, cpu = time.perf_counter() - t0, process_cpu_seconds(pid) - cpu0
        last = json.loads(metrics.read_text().splitlines()[-1])
        entry = {
            "generation": last["generation"],
            "wall_s": wall,
            "cpu_s": cpu,
            "cores": cpu / wall,
        }
        row["generations"].append({**entry, "load": [load0, os.getloadavg()[0]]})
        print(
            f"generation {last['generation']}: {wall:.1f} s, {cpu / wall:.2f} cores, load "
            f"{load0:.2f}-{os.getloadavg()[0]:.2f}",
            flush=True,
        )
    row["max_batch"] = yaml.safe_load((run_dir / "config.yaml").read_text())["run"]["max_batch"]
    row["seconds_per_generation"] = float(np.mean([g["wall_s"] for g in row["generations"]]))
    row["cores_busy"] = float(np.mean([g["cores"] for g in row["generations"]]))
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--generations", type=int, default=2, help="timed generations after 0")
    parser.add_argument(
        "--max-batch", default="default", help="comma-separated run.max_batch values ('default')"
    )
    parser.add_argument("--set", action="append", default=[], help="config override KEY=VALUE")
    parser.add_argument("--watch", type=Path, default=None, help="a run directory in progress")
    parser.add_argument("--from", dest="checkpoints", default=None, help="checkpoints, commas")
    parser.add_argument("--run", type=Path, default=Path("benchmarks/results/thesis_c"))
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.watch is not None:
        result = {**header("thesis_speed"), "watched": args.watch.name, "cpus": os.cpu_count()}
        result["rows"] = [watch(args.watch, args.generations)]
        emit(result, args.out)
        return result
    if args.checkpoints is not None:
        result = {**header("thesis_speed"), "run": args.run.name, "cpus": os.cpu_count()}
        result["rows"] = [
            {"checkpoint": path, **measure([], args.generations, None, Path(path), args.run)}
            for path in args.checkpoints.split(",")
        ]
        emit(result, args.out)
        return result
    overrides = ["physics.impl=c", *args.set]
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
