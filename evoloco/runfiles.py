"""The files of a run directory: their names, and writing each whole or not at all (`atomic_write`:
a uniquely named temporary file in the same folder, then a rename, with the mode the umask gives
any new file), NumPy archives and JSON; the history's front fields (evoloco.rundir has the
layout)."""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

CONFIG = "config.yaml"
SETUP = "setup.json"
VERSIONS = "versions.json"
CHECKPOINT = "checkpoint.npz"
HISTORY = "history.npz"
BEST_GENOMES = "best_genomes.npz"
FRONTS = "fronts.json"
SUMMARY = "summary.md"
TTEST = "ttest.md"
GAIT = "gait.npz"
PLOTS = "plots"
SWEEP = "sweep.json"
METRICS = "metrics.jsonl"
# the versions.json entries that are version strings (runner.versions writes them)
VERSIONED = ("evoloco", "jax", "jaxlib", "mujoco", "mujoco-mjx", "warp-lang", "numpy", "scipy")
CHECKPOINT_FORMAT = 2  # 2: the default repair of self-adapted rates is no longer "clip"


class RunDirError(RuntimeError):
    """A run directory that cannot be used: missing, incomplete, in use, or a refused checkpoint."""


# ----------------------------------------------------------------------------- writing


def atomic_write(path: Path, write: Callable[[IO[bytes]], Any]) -> None:
    """Call write(file) on a temporary file next to `path`, then rename it to `path`.

    The temporary name is unique (random, created exclusively), so concurrent writers never share
    one; it is created with mode 0666 less the umask, as any file the user makes, and the rename
    keeps that mode. On any error it is removed and `path` is left as it was; an OSError (a full
    disk, a read-only folder) names `path`, whatever call gave it.
    """
    path = Path(path)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    except OSError as err:
        raise OSError(err.errno, err.strerror, str(path)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(err, OSError) and err.errno is not None:
            raise OSError(err.errno, err.strerror, str(path)) from None
        raise


def write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))


def write_npz(path: Path, **arrays: Any) -> None:
    """arrays as a compressed .npz (lossless: the fronts are mostly NaN and shrink 3-10x)."""
    atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


FRONT_FIELDS = ("front_distance", "front_hidden")
FRONT_KEYS = (*FRONT_FIELDS, "front_generation")  # the history fields on the fronts' axis G'


def front_generations(history: dict[str, np.ndarray]) -> np.ndarray:
    """The generations the history's fronts belong to, (G',): `front_generation` where the fronts
    were thinned (thin_fronts), else every generation of `generation`."""
    return history.get("front_generation", history["generation"])


def thin_fronts(history: dict[str, np.ndarray], every: int) -> dict[str, np.ndarray]:
    """The history with its fronts (front_*, (G', ...)) kept for the generations g with
    g % every == 0 and for the last generation only, and `front_generation` (G',) naming them.

    The kept set depends on the last generation alone, so a run thinned at every checkpoint and
    resumed keeps the same fronts as one thinned once at its end. Other fields are untouched."""
    if not len(history.get("generation", ())) or not any(k in history for k in FRONT_FIELDS):
        return history
    if every == 1 and "front_generation" not in history:  # every generation's fronts kept
        return history
    gens = np.asarray(front_generations(history))
    keep = (gens % every == 0) | (gens == np.asarray(history["generation"])[-1])
    thinned = {k: history[k][keep] for k in FRONT_FIELDS if k in history}
    return {**history, **thinned, "front_generation": gens[keep]}


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an .npz file; ValueError for a file that is not one (numpy's own message
    suggests allow_pickle, which evoloco never uses)."""
    if Path(path).is_file() and not zipfile.is_zipfile(path):
        raise ValueError("not an .npz (zip) archive")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise ValueError("it holds pickled objects, which evoloco never writes") from None
        raise


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


def to_json(obj: Any) -> str:
    """JSON with NaN and inf written as null."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(json.loads(json.dumps(obj, default=_json_default))), indent=1)


def short(value: Any) -> str:
    """repr(value), cut to 60 characters: a corrupt file's value quoted in one line."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
