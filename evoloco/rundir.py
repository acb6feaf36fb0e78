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
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import algorithms
from evoloco import config as config_mod
from evoloco.config import Config
from evoloco.logs import log  # the package's logger (evoloco.logs); importers use it from here too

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
                why = f"its {bad[0]} is {_short(recorded[bad[0]])}, not a version string"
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
        "experiment": _experiment(config),
    }
    write_text(Path(run_dir) / SETUP, json.dumps(setup, indent=1, sort_keys=True) + "\n")
    write_text(Path(run_dir) / CONFIG, config_mod.to_yaml(config))


# ----------------------------------------------------------------------------- checkpoints


def save_checkpoint(
    path: Path,
    state: Any,
    history: dict[str, np.ndarray],
    config: Config,
    best: dict[str, np.ndarray] | None = None,
) -> None:
    """State (any pytree with a `generation` leaf) and history so far, with what checks a resume;
    `best`: the best genomes so far (as save_results takes them), for a partial report."""
    leaves, treedef = jax.tree_util.tree_flatten(state)
    leaves = jax.device_get(leaves)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "generation": int(np.asarray(state.generation)),
        "config_hash": config_mod.config_hash(config),
        "experiment_hash": config_mod.experiment_hash(config),
        "treedef": str(treedef),
        "config": _experiment(config),
        "num_leaves": len(leaves),
        "history_fields": sorted(history),
    }
    arrays = {f"state/{i:05d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
    arrays.update({f"history/{k}": np.asarray(v) for k, v in history.items()})
    arrays.update({f"best/{k}": np.asarray(v) for k, v in (best or {}).items()})
    arrays["meta"] = np.array(json.dumps(meta))
    write_npz(path, **arrays)


def _experiment(config: Config) -> dict[str, Any]:
    """What experiment_hash covers, as plain values."""
    return config_mod.experiment_dict(config)


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix.rstrip("."): d}
    return {k: v for key, x in d.items() for k, v in _flat(x, f"{prefix}{key}.").items()}


def _checkpoint_meta(path: Path) -> dict[str, Any] | None:
    """The metadata of the checkpoint at `path`; None where there is none readable (a corrupt one
    is refused by whatever reads it: load_checkpoint, load_results)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
    except Exception:  # no readable checkpoint, whatever the reason
        return None
    return meta if isinstance(meta, dict) else None


def recorded_setups(run_dir: Path) -> list[tuple[str, str, str, dict[str, Any]]]:
    """What a run records of its experiment: (file, kind, hash, values) from setup.json and from
    the checkpoint, where they exist; kind is "experiment" (config_mod.experiment_hash) or, for a
    checkpoint older than it, "config" (config_mod.config_hash). [] for a run directory older
    than both (nothing to compare). RunDirError for a setup.json that is not one."""
    run_dir = Path(run_dir)
    out: list[tuple[str, str, str, dict[str, Any]]] = []
    path = run_dir / SETUP
    if path.exists() or path.is_symlink():
        try:
            setup = json.loads(path.read_text(encoding="utf-8"))
            digest, values = setup["experiment_hash"], setup.get("experiment") or {}
            if not (isinstance(digest, str) and isinstance(values, dict)):
                raise TypeError("experiment_hash must be a string, experiment a mapping")
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
            raise RunDirError(
                f"{path} is unreadable or corrupt ({type(err).__name__}: {err}); it records the "
                "experiment the run was made for: restore it from a copy of the run, or remove "
                f"it to check {CONFIG} against the checkpoint alone"
            ) from None
        out.append((SETUP, "experiment", digest, values))
    meta = _checkpoint_meta(run_dir / CHECKPOINT)
    if meta is not None and isinstance(meta.get("experiment_hash"), str):
        out.append((CHECKPOINT, "experiment", meta["experiment_hash"], meta.get("config") or {}))
    elif meta is not None and isinstance(meta.get("config_hash"), str):
        out.append((CHECKPOINT, "config", meta["config_hash"], {}))
    return out


def verify_setup(run_dir: Path, config: Config) -> None:
    """Refuse (RunDirError) a run whose config.yaml (`config`, as loaded from it) gives another
    experiment than the run recorded (setup.json, and its checkpoint where there is one): an edit
    after the run started, which a report, video, reproduction or resume would otherwise show or
    continue as if it were the run's. Only run.* settings and evolution.generations (an extended
    run) may differ. Used by load_run_config, so by report, render and resume."""
    for where, kind, stored, values in recorded_setups(run_dir):
        given = (config_mod.experiment_hash if kind == "experiment" else config_mod.config_hash)(
            config
        )
        if stored == given:
            continue
        # a run from before issue 38 names the physics keys at their old places
        was = _flat(config_mod.moved_keys(values, quiet=True))
        now = _flat(_experiment(config))
        changed = [k for k in sorted(set(was) | set(now)) if was.get(k) != now.get(k)]
        what = (
            f": {changed[0]} is {_short(now.get(changed[0]))} there, "
            f"{_short(was.get(changed[0]))} in the run"
            if was and changed
            else ""
        )
        raise RunDirError(
            f"{Path(run_dir) / CONFIG} was changed after the run ({kind} hash {given[:12]}, its "
            f"{where}'s {stored[:12]}{what}); restore the run's {CONFIG} (only run.* settings "
            "may change after a run starts)"
        )


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def checkpoint_generation(path: Path) -> int:
    """Generation of the checkpoint at `path`, 0 if there is none readable."""
    try:
        return int((_checkpoint_meta(path) or {})["generation"])
    except (KeyError, TypeError, ValueError):
        return 0


def _default_repair(config: Config) -> list[str]:
    """The study's self-adaptive algorithms that take the default repair (none given)."""
    return [
        name
        for name in config.study.algorithms
        if "repair" in algorithms.option_docs(algorithms.lookup(name).options)
        and "repair" not in (config.algorithms.get(name) or {})
    ]


def load_checkpoint(
    path: Path, abstract_state: Any, config: Config
) -> tuple[Any, dict[str, np.ndarray]]:
    """Restore (state, history) from `path`, refusing anything that does not fit: the config hash,
    the state's structure, shapes and dtypes (`abstract_state`, e.g. jax.eval_shape(study.init)),
    the generation counters."""

    def refuse(why: str) -> RunDirError:
        return RunDirError(f"refusing checkpoint {path}: {why}. Nothing was changed.")

    try:
        files = read_npz(path)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise refuse(f"it is corrupt or unreadable ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(str(files.pop("meta")))
        older_rule = _default_repair(config)
        if meta.get("format") == 1 and older_rule:
            raise refuse(
                f"it was written before the default rate rule of {', '.join(older_rule)} changed "
                "from clip (docs/self_adaptation.md), so its run would go on under another "
                "rule; finish it with the evoloco of its versions.json, or start it again"
            )
        if meta.get("format") not in (1, CHECKPOINT_FORMAT):
            raise refuse(f"format {meta.get('format')!r}, expected {CHECKPOINT_FORMAT}")
        generation = int(meta["generation"])
        stored_hash, treedef_text, n = meta["config_hash"], meta["treedef"], meta["num_leaves"]
    except RunDirError:
        raise
    except (KeyError, ValueError, TypeError) as err:
        raise refuse(f"its metadata is missing or corrupt ({err})") from None
    # experiment_hash leaves evolution.generations out (a run may be extended); checkpoints
    # written before it existed have config_hash only
    if "experiment_hash" in meta:
        stored_hash, expected_hash = meta["experiment_hash"], config_mod.experiment_hash(config)
    else:
        expected_hash = config_mod.config_hash(config)
    if stored_hash != expected_hash:
        raise refuse(
            f"it was written for a different config (hash {stored_hash[:12]}, the run "
            f"directory's config.yaml gives {expected_hash[:12]}); only run.* settings may change "
            "between a run and its resume"
        )
    ref_leaves, ref_treedef = jax.tree_util.tree_flatten(abstract_state)
    if str(ref_treedef) != treedef_text or len(ref_leaves) != n:
        raise refuse("its state has a different structure from this study's")
    leaves = []
    for i, ref in enumerate(ref_leaves):
        key = f"state/{i:05d}"
        if key not in files:
            raise refuse(f"state leaf {i} is missing")
        arr = files[key]
        if tuple(arr.shape) != tuple(ref.shape) or arr.dtype != ref.dtype:
            raise refuse(
                f"state leaf {i} is {arr.dtype}{list(arr.shape)}, this study expects "
                f"{ref.dtype}{list(ref.shape)}"
            )
        leaves.append(jnp.asarray(arr))
    state = jax.tree_util.tree_unflatten(ref_treedef, leaves)
    if int(np.asarray(state.generation)) != generation:
        raise refuse("its generation counter disagrees with its metadata")
    history = {k[len("history/") :]: v for k, v in files.items() if k.startswith("history/")}
    fronts = {k: v for k, v in history.items() if k in FRONT_KEYS}
    per_generation = [v for k, v in history.items() if k not in fronts]
    if len({len(v) for v in per_generation}) > 1:
        raise refuse("its history fields have different lengths")
    if "front_generation" not in history and fronts:
        fronts["front_generation"] = history.get("generation", ())
    if len({len(v) for v in fronts.values()}) > 1:
        raise refuse("its fronts and their front_generation have different lengths")
    gens = history.get("generation")
    if gens is not None and len(gens) and int(gens[-1]) != generation:
        raise refuse("its history does not end at its state's generation")
    if generation > config.evolution.generations:
        raise refuse(
            f"it is at generation {generation}, beyond evolution.generations = "
            f"{config.evolution.generations}"
        )
    return state, history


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
                f"{path} is corrupt: its point {_short(label)} is not a folder inside the sweep "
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
