"""Logging as the Python ecosystem does it, a metrics callback, and TensorBoard event files.

- Every line evoloco says goes to `logging.getLogger("evoloco")` (INFO; warnings at WARNING). A
  library user sees them by configuring logging (`logging.basicConfig(level=logging.INFO)`), or
  not at all; the `evoloco` command installs `to_stderr`, which prints them as it always has:
  `evoloco: MESSAGE` on stderr, one write a line.
- A run calls its callbacks (`evoloco.run(config, callbacks=[...])`, `runner.run`) with one
  `Progress` per generation as each chunk of generations comes back from the device: the
  generation, its run directory, the evolving time so far and `generation_metrics`.
- `TensorBoard` is such a callback: it writes f1, f2, the hypervolume, the self-adapted rates,
  the front's size and the failed simulations of every generation into event files under the run
  directory (tensorboardX, the `tensorboard` extra), flushed as each generation arrives, so
  `tensorboard --logdir runs` shows the curves while the run goes on; `tensorboard_callbacks`
  makes it for a run's `tensorboard` option (`evoloco.run`'s, the command line's --tensorboard).

This module imports only the standard library and NumPy: the command line loads it before JAX.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

LOGGER = "evoloco"
logger = logging.getLogger(LOGGER)
"""The package's logger; modules log through `log` and `warn`."""

TENSORBOARD_DIR = "tensorboard"  # the event files' folder inside a run directory
TENSORBOARD_INSTALL = (
    "pip install -e '.[tensorboard]' (a checkout) or pip install 'evoloco[tensorboard]'"
)


def log(message: str) -> None:
    """`message` at INFO on the evoloco logger (the command line: 'evoloco: MESSAGE' on stderr)."""
    logger.info(message)


def warn(message: str) -> None:
    """`message` at WARNING on the evoloco logger (shown even where logging is not configured)."""
    logger.warning(message)


class _Stderr(logging.Handler):
    """'evoloco: MESSAGE' on whatever sys.stderr is when a record comes, in one write, so that
    lines from several threads do not mix (and a test's captured stderr gets them)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            sys.stderr.write(f"evoloco: {self.format(record)}\n")
            sys.stderr.flush()
        except Exception:  # noqa: BLE001 - logging's own rule: a handler never raises
            self.handleError(record)


def to_stderr() -> None:
    """The command line's logging: INFO and above of the evoloco logger as 'evoloco: MESSAGE' on
    stderr, and not passed on to the root logger's handlers (no line twice). Installed once."""
    if not any(isinstance(h, _Stderr) for h in logger.handlers):
        logger.addHandler(_Stderr())
    logger.setLevel(logging.INFO)
    logger.propagate = False


class Progress(NamedTuple):
    """One generation of a run, as a metrics callback receives it."""

    run_dir: Path
    generation: int  # 1-based: the generation just made
    seconds: float  # evolving time up to the end of the chunk that made it
    metrics: dict[str, float]  # generation_metrics: "f1/spann/NNType3": ..., NaN left out


Callback = Callable[[Progress], Any]
"""A metrics callback: called once per generation, in order, from the thread that runs the run."""


def generation_metrics(
    chunk: dict[str, np.ndarray], algorithms: list[str], architectures: list[str]
) -> list[dict[str, float]]:
    """Per generation of a chunk of history (fields with axes (n, A, T, S[, N]), every
    generation's fronts), one {"name/algorithm/architecture": value} over the seeds:

    f1 (the mean of each seed's best f1, m), f2 (the mean active hidden units of each seed's
    best-f1 genome), hypervolume (mean), delta and eta (the means of the population-mean
    self-adapted crossover and mutation rates; left out where an algorithm adapts none),
    front_size (the mean size of the non-dominated set) and failed (simulations failed in that
    generation, summed over the seeds). A value that is not finite is left out.
    """
    distance, hidden = np.asarray(chunk["front_distance"]), np.asarray(chunk["front_hidden"])
    in_front = np.isfinite(distance)  # (n, A, T, S, N)
    best = np.argmax(np.where(in_front, distance, -np.inf), axis=-1)[..., None]
    per_seed = {
        "f1": np.asarray(chunk["best_distance"], np.float64),
        "f2": np.take_along_axis(hidden, best, axis=-1)[..., 0].astype(np.float64),
        "hypervolume": np.asarray(chunk["hypervolume"], np.float64),
        "delta": np.asarray(chunk["mean_delta"], np.float64),
        "eta": np.asarray(chunk["mean_eta"], np.float64),
        "front_size": in_front.sum(axis=-1).astype(np.float64),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN groups: left out
        means = {name: np.nanmean(v, axis=-1) for name, v in per_seed.items()}  # (n, A, T)
    means["failed"] = np.asarray(chunk["failed"]).sum(axis=-1).astype(np.float64)
    rows = []
    for g in range(distance.shape[0]):
        row = {}
        for a, alg in enumerate(algorithms):
            for t, arch in enumerate(architectures):
                for name, value in means.items():
                    v = float(value[g, a, t])
                    if math.isfinite(v):
                        row[f"{name}/{alg}/{arch}"] = v
        rows.append(row)
    return rows


class TensorBoard:
    """A metrics callback that writes each generation's metrics as TensorBoard scalars (step =
    generation) into `log_dir` (None: RUN_DIR/tensorboard), on disk before it returns.

    tensorboardX makes the events and writes the file (its synchronous EventsWriter: its
    SummaryWriter queues events for a thread, so a flush does not promise they are on disk). On a
    resume, the events of the generations run again are purged as tensorboardX's purge_step
    does (a SessionLog START at the first generation), so TensorBoard shows one curve per metric.
    Needs tensorboardX (the `tensorboard` extra): ModuleNotFoundError with how to install it on
    construction, before a run compiles anything.
    """

    def __init__(self, log_dir: str | Path | None = None) -> None:
        try:
            from tensorboardX import event_file_writer, summary  # noqa: PLC0415 - optional
            from tensorboardX.proto import event_pb2  # noqa: PLC0415
        except ModuleNotFoundError as err:
            raise ModuleNotFoundError(
                f"TensorBoard event files need tensorboardX ({err.name} is missing): "
                f"{TENSORBOARD_INSTALL}",
                name=err.name,
            ) from None
        self._tbx = (event_file_writer, summary, event_pb2)
        self.log_dir = None if log_dir is None else Path(log_dir)
        self._events: Any = None

    def __call__(self, progress: Progress) -> None:
        event_file_writer, summary, event_pb2 = self._tbx
        if self._events is None:
            self.log_dir = self.log_dir or Path(progress.run_dir) / TENSORBOARD_DIR
            self.log_dir.mkdir(parents=True, exist_ok=True)
            # one file per writer: the name holds the process and the first generation
            suffix = f".{os.getpid()}.from{progress.generation}"
            self._events = event_file_writer.EventsWriter(str(self.log_dir / "events"), suffix)
            start = event_pb2.SessionLog(status=event_pb2.SessionLog.START)
            self._events.write_event(event_pb2.Event(step=progress.generation, session_log=start))
        now = time.time()
        scalars = {**progress.metrics, "seconds": progress.seconds}
        for name, value in scalars.items():
            event = event_pb2.Event(
                wall_time=now, step=progress.generation, summary=summary.scalar(name, value)
            )
            self._events.write_event(event)
        self._events.flush()

    def close(self) -> None:
        """Close the event file (a later call opens a new one)."""
        if self._events is not None:
            self._events.close()
            self._events = None


@contextlib.contextmanager
def tensorboard_callbacks(where: bool | str | os.PathLike | None) -> Iterator[tuple[Callback, ...]]:
    """The callbacks a run's `tensorboard` option asks for (`evoloco.run(tensorboard=...)`, the
    command line's --tensorboard [DIR]), closed on leaving: True, one `TensorBoard` writing into
    RUN_DIR/tensorboard; a path, one writing there; False or None, none. Made on entering, so that
    a missing tensorboardX (ModuleNotFoundError) stops a run before it compiles anything."""
    if not where:
        yield ()
        return
    writer = TensorBoard(None if where is True else where)
    try:
        yield (writer,)
    finally:
        writer.close()
