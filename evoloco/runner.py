"""Run a study into a run directory: chunks on device, progress, checkpoints, resume, results.

Layout of a run directory (runs/<run.name or a timestamp>/):

    config.yaml         the resolved config (every value, defaults included)
    versions.json       python, jax, jaxlib, mujoco, mujoco-mjx, numpy, the device, evoloco's commit
    checkpoint.npz      study state + history so far (every run.checkpoint_every generations, on
                        Ctrl-C, on run.stop_after, and at the end)
    history.npz         every History field with axes (G, A, T, S[, N]) plus the axis labels
    history.json        the per-experiment metrics of history.npz (fronts are in history.npz only)
    best_genomes.npz    best genome of every experiment: omega (A,T,S,1+I+H,H+O), rho, delta, eta,
                        distance (A,T,S) and the axis labels
    fronts.json         final non-dominated set (f1 distance, f2 hidden units) of every experiment
    summary.md          algorithm x architecture: mean +- sd of final best f1, failed simulations
    ttest.md            paired t-tests of every architecture against NNType0 (SPEC section 5)
    gait.npz            the replayed best gait: qpos, sensors, ctrl, torso_xy, control dt
    plots/f1.png, plots/fronts.png, plots/gait.png
    best_gait.mp4       (or best_gait.gif where no H.264 encoder is available)

A run is resumable to the bit: the study derives its random keys from (seed, generation), so
running in chunks and resuming from a checkpoint give the same history as one uninterrupted run.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import math
import os
import platform
import signal
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from evoloco import config as config_mod
from evoloco.config import Config

CHECKPOINT = "checkpoint.npz"
CHECKPOINT_FORMAT = 1
CONFIG_FILE = "config.yaml"


class RunError(RuntimeError):
    """A run that cannot start or continue (bad run directory, refused checkpoint, ...)."""


class Stopped(Exception):  # noqa: N818 - a control-flow signal, not an error
    """The run stopped early with a checkpoint: by Ctrl-C (interrupted) or by run.stop_after."""

    def __init__(self, run_dir: Path, generation: int, interrupted: bool):
        self.run_dir, self.generation, self.interrupted = run_dir, generation, interrupted
        why = "interrupted" if interrupted else "stopped (run.stop_after)"
        super().__init__(f"{why} at generation {generation}; checkpoint in {run_dir / CHECKPOINT}")


def log(message: str) -> None:
    print(f"evoloco: {message}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- files


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_savez(path: Path, **arrays: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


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


def versions() -> dict[str, Any]:
    """Versions of everything that determines the numbers, and the device."""
    out: dict[str, Any] = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("evoloco", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "scipy"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    import jax

    devices = jax.devices()
    out["device"] = {
        "platform": devices[0].platform,
        "kind": getattr(devices[0], "device_kind", str(devices[0])),
        "count": len(devices),
    }
    src = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(src), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        out["evoloco_commit"] = commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        out["evoloco_commit"] = None
    return out


def new_run_dir(config: Config) -> Path:
    """runs/<name>, refused if it exists; or runs/<timestamp>[-k] for an unnamed run."""
    parent = Path(config.run.out_dir)
    if config.run.name:
        path = parent / config.run.name
        if path.exists():
            raise RunError(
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


# ----------------------------------------------------------------------------- checkpoints


def _abstract_state(study: Any) -> Any:
    import jax

    return jax.eval_shape(study.init)


def save_checkpoint(path: Path, state: Any, history: dict[str, np.ndarray], config: Config) -> None:
    import jax

    leaves, treedef = jax.tree_util.tree_flatten(state)
    leaves = jax.device_get(leaves)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "generation": int(np.asarray(state.generation)),
        "config_hash": config_mod.config_hash(config),
        "treedef": str(treedef),
        "num_leaves": len(leaves),
        "history_fields": sorted(history),
    }
    arrays = {f"state/{i:05d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
    arrays.update({f"history/{k}": np.asarray(v) for k, v in history.items()})
    arrays["meta"] = np.array(json.dumps(meta))
    atomic_savez(path, **arrays)


def load_checkpoint(path: Path, study: Any, config: Config) -> tuple[Any, dict[str, np.ndarray]]:
    """Restore (state, history) from `path`, refusing anything that does not fit this study."""
    import jax
    import jax.numpy as jnp

    def refuse(why: str) -> RunError:
        return RunError(f"refusing checkpoint {path}: {why}. Nothing was changed.")

    try:
        with np.load(path, allow_pickle=False) as z:
            files = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as err:
        raise refuse(f"it is corrupt or unreadable ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(str(files.pop("meta")))
        if meta.get("format") != CHECKPOINT_FORMAT:
            raise refuse(f"format {meta.get('format')!r}, expected {CHECKPOINT_FORMAT}")
        generation = int(meta["generation"])
        stored_hash, treedef_text, n = meta["config_hash"], meta["treedef"], meta["num_leaves"]
    except RunError:
        raise
    except (KeyError, ValueError, TypeError) as err:
        raise refuse(f"its metadata is missing or corrupt ({err})") from None
    expected_hash = config_mod.config_hash(config)
    if stored_hash != expected_hash:
        raise refuse(
            f"it was written for a different config (hash {stored_hash[:12]}, the run "
            f"directory's config.yaml gives {expected_hash[:12]}); only run.* settings may change "
            "between a run and its resume"
        )
    abstract = _abstract_state(study)
    ref_leaves, ref_treedef = jax.tree_util.tree_flatten(abstract)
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
    lengths = {len(v) for v in history.values()}
    if len(lengths) > 1:
        raise refuse("its history fields have different lengths")
    if (
        "generation" in history
        and len(history["generation"])
        and (int(history["generation"][-1]) != generation)
    ):
        raise refuse("its history does not end at its state's generation")
    if generation > config.evolution.generations:
        raise refuse(
            f"it is at generation {generation}, beyond evolution.generations = "
            f"{config.evolution.generations}"
        )
    return state, history


# ----------------------------------------------------------------------------- the run


def chunk_plan(start: int, stop: int, chunk: int) -> list[int]:
    """Chunk sizes from generation `start` to `stop`: full chunks, then one shorter (<= 2 sizes)."""
    remaining = stop - start
    sizes = [chunk] * (remaining // chunk)
    if remaining % chunk:
        sizes.append(remaining % chunk)
    return sizes


class _StopFlag:
    """First Ctrl-C: stop after the chunk in progress. Second: stop now."""

    def __init__(self) -> None:
        self.requested = False
        self._old: Any = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        log("Ctrl-C: stopping after this chunk and writing a checkpoint (Ctrl-C again: stop now)")

    def __enter__(self) -> _StopFlag:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)


def _history_to_numpy(h: Any) -> dict[str, np.ndarray]:
    import jax

    return {k: np.asarray(v) for k, v in jax.device_get(h._asdict()).items()}


def _join(chunks: tuple[dict[str, np.ndarray], ...]) -> dict[str, np.ndarray]:
    """History chunks concatenated along generations."""
    if not chunks:
        return {}
    if len(chunks) == 1:
        return chunks[0]
    return {k: np.concatenate([c[k] for c in chunks], axis=0) for k in chunks[0]}


def _is_deleted(state: Any) -> bool:
    import jax

    return any(
        getattr(leaf, "is_deleted", lambda: False)() for leaf in jax.tree_util.tree_leaves(state)
    )


def _checkpoint_generation(path: Path) -> int:
    try:
        with np.load(path, allow_pickle=False) as z:
            return int(json.loads(str(z["meta"]))["generation"])
    except Exception:  # noqa: BLE001 - no readable checkpoint
        return 0


def _best_f1(chunk: dict[str, np.ndarray]) -> float:
    best = chunk.get("best_distance")
    if best is None or not len(best):
        return float("nan")
    last = best[-1]
    return float(np.nanmax(last)) if np.isfinite(last).any() else float("nan")


def _progress_bar(config: Config, start: int):
    from tqdm import tqdm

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


def prepare_run_dir(config: Config, run_dir: Path | None = None) -> Path:
    """Create a new run directory with config.yaml and versions.json."""
    path = Path(run_dir) if run_dir is not None else new_run_dir(config)
    if path.exists() and any(path.iterdir()):
        raise RunError(f"run directory {path} already exists and is not empty; use --resume")
    path.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path / CONFIG_FILE, config_mod.to_yaml(config))
    atomic_write_text(path / "versions.json", to_json(versions()))
    return path


def load_run_config(run_dir: Path, overrides: list[str] = ()) -> Config:
    """The config a run directory was made with, plus run.* overrides (nothing else may change)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"run directory {run_dir} does not exist")
    path = run_dir / CONFIG_FILE
    if not path.is_file():
        raise RunError(f"{run_dir} is not a run directory: it has no {CONFIG_FILE}")
    for text in overrides:
        parts, _ = config_mod.parse_override(text)
        if parts[0] != "run":
            raise config_mod.ConfigError(
                f"--set {text}: only run.* settings may change when resuming "
                f"(the rest of the config is fixed by {path})"
            )
    return config_mod.load_config(path, overrides)  # errors in the file name the file


def run(config: Config, run_dir: str | os.PathLike | None = None, resume: bool = False) -> Path:
    """Run (or resume) a study to the end and write all its results into a run directory.

    Args:
      config: a validated Config.
      run_dir: the directory to write (default: a new one under run.out_dir); with resume=True,
        the directory of the stopped run (whose config.yaml `config` must come from, see
        load_run_config).
      resume: continue from run_dir/checkpoint.npz.
    Returns:
      The run directory.
    Raises:
      RunError: the directory or checkpoint cannot be used (nothing is overwritten).
      Stopped: Ctrl-C or run.stop_after stopped the run after writing a checkpoint.
    """
    from evoloco import study as study_mod

    if resume:
        if run_dir is None:
            raise RunError("resume needs the run directory")
        run_dir = Path(run_dir)
        if not (run_dir / CONFIG_FILE).is_file():
            raise RunError(f"{run_dir} is not a run directory: it has no {CONFIG_FILE}")
    study = study_mod.make_study(config, max_batch=config.run.max_batch)
    history: dict[str, np.ndarray] = {}
    state = None
    if resume:
        ckpt = run_dir / CHECKPOINT
        if ckpt.exists():
            state, history = load_checkpoint(ckpt, study, config)
            log(f"resuming {run_dir} from generation {int(state.generation)}")
        else:
            log(f"no checkpoint in {run_dir}: starting it from generation 0")
        # Only run.* may have changed; record them.
        atomic_write_text(run_dir / CONFIG_FILE, config_mod.to_yaml(config))
    else:
        run_dir = prepare_run_dir(config, run_dir)
        log(f"run directory {run_dir}")

    total = config.evolution.generations
    e, s = config.evolution, config.study
    if state is None:
        log(
            f"compiling and evaluating generation 0: {len(s.algorithms)} algorithm(s) x "
            f"{len(s.architectures)} architecture(s) x {len(s.seeds)} seed(s) x {e.population} "
            f"genomes, {e.steps} steps"
        )
        state = study.init()
    start = int(np.asarray(state.generation))
    if start >= total:
        if (run_dir / "history.npz").is_file():
            log(
                f"{run_dir} is already complete ({start} generations); nothing to do "
                f"(`evoloco report {run_dir}` and `evoloco render {run_dir}` remake its tables, "
                "plots and video)"
            )
            return run_dir
        log(f"{run_dir} has all {start} generations; writing its results")
    stop = total
    stop_after = config.run.stop_after
    if stop_after is not None and start < stop_after < total:
        stop = stop_after
    plan = chunk_plan(start, stop, config.run.chunk)
    every = config.run.checkpoint_every
    ckpt_path = run_dir / CHECKPOINT

    # The last consistent (state, history chunks) pair, always replaced in one assignment.
    # advance() donates its input state, so after a call starts only its result is valid.
    done: tuple[Any, tuple[dict, ...]] = (state, (history,) if history else ())
    t0 = time.time()
    try:
        with _StopFlag() as flag, _progress_bar(config, start) as bar:
            for n in plan:
                new_state, h = study.advance(done[0], n)
                chunk = _history_to_numpy(h)
                done = (new_state, (*done[1], chunk))
                gen = int(np.asarray(new_state.generation))
                bar.update(n)
                bar.set_postfix_str(f"best f1 {_best_f1(chunk):.4f} m")
                crossed = every > 0 and (gen // every) > ((gen - n) // every)
                if flag.requested or (crossed and gen < total):
                    done = (done[0], (_join(done[1]),))
                    save_checkpoint(ckpt_path, done[0], done[1][0], config)
                if flag.requested:
                    raise Stopped(run_dir, gen, interrupted=True)
    except KeyboardInterrupt:
        state = done[0]
        if _is_deleted(state):
            log("stopped inside a device call: the checkpoint on disk stands")
            gen = _checkpoint_generation(ckpt_path)
        else:
            save_checkpoint(ckpt_path, state, _join(done[1]), config)
            gen = int(np.asarray(state.generation))
        raise Stopped(run_dir, gen, interrupted=True) from None
    state, history = done[0], _join(done[1])
    gen = int(np.asarray(state.generation))
    save_checkpoint(ckpt_path, state, history, config)
    if gen < total:
        raise Stopped(run_dir, gen, interrupted=False)
    log(f"evolved {gen - start} generations in {time.time() - t0:.1f} s")
    write_results(run_dir, config, study, state, history)
    return run_dir


def write_results(run_dir: Path, config: Config, study: Any, state: Any, history: dict) -> None:
    """history.npz/json, best_genomes.npz, fronts.json, then the report, plots and video."""
    import jax

    from evoloco import report
    from evoloco import study as study_mod

    axes = {
        "algorithms": np.array(study.algorithms),
        "architectures": np.array(study.architectures),
        "seeds": np.array(study.seeds, dtype=np.int64),
    }
    atomic_savez(run_dir / "history.npz", **history, **{f"axis_{k}": v for k, v in axes.items()})
    per_experiment = {k: v for k, v in history.items() if not k.startswith("front_")}
    atomic_write_text(
        run_dir / "history.json",
        to_json(
            {
                "axes": {k: v.tolist() for k, v in axes.items()},
                "layout": "each field: [generation][algorithm][architecture][seed]",
                **{k: v.tolist() for k, v in per_experiment.items()},
            }
        ),
    )
    genomes, distances = jax.device_get(study_mod.best_genomes(state))
    atomic_savez(
        run_dir / "best_genomes.npz",
        **{k: np.asarray(v) for k, v in genomes._asdict().items()},
        distance=np.asarray(distances),
        **{f"axis_{k}": v for k, v in axes.items()},
    )
    atomic_write_text(run_dir / "fronts.json", to_json(final_fronts(history, axes)))
    report.write_report(run_dir, config=config, plots=config.run.plots)
    if config.run.video:
        from evoloco import render

        try:
            path = render.render_run(run_dir, config=config)
            log(f"video {path}")
        except render.RenderError as err:
            log(f"warning: no video: {err}")
    print(report.summary_text(run_dir))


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
