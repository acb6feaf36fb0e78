"""The chunk loop of a run: a compiled program's chunks of generations, one after another, with
progress, live metrics (a metrics.jsonl line per chunk and point), callbacks, checkpoints, stops
(signals, run.stop_after) and the results; for one study or for sweep points side by side in one
program (`Point`, evoloco.runner.run_group), each written to its own run directory."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np
from tqdm import tqdm

from evoloco import rundir
from evoloco import study as study_mod
from evoloco.config import Config
from evoloco.logs import Progress, generation_metrics, log

SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + signal number


class StopRequest:
    """A request, from a signal handler, to stop after the chunk in progress with a checkpoint.

    `stoppable` is True while the chunk loop runs (there is something to checkpoint); a handler
    that finds it False has nothing to wait for and may exit at once.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.stoppable = False

    def request(self, signum: int) -> None:
        self.signum = signum


class Stopped(Exception):  # a control-flow signal, not an error
    """The run stopped early with a checkpoint: by a signal (Ctrl-C, SIGTERM) or run.stop_after."""

    def __init__(self, run_dir: Path, generation: int, signum: int | None):
        self.run_dir, self.generation, self.signum = run_dir, generation, signum
        why = (
            f"interrupted at generation {generation} ({signal_name(signum)})"
            if signum
            else (f"stopped (run.stop_after) at generation {generation}")
        )
        super().__init__(f"{why}; checkpoint in {run_dir / rundir.CHECKPOINT}")

    @property
    def interrupted(self) -> bool:
        return self.signum is not None

    @property
    def exit_code(self) -> int:
        return SIGNAL_EXIT.get(self.signum, 128 + (self.signum or 0)) if self.signum else 0


def signal_name(signum: int) -> str:
    return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name


def chunk_plan(start: int, stop: int, chunk: int) -> list[int]:
    """Chunk sizes from generation `start` to `stop`: full chunks, then one shorter (<= 2 sizes)."""
    remaining = stop - start
    sizes = [chunk] * (remaining // chunk)
    if remaining % chunk:
        sizes.append(remaining % chunk)
    return sizes


class _SignalsToStop:
    """For `run` called from Python's main thread without a StopRequest: the first Ctrl-C or
    SIGTERM requests a stop after the chunk in progress; a second raises KeyboardInterrupt."""

    def __init__(self, stop: StopRequest) -> None:
        self.stop = stop
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.stop.signum is not None:
            raise KeyboardInterrupt
        self.stop.request(signum)
        name = signal_name(signum)
        log(f"{name}: stopping after this chunk and writing a checkpoint ({name} again: now)")

    def __enter__(self) -> _SignalsToStop:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNAL_EXIT:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def history_to_numpy(h: Any) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in jax.device_get(h._asdict()).items()}


def _join(chunks: tuple[dict[str, np.ndarray], ...]) -> dict[str, np.ndarray]:
    """History chunks concatenated along generations. A field the newest chunk has and an older
    one lacks (a checkpoint written before the field existed) is NaN for the older generations."""
    if not chunks:
        return {}
    if len(chunks) == 1:
        return chunks[0]
    newest = chunks[-1]
    if any("front_generation" in c for c in chunks):  # some fronts were thinned: name them all
        newest = {**newest, "front_generation": rundir.front_generations(newest)}

    def part(chunk: dict[str, np.ndarray], k: str) -> np.ndarray:
        if k in chunk:
            return chunk[k]
        if k == "front_generation":  # fronts of every generation
            return rundir.front_generations(chunk)
        front = k in rundir.FRONT_FIELDS
        rows = len(rundir.front_generations(chunk) if front else chunk["generation"])
        return np.full((rows,) + newest[k].shape[1:], np.nan, np.float32)

    return {k: np.concatenate([part(c, k) for c in chunks], axis=0) for k in newest}


def _joined(chunks: tuple[dict[str, np.ndarray], ...], config: Config) -> dict[str, np.ndarray]:
    """The chunks joined, their fronts thinned by run.fronts_every (rundir.thin_fronts)."""
    return rundir.thin_fronts(_join(chunks), config.run.fronts_every)


def _is_deleted(state: Any) -> bool:
    return any(
        getattr(leaf, "is_deleted", lambda: False)() for leaf in jax.tree_util.tree_leaves(state)
    )


def _best_f1(chunk: dict[str, np.ndarray]) -> float:
    best = chunk.get("best_distance")
    if best is None or not len(best):
        return float("nan")
    last = best[-1]
    return float(np.nanmax(last)) if np.isfinite(last).any() else float("nan")


def _progress_bar(config: Config, start: int) -> tqdm:
    enabled = config.run.progress and sys.stderr.isatty()
    try:
        size = os.get_terminal_size(sys.stderr.fileno())
    except (OSError, ValueError):
        size = os.terminal_size((0, 0))
    # A terminal that reports no size (a bare pty) would hide the bar: assume 100 x 24.
    shape = {"dynamic_ncols": True} if size.columns and size.lines else {"ncols": 100, "nrows": 24}
    return tqdm(
        total=config.evolution.generations,
        initial=start,
        unit="gen",
        desc="evolving",
        disable=not enabled,
        file=sys.stderr,
        **shape,
        bar_format="{desc} {n_fmt}/{total_fmt} gen |{bar}| {postfix} [{elapsed}<{remaining}]",
    )


def chunk_name(n: int) -> str:
    """The name of the program that runs n generations: "1 generation", "5 generations"."""
    return f"{n} generation{'' if n == 1 else 's'}"


class Point(NamedTuple):
    """A study in a program: its config and run directory (a sweep's program holds several, side
    by side, `run_sweep`)."""

    config: Config
    run_dir: Path | None


# Compiled programs of this process, by what they depend on (`_program_key`): a resume in the same
# process and sweep points of one shape run through the programs compiled first (issue 37).


def run_chunks(points, study, advance, state, histories, plan, stop, own_signals, callbacks):
    """The chunk loop, then the results of every point. Checkpoints every run.checkpoint_every
    generations, when a stop is requested and when a callback raises. Returns the run dirs."""
    config, num_p = points[0].config, len(points)
    total, every = config.evolution.generations, config.run.checkpoint_every
    start = int(np.asarray(state.generation))
    # The last consistent (state, history chunks of each point) pair, always replaced in one
    # assignment. advance() donates its input state, so after a call starts only its result is
    # valid.
    done: tuple[Any, tuple] = (state, tuple((h,) if h else () for h in histories))
    # metrics.jsonl: the lines up to this start (later ones came from chunks run again now)
    metrics = [
        [m for m in rundir.read_metrics(p.run_dir) if m["generation"] <= start] for p in points
    ]
    seconds_before = [m[-1]["seconds"] if m else 0.0 for m in metrics]
    t0 = time.time()

    def save(done: tuple) -> tuple:
        """Every point's checkpoint of `done`; `done` with each point's history joined."""
        joined = tuple((_joined(c, p.config),) for c, p in zip(done[1], points, strict=True))
        for i, point in enumerate(points):
            own = study_mod.point_state(done[0], i, num_p)
            _checkpoint(point.run_dir / rundir.CHECKPOINT, own, joined[i][0], point.config)
        return done[0], joined

    where = points[0].run_dir if num_p == 1 else points[0].run_dir.parent
    signals = _SignalsToStop(stop) if own_signals else None
    stop.stoppable = True
    try:
        with signals or contextlib.nullcontext(), _progress_bar(config, start) as bar:
            for n in plan:
                new_state, chunk = advance(n, done[0])
                parts = [study_mod.point_history(chunk, i, num_p) for i in range(num_p)]
                done = (new_state, tuple((*c, x) for c, x in zip(done[1], parts, strict=True)))
                gen = int(np.asarray(new_state.generation))
                bar.update(n)
                bar.set_postfix_str(f"best f1 {_best_f1(chunk):.4f} m")
                elapsed = time.time() - t0
                for i, point in enumerate(points):
                    seconds = seconds_before[i] + elapsed
                    record = rundir.metrics_record(
                        parts[i], study.algorithms, study.architectures, seconds
                    )
                    metrics[i].append(record)
                    rundir.write_metrics(point.run_dir, metrics[i])
                    if callbacks:
                        _call_back(callbacks, point.run_dir, parts[i], study, seconds, save, done)
                crossed = every > 0 and (gen // every) > ((gen - n) // every)
                if stop.signum is not None or (crossed and gen < total):
                    done = save(done)
                if stop.signum is not None:
                    raise Stopped(where, gen, stop.signum)
    except KeyboardInterrupt:
        if _is_deleted(done[0]):
            log("stopped inside a device call: the checkpoint on disk stands")
            gen = rundir.checkpoint_generation(points[0].run_dir / rundir.CHECKPOINT)
        else:
            save(done)
            gen = int(np.asarray(done[0].generation))
        raise Stopped(where, gen, stop.signum or signal.SIGINT) from None
    finally:
        stop.stoppable = False
    state, joined = save(done)
    gen = int(np.asarray(state.generation))
    if gen < total:
        raise Stopped(where, gen, None)
    log(f"evolved {gen - start} generations in {time.time() - t0:.1f} s")
    for i, point in enumerate(points):
        own = study_mod.point_state(state, i, num_p)
        save_results(point.run_dir, study, own, joined[i][0])
    return [point.run_dir for point in points]


def _call_back(callbacks, run_dir, chunk, study, seconds, save, done) -> None:
    """Each callback with each generation of `chunk` (of the point in `run_dir`); a callback
    that raises: every point's checkpoint of `done` (`save`), then its error."""
    rows = generation_metrics(chunk, study.algorithms, study.architectures)
    try:
        for generation, metrics in zip(chunk["generation"].tolist(), rows, strict=True):
            progress = Progress(run_dir, int(generation), seconds, metrics)
            for callback in callbacks:
                callback(progress)
    except Exception:
        save(done)
        raise


def _best(state: Any) -> dict[str, np.ndarray]:
    """Best genome of every experiment: omega, rho, delta, eta (A, T, S, ...), distance (A, T, S)"""
    genomes, distances = jax.device_get(study_mod.best_genomes(state))
    best = {k: np.asarray(v) for k, v in genomes._asdict().items()}
    return {**best, "distance": np.asarray(distances)}


def _checkpoint(path: Path, state: Any, history: dict, config: Config) -> None:
    """The checkpoint, with the best genomes so far (a stopped run's report replays them)."""
    rundir.save_checkpoint(path, state, history, config, best=_best(state))


def save_results(run_dir: Path, study: study_mod.Study, state: Any, history: dict) -> None:
    """history, best genomes and final fronts of a finished study (rundir.save_results)."""
    axes = {
        "algorithms": np.array(study.algorithms),
        "architectures": np.array(study.architectures),
        "seeds": np.array(study.seeds, dtype=np.int64),
    }
    rundir.save_results(run_dir, axes, history, _best(state))
