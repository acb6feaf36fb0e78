"""A run's checkpoint (study state, history so far, best genomes, and what checks a resume) and the
records of the experiment a run was made for (setup.json, the checkpoint's meta), compared with
its config wherever a run is read (`verify_setup`)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import algorithms
from evoloco import config as config_mod
from evoloco.config import Config
from evoloco.runfiles import (
    CHECKPOINT,
    CHECKPOINT_FORMAT,
    CONFIG,
    FRONT_KEYS,
    SETUP,
    RunDirError,
    read_npz,
    short,
    write_npz,
)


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
            f": {changed[0]} is {short(now.get(changed[0]))} there, "
            f"{short(was.get(changed[0]))} in the run"
            if was and changed
            else ""
        )
        raise RunDirError(
            f"{Path(run_dir) / CONFIG} was changed after the run ({kind} hash {given[:12]}, its "
            f"{where}'s {stored[:12]}{what}); restore the run's {CONFIG} (only run.* settings "
            "may change after a run starts)"
        )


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
