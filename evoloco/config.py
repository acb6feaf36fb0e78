"""Configuration: frozen pydantic models loaded from YAML and validated on load.

A config file has up to seven top-level sections, each optional (missing keys keep their defaults;
a section left empty, which YAML reads as null, counts as missing: its keys come from the base):

    creature:   fields of evoloco.creature.QuadrupedSpec (morphology and simulation options)
    physics:    fields of evoloco.physics.Settings (impl, deterministic, threads: which backend
                simulates the creature, and how; creature.impl and creature.deterministic, their
                names before, still load, with a notice)
    evolution:  population, generations, steps, num_hidden
    study:      seeds, architectures, algorithms (the experiments run side by side)
    algorithms: {name: {option: value}} fields of evoloco.algorithms.lookup(name).options
    run:        out_dir, name, chunk, max_batch, checkpoint_every, ... (how a run is executed and
                saved; never changes the results beyond float rounding)
    sweep:      {dotted.key: [value, ...]} one study per combination (only `evoloco study`)
    base:       another config (a name such as quick, or a file, from this file's folder) that
                gives what this file does not name: its sections are merged under this file's,
                key by key (`base_note` says which file gave what)

Names resolve like this: an existing path is read as is; a bare name such as "quick" is looked up
as ./configs/quick.yaml, then <repository>/configs/quick.yaml beside the package, then the copy
installed inside the package (evoloco/configs/, package data of a non-editable install).
Overrides are "dotted.key=value" strings whose value is parsed as YAML (`evolution.population=64`,
`study.seeds=[0,1,2]`, `run.name=null`).

Every problem (unknown key, wrong type, value out of range, unreadable, empty or malformed file,
duplicate key) raises ConfigError with one line that names the key and says what is allowed.

Validation is pydantic v2: frozen models with extra="forbid", validated in strict JSON mode
(YAML values are JSON values, so a list is taken for a tuple and an integer for a float, but never
"1" or 1 for true, nor 3.5 for an integer), with infinities and NaN refused. Pydantic was chosen
over OmegaConf structured configs for the messages users see: it reports the exact key, the
offending value and the broken constraint (ranges, fixed-length tuples, literals, NaN) as data
that we word in one line, and runs the dataclasses' own checks (QuadrupedSpec, algorithm options)
inside the same validation; OmegaConf coerces 1 to true and "1" to 1, knows neither ranges nor
fixed-length tuples and words errors over several lines.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from evoloco import yamlio
from evoloco.algorithms import (
    EVOSAX_PREFIX,
)
from evoloco.config_errors import ConfigError, clip, show, unknown, yaml_type
from evoloco.config_schema import (
    MOVED,
    NAME_MAX,
    SECTIONS,
    UNHASHED_PHYSICS,
    Config,
    EvolutionConfig,
    RunConfig,
    StudyConfig,
    from_data,
    moved_keys,
    notice,
    to_dict,
)

# the config's names, wherever they are made (evoloco.config_schema, evoloco.config_errors)
__all__ = [
    "SECTIONS",
    "Config",
    "ConfigError",
    "EvolutionConfig",
    "RunConfig",
    "StudyConfig",
    "available_configs",
    "base_note",
    "clip",
    "config_chain",
    "config_hash",
    "config_search_path",
    "experiment_dict",
    "experiment_hash",
    "from_dict",
    "load_config",
    "load_sweep",
    "moved_keys",
    "notice",
    "parse_override",
    "read_yaml",
    "replace",
    "resolve_config_path",
    "results_dict",
    "to_dict",
    "to_yaml",
]

# ----------------------------------------------------------------------------- loading


def config_search_path() -> list[Path]:
    """Folders searched for a bare config name, in order."""
    here = Path(__file__).resolve().parent
    return [Path.cwd() / "configs", here.parent / "configs", here / "configs"]


def available_configs() -> list[str]:
    names: set[str] = set()
    for folder in config_search_path():
        if folder.is_dir():
            names.update(p.stem for p in folder.glob("*.yaml"))
    return sorted(names)


def resolve_config_path(path_or_name: str | os.PathLike) -> Path:
    """Path of a config file given as a path or a bare name ("quick", "thesis.yaml")."""
    text = os.fspath(path_or_name)
    candidate = Path(text).expanduser()
    if candidate.exists():
        return candidate
    is_bare = "/" not in text and os.sep not in text
    if is_bare:
        stem = text[:-5] if text.endswith(".yaml") else text[:-4] if text.endswith(".yml") else text
        for folder in config_search_path():
            for ext in (".yaml", ".yml"):
                p = folder / f"{stem}{ext}"
                if p.is_file():
                    return p
    known = available_configs()
    hint = f" Known configs: {', '.join(known)}." if known and is_bare else ""
    raise ConfigError(f"config file not found: '{text}'.{hint}")


def read_yaml(path: Path) -> dict[str, Any]:
    """A config file's mapping; ConfigError for one that is unreadable, larger than
    yamlio.MAX_FILE_BYTES (read no further: /dev/zero ends), not YAML, empty or not a mapping."""
    try:
        with open(path, "rb") as f:
            raw = f.read(yamlio.MAX_FILE_BYTES + 1)
        if len(raw) > yamlio.MAX_FILE_BYTES:
            raise ConfigError(
                f"config '{path}' is larger than {yamlio.MAX_FILE_BYTES // 2**20} MiB (a config "
                "is a few KB): give the YAML file itself"
            )
        text = raw.decode("utf-8")
    except IsADirectoryError:
        raise ConfigError(f"cannot read config '{path}': it is a directory") from None
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise ConfigError(f"cannot read config '{path}': {reason}") from None
    try:
        data = yamlio.load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        what = "is refused" if isinstance(err, yamlio.Refused) else "is not valid YAML"
        raise ConfigError(f"config '{path}' {what}{where}: {problem}") from None
    if data is None:
        raise ConfigError(
            f"config '{path}' is empty: give at least one of the sections {', '.join(SECTIONS)} "
            "(`{}` for the built-in defaults)"
        )
    if not isinstance(data, dict):
        raise ConfigError(
            f"config '{path}' must be a mapping with sections {', '.join(SECTIONS)}; "
            f"got {yaml_type(data)}"
        )
    return data


def parse_override(text: str) -> tuple[list[str], Any]:
    """'evolution.population=64' -> (['evolution', 'population'], 64)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override '{clip(text)}' must look like section.key=value")
    parts = key.split(".")
    if any(not p for p in parts):
        raise ConfigError(f"override '{clip(text)}': malformed key '{key}'")
    try:
        value = yamlio.load(raw) if raw.strip() else None
    except yaml.constructor.ConstructorError as err:
        raise ConfigError(f"override '{clip(text)}': {err.problem}") from None
    except yaml.YAMLError:
        value = raw  # not YAML: take it as a plain string
    return parts, value


def _apply_override(data: dict[str, Any], parts: list[str], value: Any, text: str) -> None:
    allowed_top = (*SECTIONS, "sweep")
    if parts[0] not in allowed_top:
        raise unknown(parts[0], allowed_top, what="section")
    if parts[0] == "sweep":
        if len(parts) < 3:
            raise ConfigError(
                f"override '{clip(text)}': sweep keys look like sweep.section.key=[...]"
            )
        data.setdefault("sweep", {})
        if not isinstance(data["sweep"], dict):
            raise ConfigError("sweep: expected a mapping {section.key: [values]}")
        data["sweep"][".".join(parts[1:])] = value
        return
    if len(parts) == 1:
        raise ConfigError(
            f"override '{clip(text)}': name a key inside '{parts[0]}', e.g. {parts[0]}.x=1"
        )
    if parts[0] == "algorithms":
        parts = _algorithm_key(parts, text)
    if len(parts) > (3 if parts[0] == "algorithms" else 2):
        raise ConfigError(f"override '{clip(text)}': '{'.'.join(parts)}' is nested too deep")
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"{'.'.join(parts[: i + 1])}: expected a mapping")
        node = child
    node[parts[-1]] = value


def _algorithm_key(parts: list[str], text: str) -> list[str]:
    """['algorithms', 'evosax', 'cma_es', 'std_init'] -> ['algorithms', 'evosax.cma_es',
    'std_init']: an evosax strategy's name has a dot of its own."""
    prefix = EVOSAX_PREFIX.rstrip(".")
    if parts[1] != prefix:
        return parts
    if len(parts) == 2:
        raise ConfigError(
            f"override '{clip(text)}': name a strategy, e.g. algorithms.evosax.cma_es.std_init=0.3 "
            "(algorithms.evosax.<strategy>.<option>)"
        )
    return [parts[0], f"{EVOSAX_PREFIX}{parts[2]}", *parts[3:]]


def _plain_yaml(data: Any) -> Any:
    """YAML values as JSON values: dates as strings, keys as strings (a copy)."""
    return json.loads(json.dumps(data, default=str))


def _base_path(base: Any, child: Path) -> Path:
    """The file a config's `base:` names: a path (from the config's folder or the current one)
    or a bare config name."""
    if not isinstance(base, str) or not base.strip():
        raise ConfigError(f"{child}: base must be a config name or file, got {show(base)}")
    beside = child.parent / Path(base).expanduser()
    if beside.is_file():
        return beside
    try:
        return resolve_config_path(base)
    except ConfigError as err:
        raise ConfigError(f"{child}: base: {err}") from None


def config_chain(path: Path) -> list[tuple[Path, dict[str, Any]]]:
    """[(path, its sections), (its base, its sections), ...]: a config file and the chain of
    `base:` configs it names, each file's data without its `base` key."""
    chain: list[tuple[Path, dict[str, Any]]] = []
    while True:
        if any(path.resolve() == p.resolve() for p, _ in chain):
            names = " -> ".join(str(p) for p, _ in [*chain, (path, {})])
            raise ConfigError(f"{chain[0][0]}: its base configs form a cycle: {names}")
        data = _plain_yaml(read_yaml(path))
        named = "base" in data
        base = data.pop("base", None)
        chain.append((path, data))
        if not named:
            return chain
        path = _base_path(base, path)


def _merged(under: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`over` merged into `under`: mappings key by key, any other value replaced; a null where
    `under` has a mapping (a section holding only a comment) keeps that mapping."""
    out = dict(under)
    for key, value in over.items():
        if value is None and isinstance(out.get(key), dict):
            continue
        both = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _merged(out[key], value) if both else value
    return out


def _file_data(path: Path) -> dict[str, Any]:
    """A config file's sections, with those it does not name from its base (recursively).

    A section left empty (null) in a config without a base is refused: it would silently run the
    built-in defaults, the thesis-size study."""
    data: dict[str, Any] = {}
    chain = config_chain(path)
    empty = [k for k in SECTIONS if k in chain[0][1] and chain[0][1][k] is None]
    if len(chain) == 1 and empty:
        raise ConfigError(
            f"{path}: section '{empty[0]}' is empty and the config names no base to fill it, so "
            "the built-in defaults (the thesis study, hours on a GPU) would run: give its keys, "
            f"name a base (e.g. base: quick), or write `{empty[0]}: {{}}` for the defaults"
        )
    for _, sections in reversed(chain):
        data = _merged(data, sections)
    return data


def base_note(path_or_name: str | os.PathLike) -> str:
    """Which file gave what of a config that names a base ("" for one without), e.g.
    'my.yaml gives evolution.population; its base configs/quick.yaml gives creature,
    evolution.generations, evolution.steps, study, run; built-in defaults for the rest'."""
    chain = config_chain(resolve_config_path(path_or_name))
    if len(chain) == 1:
        return ""
    given: dict[str, set[str]] = {}  # section -> its keys given so far
    parts = []
    for i, (path, data) in enumerate(chain):
        own = []
        for section in (*SECTIONS, "sweep"):
            if data.get(section) is None:  # absent, or null: given by the next file down
                continue
            keys = data[section] if isinstance(data[section], dict) else {}
            if sum(d.get(section) is not None for _, d in chain) == 1:  # the only one giving it
                own.append(section)
            else:
                own += [f"{section}.{k}" for k in keys if k not in given.get(section, ())]
            given.setdefault(section, set()).update(keys)
        whose = f"{path}" if i == 0 else f"its base {path}"
        parts.append(f"{whose} gives {', '.join(own) or 'nothing more'}")
    return "; ".join(parts) + "; built-in defaults for the rest"


def _load_data(
    path_or_name: str | os.PathLike | None, overrides: Iterable[str]
) -> tuple[dict, dict, Path | None]:
    """(file data, file data with the overrides applied, resolved path)."""
    path = None if path_or_name is None else resolve_config_path(path_or_name)
    file_data = {} if path is None else _file_data(path)
    data = _plain_yaml(file_data)
    for text in overrides:
        parts, value = parse_override(text)
        _apply_override(data, parts, _plain_yaml(value), text)
    return file_data, data, path


def _json(data: Any) -> str:
    """data as canonical JSON: 30 and 30.0 differ (in Python they are equal)."""
    return json.dumps(data, sort_keys=True)


def _validate(data: dict, file_data: dict, path: Path | None) -> Config:
    """from_data(data); an error that the file alone already has is prefixed with its path."""
    try:
        return from_data(data)
    except ConfigError as err:
        if path is not None and _json(data) != _json(file_data):
            try:
                from_data(file_data)
            except ConfigError as file_err:
                if str(file_err) == str(err):
                    raise ConfigError(f"{path}: {err}") from None
            raise
        if path is not None:
            raise ConfigError(f"{path}: {err}") from None
        raise


def load_config(
    path_or_name: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> Config:
    """Read, override and validate one config. None: the built-in defaults (the thesis study).

    Raises:
      ConfigError: with a message that names the offending key (and the file, where the
        problem is in the file) and what is allowed.
    """
    file_data, data, path = _load_data(path_or_name, overrides)
    if data.get("sweep"):
        raise ConfigError(
            f"'{path_or_name}' is a sweep (it has a 'sweep' section); run it with `evoloco study`"
        )
    data.pop("sweep", None)
    file_data.pop("sweep", None)
    return _validate(data, file_data, path)


def load_sweep(
    path_or_name: str | os.PathLike, overrides: Iterable[str] = ()
) -> list[tuple[str, Config]]:
    """Expand a config's `sweep` section into one (label, Config) per combination.

    `sweep: {evolution.population: [30, 300]}` gives labels "population=30", "population=300".
    A config without a sweep gives one entry with label "".
    """
    file_data, data, path = _load_data(path_or_name, overrides)
    sweep = data.pop("sweep", None) or {}
    file_sweep = file_data.pop("sweep", None)
    where = f"{path}: " if path is not None else ""
    # a sweep point's error is the file's only where the sweep and the rest are the file's own
    point_where = (
        where if _json(sweep) == _json(file_sweep or {}) and _json(data) == _json(file_data) else ""
    )
    if not isinstance(sweep, dict):
        raise ConfigError(f"{where}sweep: expected a mapping {{section.key: [values]}}")
    if not sweep:
        return [("", _validate(data, file_data, path))]
    keys, value_lists = [], []
    for key, values in sweep.items():
        parts = str(key).split(".")
        if len(parts) < 2 or parts[0] not in SECTIONS:
            raise ConfigError(
                f"{where}sweep.{key}: sweep keys look like section.key with a section from "
                f"{', '.join(SECTIONS)}"
            )
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}sweep.{key}: expected a non-empty list of values")
        keys.append(parts)
        value_lists.append(values)
    points = []
    for combo in itertools.product(*value_lists):
        point = _plain_yaml(data)
        for parts, value in zip(keys, combo, strict=True):
            _apply_override(point, parts, value, ".".join(parts))
        label = "_".join(f"{parts[-1]}={_label(v)}" for parts, v in zip(keys, combo, strict=True))
        same = next((lb for lb, _ in points if lb == label), None)
        if same is not None:
            raise ConfigError(
                f"{where}sweep: two points get the same label {label!r} (a value given twice, "
                "or values that differ only in spelling, such as 0.5 and 0.50); "
                "give each value once"
            )
        if "\0" in label or len(os.fsencode(label)) > NAME_MAX:
            raise ConfigError(
                f"{where}sweep point {show(label)}: its label names its run directory, and must "
                f"be a folder name of at most {NAME_MAX} bytes without NUL: sweep fewer keys or "
                "shorter values"
            )
        try:
            points.append((label, from_data(point)))
        except ConfigError as err:
            raise ConfigError(f"{point_where}sweep point {clip(label)}: {err}") from None
    return points


def _label(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "-".join(_label(v) for v in value)
    return str(value).replace("/", "-").replace(" ", "")


# ----------------------------------------------------------------------------- output


def to_yaml(config: Config) -> str:
    return yaml.dump(
        to_dict(config), Dumper=yamlio.Dumper, sort_keys=False, default_flow_style=None
    )


def from_dict(data: dict[str, Any]) -> Config:
    """Validate a plain dict (as to_dict returns) into a Config."""
    return from_data(_plain_yaml(data))


def _hash(data: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def results_dict(config: Config) -> dict[str, Any]:
    """Everything that determines the results, as plain values: all sections but `run` and the
    physics keys of UNHASHED_PHYSICS."""
    d = to_dict(config)
    d.pop("run")
    for key in UNHASHED_PHYSICS:
        d["physics"].pop(key)
    return d


def _hashed(d: dict[str, Any]) -> str:
    """The hash of a results_dict, with the keys of MOVED at their old places, where every run
    before issue 38 hashed them: an older run's checkpoint matches its config.yaml still."""
    d = {**d, **{k: dict(v) for k, v in d.items() if isinstance(v, dict)}}
    for (section, key), new in MOVED.items():
        d[section][key] = d[new].pop(key)
    if not d["physics"]:
        d.pop("physics")
    return _hash(d)


def config_hash(config: Config) -> str:
    """sha256 of everything that determines the results (results_dict)."""
    return _hashed(results_dict(config))


def experiment_dict(config: Config) -> dict[str, Any]:
    """What experiment_hash covers: results_dict less evolution.generations (keys come from
    (seed, generation), so a run's first G generations do not depend on how many follow)."""
    d = results_dict(config)
    d["evolution"].pop("generations")
    return d


def experiment_hash(config: Config) -> str:
    """sha256 of everything that determines each generation's results (experiment_dict)."""
    return _hashed(experiment_dict(config))


def replace(config: Config, **sections: dict[str, Any]) -> Config:
    """A validated copy with some keys of some sections changed: replace(c, run={'name': 'x'})."""
    data = to_dict(config)
    for section, changes in sections.items():
        if section not in SECTIONS:
            raise unknown(section, SECTIONS, what="section")
        data[section] = {**data[section], **changes}
    return from_dict(data)
