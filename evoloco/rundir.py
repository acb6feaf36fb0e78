"""The run directory: its layout, file names and every read and write of it.

Layout of a run directory (runs/<run.name or a timestamp>/):

    config.yaml         the resolved config (every value, defaults included)
    setup.json          the experiment the run was made for (config_mod.experiment_hash and its
                        values), written with config.yaml: `verify_setup` compares config.yaml
                        with it (and with the checkpoint's) wherever a run is read
    versions.json       python, jax, jaxlib, mujoco, mujoco-mjx, numpy, the device, evoloco's commit
    checkpoint.npz      study state + history so far + best genomes (every run.checkpoint_every
                        generations, on Ctrl-C or SIGTERM, on run.stop_after, and at the end); a
                        stopped run's report is made from it, marked partial
    metrics.jsonl       one JSON line per chunk while the run goes (`metrics_record`): generation,
                        seconds, and per algorithm/architecture best f1, front size, mean rates,
                        failures; pandas.read_json(path, lines=True) reads it
    history.npz         every History field with axes (G, A, T, S[, N]) plus the axis labels;
                        the fronts (front_*) of the generations front_generation names where
                        run.fronts_every thinned them; written last of the results: its presence
                        marks a finished run. No JSON copy: at the thesis's size it would be 25 MB
    best_genomes.npz    best genome of every experiment: omega (A,T,S,1+I+H,H+O), rho, delta, eta,
                        distance (A,T,S) and the axis labels
    fronts.json         final non-dominated set (f1 distance, f2 hidden units) of every experiment
    summary.md          algorithm x architecture: mean +- sd of final best f1, failed simulations,
                        and the best f1 replayed alone (evoloco.report)
    ttest.md            paired t-tests of every architecture against NNType0 (thesis 3.5.1)
    comparisons.md      every comparison (evoloco.tables) and the related papers' findings checked
    tables/*.csv        the tables of comparisons.md
    gait.npz            the replayed best gait: qpos, sensors, ctrl, torso_xy, control dt
    plots/f1.png, plots/fronts.png, plots/rates.png, plots/gait.png
    best_gait.mp4       (or best_gait.gif where no H.264 encoder is available)
    sweep.json          (a sweep's parent directory only) the labels of its points, one run
                        directory each

Every file is written whole or not at all (`atomic_write`: a uniquely named temporary file in the
same folder, then a rename), with the mode the umask gives any new file (0666 less the umask).
One process at a time writes a run directory: `lock` (an flock on the directory itself, so a
refused second writer changes nothing in it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import errno
import fcntl
import json
import math
import os
import secrets
import shutil
import warnings
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from evoloco import config as config_mod
from evoloco.checkpoints import checkpoint_generation as checkpoint_generation
from evoloco.checkpoints import load_checkpoint as load_checkpoint
from evoloco.checkpoints import recorded_setups as recorded_setups
from evoloco.checkpoints import save_checkpoint as save_checkpoint
from evoloco.checkpoints import verify_setup
from evoloco.config import Config
from evoloco.logs import log  # the package's logger (evoloco.logs); importers use it from here too
from evoloco.runfiles import (
    BEST_GENOMES,
    CHECKPOINT,
    CONFIG,
    FRONTS,
    GAIT,
    HISTORY,
    METRICS,
    PLOTS,
    SETUP,
    SWEEP,
    VERSIONED,
    VERSIONS,
    RunDirError,
    read_npz,
    short,
    to_json,
    write_npz,
    write_text,
)
from evoloco.runfiles import CHECKPOINT_FORMAT as CHECKPOINT_FORMAT
from evoloco.runfiles import FRONT_FIELDS as FRONT_FIELDS
from evoloco.runfiles import FRONT_KEYS as FRONT_KEYS
from evoloco.runfiles import SUMMARY as SUMMARY
from evoloco.runfiles import TTEST as TTEST
from evoloco.runfiles import atomic_write as atomic_write
from evoloco.runfiles import front_generations as front_generations
from evoloco.runfiles import thin_fronts as thin_fronts

# ----------------------------------------------------------------------------- the directory


def out_dir(config: Config) -> Path:
    """run.out_dir as a path, with a leading ~ read as the home folder (as a shell would)."""
    return Path(config.run.out_dir).expanduser()


def new_run_dir(config: Config) -> Path:
    """runs/<name>, refused if it exists; or runs/<timestamp>[-k] for an unnamed run."""
    parent = out_dir(config)
    if config.run.name:
        path = parent / config.run.name
        if path.exists():
            raise RunDirError(
                f"run directory {path} already exists; choose another run.name, remove it, "
                f"or continue it with --resume {path}"
            )
        return path
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    path, k = parent / stamp, 1
    while path.exists():
        k += 1
        path = parent / f"{stamp}-{k}"
    return path


def check_writable(path: Path) -> None:
    """Refuse (OSError naming the folder) a run directory that could not be made or written at
    `path`: its nearest existing folder is not a folder or not writable (a read-only mount,
    /proc), a name on the way is a dangling symbolic link or a loop of them, or a name is too
    long. Leaves nothing, so that a bad --out-dir or a read-only run is found before compiling."""
    path = Path(path).expanduser().absolute()
    folder = path
    while True:
        try:
            os.stat(folder)
            break
        except FileNotFoundError:
            if os.path.islink(folder):
                why = f"a symbolic link to {os.readlink(folder)}, which does not exist"
                raise OSError(errno.ENOENT, why, str(folder)) from None
        except OSError as err:  # ELOOP: a loop of links; ENOTDIR: a file on the way; EACCES
            raise OSError(err.errno, err.strerror, str(folder)) from None
        if folder == folder.parent:
            break
        folder = folder.parent
    if not folder.is_dir():
        raise OSError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(folder))
    longest = os.pathconf(folder, "PC_NAME_MAX")
    for part in path.relative_to(folder).parts:
        if len(os.fsencode(part)) > longest:
            raise OSError(errno.ENAMETOOLONG, os.strerror(errno.ENAMETOOLONG), str(path))
    probe = folder / f".evoloco-probe-{secrets.token_hex(8)}"
    try:
        probe.mkdir()
    except OSError as err:
        why = f"nothing can be written in it: {err.strerror}"
        raise OSError(err.errno, why, str(folder)) from None
    probe.rmdir()


def create(config: Config, versions: dict[str, Any], path: Path | None = None) -> Path:
    """Make a new run directory with config.yaml, versions.json: `path`, refused if it exists,
    or (None) the next free `new_run_dir(config)`, taken atomically (mkdir), so that two runs
    started in the same second get two directories."""
    while True:
        target = Path(path) if path is not None else new_run_dir(config)
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            target.mkdir()
            break
        except FileExistsError:
            if path is not None or config.run.name:
                raise RunDirError(
                    f"run directory {target} already exists; choose another run.name, remove "
                    f"it, or continue it with --resume {target}"
                ) from None
    save_config(target, config)
    write_text(target / VERSIONS, to_json(versions))
    return target


def create_sweep(parent: Path, points: list[tuple[str, Config]], versions: dict[str, Any]) -> Path:
    """Make a sweep's directory whole or not at all: every point's run directory (`create`) and
    sweep.json are made in a temporary folder beside `parent`, which is then renamed to it."""
    parent = Path(parent)
    parent.parent.mkdir(parents=True, exist_ok=True)
    tmp = parent.parent / f".{parent.name}.{secrets.token_hex(8)}.tmp"
    tmp.mkdir()
    try:
        for label, config in points:
            create(config, versions, tmp / label)
        save_sweep(tmp, [label for label, _ in points])
        os.rename(tmp, parent)  # refused if `parent` appeared meanwhile, unless it is empty
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return parent


@contextlib.contextmanager
def lock(run_dir: Path, wait: bool = False, doing: str = "resuming it") -> Iterator[None]:
    """Hold the run directory for one writer: a second `lock` (any process) is refused at once
    (RunDirError: wait for it before `doing`), or with wait=True waits for the first to be
    released (a report after a run).

    The lock is an flock on the directory itself (no file is made), released when the holder
    exits, however it exits.
    """
    fd = os.open(run_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held = True
        except OSError as err:
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            held = False
        if not held and not wait:
            raise RunDirError(
                f"run directory {run_dir} is in use by another evoloco process; wait for it to "
                f"finish (or stop it) before {doing}"
            )
        if not held:
            log(f"waiting for another evoloco process to finish with {run_dir}")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


@contextlib.contextmanager
def reading(run_dir: Path, doing: str) -> Iterator[None]:
    """Hold a run directory while a report or video is made of it (`lock`): refused while a run
    (or another report) holds it, so that none is made of a run half-way through a chunk."""
    run_dir = Path(run_dir)
    _must_be_dir(run_dir)
    with lock(run_dir, doing=doing):
        yield


MADE = (CONFIG, SETUP, VERSIONS)  # what `create` writes


def discard_new(run_dir: Path) -> None:
    """Remove a run directory `create` made, where it holds nothing else yet (a run that failed
    before its first checkpoint): no half-made directory is left."""
    run_dir = Path(run_dir)
    with contextlib.suppress(OSError):
        if {p.name for p in run_dir.iterdir()} <= set(MADE):
            for name in MADE:
                (run_dir / name).unlink(missing_ok=True)
            run_dir.rmdir()


def _must_be_dir(run_dir: Path) -> None:
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"{run_dir} is a file, not a run directory")
    if not run_dir.is_dir():
        raise RunDirError(f"run directory {run_dir} does not exist")


EXTENDABLE = ("evolution", "generations")  # the one experiment key a resume may change: up
FREE = ("physics", "threads")  # besides run.*, what a resume may change: no bit depends on it


def load_run_config(run_dir: Path, overrides: list[str] = ()) -> Config:
    """The config a run directory was made with, plus run.* overrides and evolution.generations
    raised to extend the run (nothing else may change)."""
    run_dir = Path(run_dir)
    _must_be_dir(run_dir)
    path = run_dir / CONFIG
    if not path.is_file():
        raise RunDirError(f"{run_dir} is not a run directory: it has no {CONFIG}")
    for text in overrides:
        parts, _ = config_mod.parse_override(text)
        if parts[0] != "run" and tuple(parts) not in (EXTENDABLE, FREE):
            raise config_mod.ConfigError(
                f"--set {text}: only run.* settings and physics.threads may change when resuming, "
                f"and evolution.generations go up to extend the run (the rest of the config is "
                f"fixed by {path})"
            )
    config = config_mod.load_config(path, overrides)  # errors in the file name the file
    own = config_mod.load_config(path).evolution.generations
    if config.evolution.generations < own:
        raise config_mod.ConfigError(
            f"evolution.generations = {config.evolution.generations}: a resumed run can only be "
            f"extended ({run_dir} has evolution.generations = {own})"
        )
    verify_setup(run_dir, config)
    return config


def load_versions(run_dir: Path) -> dict[str, Any]:
    """The run's versions.json ({} where it is missing or unreadable: a report says what it can)."""
    try:
        return checked_versions(run_dir)
    except RunDirError:
        return {}


def checked_versions(run_dir: Path) -> dict[str, Any]:
    """The run's versions.json: {distribution: version string or null, ...}; RunDirError where it
    is missing, unreadable or not such a record (a resume could not check the physics versions
    it guards)."""
    path = Path(run_dir) / VERSIONS
    why = None
    try:
        recorded = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        why = "it is missing"
    except (OSError, UnicodeDecodeError, ValueError) as err:
        why = f"it is unreadable or corrupt ({type(err).__name__}: {err})"
    else:
        if not isinstance(recorded, dict):
            why = f"it holds {type(recorded).__name__}, not a record of versions"
        else:
            bad = [
                k
                for k, v in recorded.items()
                if k in VERSIONED and not isinstance(v, (str, type(None)))
            ]
            if bad:
                why = f"its {bad[0]} is {short(recorded[bad[0]])}, not a version string"
    if why:
        raise RunDirError(
            f"{path}: {why}; it records the library versions the run's physics was made with, "
            "which a resume checks: restore it from a copy of the run, or start a new run"
        )
    return recorded


def save_config(run_dir: Path, config: Config) -> None:
    """setup.json (the experiment, which a resume never changes), then config.yaml."""
    setup = {
        "experiment_hash": config_mod.experiment_hash(config),
        "experiment": config_mod.experiment_dict(config),
    }
    write_text(Path(run_dir) / SETUP, json.dumps(setup, indent=1, sort_keys=True) + "\n")
    write_text(Path(run_dir) / CONFIG, config_mod.to_yaml(config))


# ----------------------------------------------------------------------------- results


def final_fronts(history: dict[str, np.ndarray], axes: dict[str, np.ndarray]) -> list[dict]:
    """The last generation's non-dominated set of every experiment, sorted by hidden units."""
    dist, hidden = history["front_distance"][-1], history["front_hidden"][-1]  # (A,T,S,N)
    out = []
    for a, alg in enumerate(axes["algorithms"]):
        for t, arch in enumerate(axes["architectures"]):
            for s, seed in enumerate(axes["seeds"]):
                d, h = dist[a, t, s], hidden[a, t, s]
                keep = np.isfinite(d) & np.isfinite(h)
                pts = sorted(
                    {(float(hh), float(dd)) for dd, hh in zip(d[keep], h[keep], strict=True)}
                )
                out.append(
                    {
                        "algorithm": str(alg),
                        "architecture": str(arch),
                        "seed": int(seed),
                        "generation": int(history["generation"][-1]),
                        "front": [{"hidden": hh, "distance": dd} for hh, dd in pts],
                    }
                )
    return out


def save_results(
    run_dir: Path,
    axes: dict[str, np.ndarray],
    history: dict[str, np.ndarray],
    best_genomes: dict[str, np.ndarray],
) -> None:
    """best_genomes.npz, fronts.json, then history.npz (which marks a finished run).

    axes: algorithms, architectures, seeds (labels); best_genomes: omega, rho, delta, eta with
    leading axes (A, T, S) and distance (A, T, S).
    """
    run_dir = Path(run_dir)
    labels = {f"axis_{k}": np.asarray(v) for k, v in axes.items()}
    write_npz(run_dir / BEST_GENOMES, **best_genomes, **labels)
    write_text(run_dir / FRONTS, to_json(final_fronts(history, axes)))
    write_npz(run_dir / HISTORY, **history, **labels)


@dataclasses.dataclass
class RunResults:
    """A finished run as saved: its config, history and best genomes."""

    run_dir: Path
    config: Config
    history: dict[str, np.ndarray]  # fields with axes (G, A, T, S[, N])
    algorithms: list[str]
    architectures: list[str]
    seeds: list[int]
    best: dict[str, np.ndarray] | None  # best_genomes.npz: omega, rho, delta, eta, distance
    partial: bool = False  # a stopped run: what its checkpoint holds, not the final results

    def final_best(self) -> np.ndarray:
        """Final best f1 of every experiment as evolution recorded it, (A, T, S)."""
        if self.best is not None:
            return self.best["distance"]
        return self.history["best_distance"][-1]


def load_results(run_dir: str | Path, config: Config | None = None) -> RunResults:
    """A finished run's results, or a stopped run's checkpoint (RunResults.partial);
    RunDirError if there is neither or it is unreadable."""
    run_dir = Path(run_dir)
    _must_be_dir(run_dir)
    hist_path = run_dir / HISTORY
    if not hist_path.is_file() and not (run_dir / CHECKPOINT).is_file():
        raise RunDirError(f"{run_dir} has no {HISTORY} (not a finished run) and no {CHECKPOINT}")
    if config is None:
        config = load_run_config(run_dir)  # verify_setup: an edited config.yaml is refused
    if not hist_path.is_file():
        return _load_partial(run_dir, config)
    try:
        data = read_npz(hist_path)
        best = read_npz(run_dir / BEST_GENOMES) if (run_dir / BEST_GENOMES).is_file() else None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise RunDirError(f"cannot read the results in {run_dir}: {err}") from None
    axes = {k[len("axis_") :]: data.pop(k) for k in list(data) if k.startswith("axis_")}
    if best is not None:
        best = {k: v for k, v in best.items() if not k.startswith("axis_")}
    return RunResults(
        run_dir=run_dir,
        config=config,
        history=data,
        algorithms=[str(a) for a in axes.get("algorithms", config.study.algorithms)],
        architectures=[str(a) for a in axes.get("architectures", config.study.architectures)],
        seeds=[int(s) for s in axes.get("seeds", config.study.seeds)],
        best=best,
    )


def _load_partial(run_dir: Path, config: Config) -> RunResults:
    """A stopped run as its checkpoint holds it: history so far and best genomes so far (None in
    a checkpoint written before they were kept); the axes are the config's."""
    path = run_dir / CHECKPOINT
    try:
        files = read_npz(path)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise RunDirError(
            f"{run_dir} is not finished and its checkpoint cannot be read "
            f"({type(err).__name__}: {err}); --resume would refuse it too"
        ) from None
    history = {k[len("history/") :]: v for k, v in files.items() if k.startswith("history/")}
    best = {k[len("best/") :]: v for k, v in files.items() if k.startswith("best/")} or None
    if not len(history.get("generation", ())):
        raise RunDirError(f"{run_dir} is not finished and its checkpoint holds no generation yet")
    s = config.study
    return RunResults(
        run_dir=run_dir,
        config=config,
        history=history,
        algorithms=list(s.algorithms),
        architectures=list(s.architectures),
        seeds=list(s.seeds),
        best=best,
        partial=True,
    )


def save_gait(run_dir: Path, gait: dict[str, Any], name: str = GAIT) -> Path:
    path = Path(run_dir) / name
    write_npz(path, **gait)
    return path


def load_gait(path: Path) -> dict[str, np.ndarray]:
    return read_npz(path)


def sweep_points(parent: Path) -> list[str]:
    """Labels of a sweep's points (their run directories under `parent`); RunDirError for a
    sweep.json that is not {"points": [label, ...]}, or a label that is not a folder of the sweep
    (a path such as ../x or /x, or a link out of it): what a run reads from its own files
    stays inside it."""
    path = Path(parent) / SWEEP
    try:
        points = json.loads(path.read_text(encoding="utf-8"))["points"]
    except (ValueError, KeyError, TypeError) as err:
        raise RunDirError(
            f"{path} is corrupt ({type(err).__name__}: {err}); it should read "
            '{"points": [label, ...]}, one label per run directory of the sweep'
        ) from None
    if not (isinstance(points, list) and points and all(isinstance(p, str) for p in points)):
        raise RunDirError(f"{path} is corrupt: its points must be a non-empty list of labels")
    inside = Path(parent).resolve()
    for label in points:
        plain = label not in ("", ".", "..") and "/" not in label and "\0" not in label
        if not plain or (inside / label).resolve().parent != inside:
            raise RunDirError(
                f"{path} is corrupt: its point {short(label)} is not a folder inside the sweep "
                "(a label is a plain folder name, no '/', '..' or link out); restore sweep.json"
            )
    if len(set(points)) != len(points):
        raise RunDirError(f"{path} is corrupt: it names a point twice")
    return points


def save_sweep(parent: Path, labels: list[str]) -> None:
    write_text(Path(parent) / SWEEP, json.dumps({"points": labels}, indent=1))


def is_sweep(path: Path) -> bool:
    return (Path(path) / SWEEP).is_file()


def is_finished(run_dir: Path) -> bool:
    return (Path(run_dir) / HISTORY).is_file()


def finished_generations(run_dir: Path) -> int:
    """Generations of a finished run's saved results; 0 for a run that is not finished."""
    try:
        with np.load(Path(run_dir) / HISTORY, allow_pickle=False) as z:
            return int(z["generation"][-1])
    except (OSError, ValueError, EOFError, KeyError, IndexError, zipfile.BadZipFile):
        return 0


STALE = ("best_gait.*", "gait_*.mp4", "gait_*.gif", "gait_*.npz", f"{PLOTS}/*.png")


def unfinish(run_dir: Path) -> None:
    """Mark a finished run as stopped (it is being extended): remove history.npz, the mark, then
    the videos and plots of the old results (STALE), which the extension's report remakes unless
    told not to (--no-video, --no-plots): none is left out of date."""
    run_dir = Path(run_dir)
    (run_dir / HISTORY).unlink(missing_ok=True)
    for pattern in STALE:
        for path in run_dir.glob(pattern):
            path.unlink(missing_ok=True)


# ----------------------------------------------------------------------------- live metrics


def _finite(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def metrics_record(
    chunk: dict[str, np.ndarray],
    algorithms: list[str],
    architectures: list[str],
    seconds: float,
) -> dict[str, Any]:
    """One line of metrics.jsonl for a chunk of history (fields with axes (n, A, T, S[, N])).

    generation: the chunk's last; seconds: evolving time up to it; then per algorithm/architecture
    (key "field/algorithm/architecture"), over the seeds at the chunk's last generation:
    best_f1 (the largest), front_size (the mean number of non-dominated genomes), mean_delta and
    mean_eta (means; null where an algorithm has no such rates), and failed (simulations that
    failed in the chunk, summed over its generations and the seeds). NaN is written as null.
    """
    last = {k: np.asarray(v)[-1] for k, v in chunk.items()}
    front_size = np.isfinite(last["front_distance"]).sum(axis=-1)  # (A, T, S)
    failed = np.asarray(chunk["failed"]).sum(axis=0)  # (A, T, S)
    record: dict[str, Any] = {"generation": int(last["generation"]), "seconds": round(seconds, 3)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN seeds: null
        for a, alg in enumerate(algorithms):
            for t, arch in enumerate(architectures):
                group = f"{alg}/{arch}"
                record[f"best_f1/{group}"] = _finite(np.nanmax(last["best_distance"][a, t]))
                record[f"front_size/{group}"] = float(np.mean(front_size[a, t]))
                record[f"mean_delta/{group}"] = _finite(np.nanmean(last["mean_delta"][a, t]))
                record[f"mean_eta/{group}"] = _finite(np.nanmean(last["mean_eta"][a, t]))
                record[f"failed/{group}"] = int(failed[a, t].sum())
    return record


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """The lines of metrics.jsonl ([] where there is none); RunDirError for a line that is not
    a record with its generation."""
    path = Path(run_dir) / METRICS
    if not path.is_file():
        return []
    records = []
    for number, line in enumerate(path.read_bytes().splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            int(record["generation"])
        except (ValueError, KeyError, TypeError) as err:
            raise RunDirError(
                f"{path} line {number} is corrupt ({type(err).__name__}: {err}); it is the live "
                "log only (the checkpoint holds the history): remove it to go on without it"
            ) from None
        records.append(record)
    return records


def write_metrics(run_dir: Path, records: list[dict[str, Any]]) -> None:
    """metrics.jsonl, one compact JSON line per record, rewritten whole (atomic_write)."""
    lines = "".join(json.dumps(r, allow_nan=False) + "\n" for r in records)
    write_text(Path(run_dir) / METRICS, lines)
