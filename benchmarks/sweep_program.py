"""Issue 37's CPU targets: a sweep of runtime values as one compiled program, and compiles per
shape.

1. A 4-point sweep of PDE's crossover rate at the quick size: the points run side by side in one
   program (runner.run_group). Target: one compile in all, and the sweep's wall time within
   1.3 x (one point's evolve time x 4 + one compile), both measured here on one point alone.
2. A population sweep of 3 sizes whose generations are no multiple of run.chunk: each size
   compiles generation 0 and one chunk program (its last, shorter chunk masked), not a second one
   for the remainder.

Every run is made as `evoloco study` makes a sweep's (rundir.create_sweep), in a temporary folder;
what was compiled and reused is counted from the run's own log lines.

  python -m benchmarks.sweep_program --out benchmarks/results/sweep_program_cpu.json
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

from benchmarks.throughput import emit, header
from evoloco import config as cfg
from evoloco import rundir, runner

RATES = [0.1, 0.3, 0.6, 0.9]
POPULATIONS = [10, 20, 30]
RUN = ["run.video=false", "run.plots=false", "run.progress=false", "run.checkpoint_every=0"]


class Lines(logging.Handler):
    """The evoloco log lines of a block."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())

    def __enter__(self) -> Lines:
        logging.getLogger("evoloco").addHandler(self)
        return self

    def __exit__(self, *exc) -> None:
        logging.getLogger("evoloco").removeHandler(self)


def counts(lines: list[str]) -> dict:
    """Programs compiled and reused, and the seconds of each compile, from a run's log lines."""
    compiled = [ln for ln in lines if ln.startswith("compiled ")]
    return {
        "programs_compiled": len(compiled),
        "programs_reused": sum(ln.startswith("reusing ") for ln in lines),
        "compile_lines": compiled,
        "compile_s": sum(float(ln.split(" in ")[-1].split(" s")[0]) for ln in compiled),
    }


def sweep(parent: Path, base: list[str], axis: str, values: list) -> list[runner.Point]:
    """The sweep's run directories, as `evoloco study` makes them."""
    points = cfg.load_sweep("quick", base + RUN + [f"sweep.{axis}={values}"])
    points = [
        (label, cfg.replace(c, run={"out_dir": str(parent), "name": label})) for label, c in points
    ]
    rundir.create_sweep(parent, points, runner.versions())
    return [runner.Point(c, parent / label) for label, c in points]


def run_sweep(points: list[runner.Point]) -> tuple[list, float, dict]:
    """The sweep's programs (runner.sweep_groups), its wall seconds, and what its log counts."""
    groups = runner.sweep_groups(points)
    with Lines() as log:
        t0 = time.perf_counter()
        for group in groups:
            runner.run_group(group)
        wall = time.perf_counter() - t0
    return groups, wall, counts(log.lines)


def rate_sweep(work: Path) -> dict:
    base = ["study.algorithms=[pde]"]
    one = cfg.load_config("quick", base + RUN + [f"algorithms.pde.crossover_rate={RATES[0]}"])
    with Lines() as log:
        t0 = time.perf_counter()
        runner.run(one, work / "one")
        alone_s = time.perf_counter() - t0
    alone = counts(log.lines)
    evolve_s = alone_s - alone["compile_s"]
    runner.forget_programs()  # the sweep compiles its own program, as a fresh process would
    points = sweep(work / "rates", base, "algorithms.pde.crossover_rate", RATES)
    groups, sweep_s, together = run_sweep(points)
    bound = 1.3 * (len(RATES) * evolve_s + alone["compile_s"])
    return {
        "points": len(RATES),
        "programs_side_by_side": [len(g) for g in groups],
        "one_point": {"wall_s": alone_s, "evolve_s": evolve_s, **alone},
        "sweep": {"wall_s": sweep_s, **together},
        "target_s": bound,
        "within_target": sweep_s <= bound,
        "one_compile_in_all": together["programs_compiled"] == alone["programs_compiled"],
    }


def population_sweep(work: Path) -> dict:
    base = ["evolution.generations=12"]  # run.chunk 5: chunks 5, 5 and 2
    runner.forget_programs()
    points = sweep(work / "populations", base, "evolution.population", POPULATIONS)
    groups, wall, found = run_sweep(points)
    return {
        "sizes": POPULATIONS,
        "chunks": [5, 5, 2],
        "programs_side_by_side": [len(g) for g in groups],
        "wall_s": wall,
        **found,
        "programs_per_size": found["programs_compiled"] / len(POPULATIONS),
        "programs_per_size_without_masking": 3,  # generation 0, 5 generations, 2 generations
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    logging.getLogger("evoloco").setLevel(logging.INFO)
    result = {**header("sweep_program"), "cpus": os.cpu_count(), "load": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        result["rate_sweep"] = rate_sweep(Path(tmp))
        result["population_sweep"] = population_sweep(Path(tmp))
    result["load_after"] = os.getloadavg()[0]
    emit(result, args.out)
    return result


if __name__ == "__main__":
    main()
