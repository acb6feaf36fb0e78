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

import dataclasses
import difflib
import functools
import hashlib
import itertools
import json
import math
import os
import re
import types
import typing
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Literal

import pydantic
import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator

from evoloco import yamlio
from evoloco.algorithms import (
    ALGORITHMS,
    EVOSAX_PREFIX,
    THESIS_ALGORITHMS,
    WeightedSumOptions,
    evosax_names,
    lookup,
)
from evoloco.controllers import ARCHITECTURES
from evoloco.creature import QuadrupedSpec
from evoloco.logs import warn
from evoloco.physics import Settings

DEFAULT_ALGORITHMS = THESIS_ALGORITHMS
SECTIONS = ("creature", "physics", "evolution", "study", "algorithms", "run")
# keys that moved (issue 38): their old place -> their section now, the same name
MOVED = {("creature", "impl"): "physics", ("creature", "deterministic"): "physics"}
# what experiment_hash leaves out of the physics section: it changes no bit of the results
UNHASHED_PHYSICS = ("threads",)
NUM_OBJECTIVES = 2  # the study's objectives: -f1 (distance) and f2 (hidden units used)
NAME_MAX = 255  # bytes in one file name (Linux, macOS)
INT32 = 2**31  # integers that end up as int32 values on the device stay below this

# Strict JSON-mode validation; the same rules reach the dataclasses nested in a model.
STRICT = ConfigDict(
    extra="forbid", strict=True, allow_inf_nan=False, frozen=True, use_attribute_docstrings=True
)


class ConfigError(ValueError):
    """A config that cannot be used; the message names the key and what is allowed."""


def closest(name: str, allowed: Iterable[str]) -> str | None:
    """The allowed name closest to `name`, ignoring case (nntype0 -> NNType0); None: none close."""
    by_case = {a.lower(): a for a in allowed}
    close = difflib.get_close_matches(str(name).lower(), list(by_case), n=1)
    return by_case[close[0]] if close else None


def _lookup(name: str) -> Any:
    """lookup(name), its unknown-name error with the closest name ignoring case."""
    try:
        return lookup(name)
    except ValueError as err:
        message = str(err)
        if not message.startswith("unknown algorithm"):
            raise
        known = (*ALGORITHMS, *(evosax_names() or ()))
        close = closest(name, known)
        message = re.sub(r" Did you mean '[^']*'\?", "", message)
        if close:
            message = message.replace(". Allowed:", f". Did you mean '{close}'? Allowed:", 1)
        raise ValueError(message) from None


def _names(values: tuple[str, ...], allowed: tuple[str, ...]) -> None:
    """Raise ValueError unless `values` is a non-empty list of allowed names without repeats."""
    if not values:
        raise ValueError(f"must be a non-empty list from {', '.join(allowed)}")
    for value in values:
        if value not in allowed:
            close = closest(value, allowed)
            hint = f" Did you mean '{close}'?" if close else ""
            raise ValueError(f"unknown name {_show(value)}.{hint} Allowed: {', '.join(allowed)}")
    if len(set(values)) != len(values):
        raise ValueError("must be a list without repeats")


class EvolutionConfig(BaseModel):
    """Evolutionary parameters (thesis Table 3.4)."""

    model_config = STRICT

    population: int = Field(30, ge=4, lt=INT32)
    """genomes per experiment"""
    generations: int = Field(1000, ge=1, lt=INT32)
    steps: int = Field(500, ge=1, lt=INT32)
    """control steps per evaluation"""
    num_hidden: int = Field(15, ge=1, lt=INT32)
    """H, the maximum number of hidden units"""
    evaluations: int = Field(1, ge=1, le=64)
    """evaluations of every genome a generation, each at another position of the generation's
    batch; selection sees their `aggregate` (1: the thesis's single evaluation)"""
    aggregate: Literal["mean", "min"] = "mean"
    """how the evaluations of one genome make its f1: their mean, or the worst"""


class StudyConfig(BaseModel):
    """The experiments of a study: every algorithm x architecture x seed, run side by side."""

    model_config = STRICT

    seeds: tuple[Annotated[int, Field(ge=0, lt=INT32)], ...] = Field(tuple(range(10)), min_length=1)
    architectures: tuple[str, ...] = ARCHITECTURES
    """names from evoloco.controllers.ARCHITECTURES"""
    algorithms: tuple[str, ...] = DEFAULT_ALGORITHMS
    """names evoloco.algorithms.lookup knows: the built-ins and "evosax.<strategy>" """

    @field_validator("seeds")
    @classmethod
    def _distinct_seeds(cls, seeds: tuple[int, ...]) -> tuple[int, ...]:
        if len(set(seeds)) != len(seeds):
            raise ValueError("must be a list without repeats")
        return seeds

    @field_validator("architectures")
    @classmethod
    def _known_architectures(cls, names: tuple[str, ...]) -> tuple[str, ...]:
        _names(names, ARCHITECTURES)
        return names

    @field_validator("algorithms")
    @classmethod
    def _known_algorithms(cls, names: tuple[str, ...]) -> tuple[str, ...]:
        if not names:
            raise ValueError(
                f"must be a non-empty list of {', '.join(ALGORITHMS)}, evosax.<strategy>"
            )
        for name in names:
            _lookup(name)  # its error names every allowed name (or how to install evosax)
        if len(set(names)) != len(names):
            raise ValueError("must be a list without repeats")
        return names


def _control(text: str) -> str:
    """The first control character of `text` (a newline would split the log lines; NUL ends a
    path), named; "" for none."""
    found = next((c for c in text if ord(c) < 32 or ord(c) == 127), None)
    return "" if found is None else {"\0": "a NUL", "\n": "a newline"}.get(found, repr(found))


class RunConfig(BaseModel):
    """How a run is executed and saved. Nothing here changes the evolved results (max_batch: not
    beyond float rounding)."""

    model_config = STRICT

    out_dir: str = Field("runs", min_length=1)
    """parent folder of run directories"""
    name: str | None = None
    """run directory name; null: a timestamp"""
    chunk: int = Field(10, ge=1)
    """generations per device call (progress, Ctrl-C and checkpoint granularity)"""
    max_batch: int | None = Field(None, ge=1)
    """most creatures simulated at once; null: all on an accelerator, 128 on the CPU. Changes
    results only at float-rounding level (MJX-JAX's batched solver rounds per batch)"""
    devices: int | None = Field(None, ge=1)
    """devices of each host the population is sharded over; null: all local devices. Changes
    results only at float-rounding level with MJX-JAX (none with MJX-Warp)"""
    checkpoint_every: int = Field(50, ge=0)
    """generations between checkpoints; 0: only at the end and on Ctrl-C"""
    fronts_every: int = Field(1, ge=1)
    """keep the per-generation fronts (history front_*) of every k-th generation and the last
    (rundir.thin_fronts); the other per-generation fields are kept for every generation"""
    stop_after: int | None = Field(None, ge=1)
    """stop (checkpoint and exit) after this generation, to resume"""
    video: bool = True
    """render the best gait at the end"""
    plots: bool = True
    """write plots at the end"""
    progress: bool = True
    """progress bar (only ever shown on a terminal)"""
    video_width: int = Field(640, ge=16, le=4096, multiple_of=16)
    video_height: int = Field(480, ge=16, le=4096, multiple_of=16)
    fps: int = Field(30, ge=1, le=240)

    @field_validator("name")
    @classmethod
    def _folder_name(cls, name: str | None) -> str | None:
        if name is not None and (not name or "/" in name or name in (".", "..")):
            raise ValueError("must be null or a folder name without '/'")
        if name is not None and _control(name):
            raise ValueError(
                f"must be a folder name without control characters (it has {_control(name)})"
            )
        if name is not None and len(os.fsencode(name)) > NAME_MAX:
            raise ValueError(f"must be a folder name of at most {NAME_MAX} bytes")
        return name

    @field_validator("out_dir")
    @classmethod
    def _folder_path(cls, out_dir: str) -> str:
        if _control(out_dir):
            raise ValueError(
                f"must be a folder path without control characters (it has {_control(out_dir)})"
            )
        return out_dir


class Config(BaseModel):
    """A whole study: what to evolve (all but `run`, see config_hash) and how to run it."""

    model_config = STRICT

    creature: QuadrupedSpec = QuadrupedSpec()
    physics: Settings = Settings()
    evolution: EvolutionConfig = EvolutionConfig()
    study: StudyConfig = StudyConfig()
    algorithms: dict[str, dict[str, Any]] = {}
    """{algorithm: {option: value}}: the options given, validated (the rest keep defaults)"""
    run: RunConfig = RunConfig()


# ----------------------------------------------------------------------------- messages


def clip(text: str, most: int = 80) -> str:
    """`text` cut to `most` characters (with an ellipsis): a long --set is not echoed whole."""
    return text if len(text) <= most else text[: most - 3] + "..."


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _yaml_type(value: Any) -> str:
    if value is None:
        return "null"
    for tp, word in ((bool, "boolean"), (int, "integer"), (float, "number"), (str, "string")):
        if isinstance(value, tp):
            return word
    if isinstance(value, (list, tuple)):
        return "list"
    return "mapping" if isinstance(value, dict) else type(value).__name__


def _unknown(key: str, allowed: Iterable[str], what: str = "key") -> ConfigError:
    allowed = list(allowed)
    parent, _, leaf = key.rpartition(".")
    close = closest(leaf, allowed)
    hint = f" Did you mean '{close}'?" if close else ""
    where = f" in '{clip(parent)}'" if parent else ""
    return ConfigError(
        f"unknown {what} '{clip(key)}'.{hint} Allowed{where}: {', '.join(allowed) or '(none)'}"
    )


def _number(x: Any) -> str:
    return "2^31" if x == INT32 else f"{x}"


_WORDS = {
    bool: ("true or false", "booleans"),
    int: ("an integer", "integers"),
    float: ("a number", "numbers"),
    str: ("a string", "strings"),
}


def _describe(tp: Any, metadata: Iterable[Any] = (), plural: bool = False) -> str:
    """Human words for a type annotation and its constraints: "an integer >= 4"."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Annotated:  # constraints given as Field(...) hold theirs in .metadata
        extra = [x for m in tp.__metadata__ for x in getattr(m, "metadata", [m])]
        return _describe(args[0], (*extra, *metadata), plural)
    if origin in (typing.Union, types.UnionType):
        words = [_describe(a, metadata, plural) for a in args if a is not type(None)]
        return " or ".join((["null"] if type(None) in args else []) + words)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            text = f"a list of {_describe(args[0], plural=True)}"
        elif len(set(args)) == 1:
            text = f"a list of {len(args)} {_describe(args[0], plural=True)}"
        else:
            text = "a list [" + ", ".join(_describe(a) for a in args) + "]"
    elif origin is dict or tp is dict:
        text = "a mapping"
    else:
        text = _WORDS.get(tp, (getattr(tp, "__name__", str(tp)),) * 2)[plural]
    bound = {
        k: getattr(m, k)
        for m in metadata
        for k in ("ge", "gt", "le", "lt", "multiple_of", "min_length")
        if getattr(m, k, None) is not None
    }
    if bound.get("min_length"):
        text = text.replace("a ", "a non-empty ", 1)
    if "multiple_of" in bound:
        m = bound["multiple_of"]
        text = f"multiples of {m}" if plural else f"a multiple of {m}"
    if "ge" in bound and "le" in bound:
        return f"{text} in [{_number(bound['ge'])}, {_number(bound['le'])}]"
    ops = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<"}
    limits = [f"{ops[k]} {_number(v)}" for k, v in bound.items() if k in ops]
    return " ".join([text, " and ".join(limits)]) if limits else text


def _field(cls: Any, name: str) -> tuple[Any, list[Any]] | None:
    """(annotation, constraints) of field `name` of a model or dataclass; None: no such field."""
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        info = cls.model_fields.get(name)
        return None if info is None else (info.annotation, info.metadata)
    if dataclasses.is_dataclass(cls):
        hints = typing.get_type_hints(cls, include_extras=True)
        return (hints[name], []) if name in hints else None
    return None


def _fields(cls: Any) -> list[str]:
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return list(cls.model_fields)
    return [f.name for f in dataclasses.fields(cls)]


_CONSTRAINTS = {
    "greater_than",
    "greater_than_equal",
    "less_than",
    "less_than_equal",
    "multiple_of",
    "too_short",
    "string_too_short",
}


def _record(tp: Any) -> bool:
    """A model or dataclass: a record whose fields the key walks into."""
    return dataclasses.is_dataclass(tp) or (isinstance(tp, type) and issubclass(tp, BaseModel))


def _message(error: dict, root: Any, data: Any, prefix: str = "") -> str:
    """One line for a pydantic error; `prefix` replaces the first part of its key."""
    loc = [str(p) for p in error["loc"]]
    cls, value, leaf, depth = root, data, None, 0
    while depth < len(loc) and leaf is None:  # walk down the records to the field that failed
        found = _field(cls, loc[depth])
        if found is None:
            break
        value = value.get(loc[depth]) if isinstance(value, dict) else None
        depth += 1
        if _record(found[0]):
            cls = found[0]
        else:
            leaf = found
    parts = loc[:depth]
    if prefix:
        parts = [prefix, *parts[1:]]
    key, kind = ".".join(parts), error["type"]
    if kind in ("extra_forbidden", "unexpected_keyword_argument"):
        what = "option" if prefix.startswith("algorithms.") else "key"
        return str(_unknown(".".join([*parts, *loc[depth:]]), _fields(cls), what))
    if kind == "value_error":
        message = str(error["ctx"]["error"])
        if leaf is None:  # a record's own check (__post_init__): it names the field first
            field = next((f for f in _fields(cls) if message.startswith(f"{f} ")), None)
            return f"{key}.{message}" if field else f"{key}: {message}"
        if message.startswith("must"):
            return f"{key} {message}, got {_show(value)}"
        return f"{key}: {message}"
    if leaf is None:
        return (
            f"{key}: expected a mapping of keys to values, got {_show(value)} ({_yaml_type(value)})"
        )
    expected = _describe(*leaf)
    if kind == "finite_number":
        return f"{key} must be {expected.replace('number', 'finite number')}, got {_show(value)}"
    if kind in _CONSTRAINTS:
        return f"{key} must be {expected}, got {_show(value)}"
    return f"{key}: expected {expected}, got {_show(value)} ({_yaml_type(value)})"


# ----------------------------------------------------------------------------- validation


@functools.cache
def _options_model(options: type) -> type[BaseModel]:
    """A model holding one options record, so that the STRICT rules reach its fields."""
    return pydantic.create_model("AlgorithmOptions", __config__=STRICT, options=(options, ...))


def _algorithm_options(name: str, given: Any) -> dict[str, Any]:
    """The options given for one algorithm, validated against lookup(name).options."""
    key = f"algorithms.{name}"
    try:
        options_type = _lookup(name).options
    except (ValueError, ImportError) as err:
        raise ConfigError(f"{key}: {err}") from None
    given = {} if given is None else given
    if not isinstance(given, dict):
        raise ConfigError(f"{key}: expected a mapping of options, got {_show(given)}")
    try:
        record = _options_model(options_type).model_validate_json(json.dumps({"options": given}))
    except pydantic.ValidationError as err:
        raise ConfigError(
            _message(err.errors()[0], _options_model(options_type), {"options": given}, key)
        ) from None
    weighted = isinstance(record.options, WeightedSumOptions)
    weights = record.options.weights if weighted else None
    if weights is not None and len(weights) != NUM_OBJECTIVES:
        raise ConfigError(
            f"{key}.weights must be a list of {NUM_OBJECTIVES} numbers, one per objective "
            f"(f1, f2), got {_show(given['weights'])}"
        )
    if weights is not None and (min(weights) < 0 or max(weights) == 0):
        raise ConfigError(
            f"{key}.weights must be numbers >= 0, at least one of them > 0 (all 0 would select "
            f"at random), got {_show(given['weights'])}"
        )
    return {k: getattr(record.options, k) for k in given}


def _check_factories(config: Config) -> None:
    """Build every algorithm of the study or with options, so that bad options fail on load."""
    pop = config.evolution.population
    for name in dict.fromkeys((*config.study.algorithms, *config.algorithms)):
        entry, options = lookup(name), config.algorithms.get(name, {})
        try:
            entry.make(pop, entry.options(**options))
        except (ValueError, TypeError) as err:
            given = ", ".join(f"{k}={v!r}" for k, v in options.items()) or "default options"
            raise ConfigError(
                f"algorithms.{name} (with evolution.population={pop}, {given}): {err}"
            ) from None


@functools.cache
def notice(message: str) -> None:
    """`message` as a warning of the evoloco logger (logs.warn), once per process (a config is
    read more than once)."""
    warn(message)


def moved_keys(data: dict[str, Any], quiet: bool = False) -> dict[str, Any]:
    """`data` (plain config sections) with the keys of MOVED at their new place, a one-line
    notice for each (unless `quiet`); a key given at both places with two values is refused."""
    old = data.get("creature")
    if not isinstance(old, dict) or not any((("creature", k) in MOVED) for k in old):
        return data
    data = {**data, "creature": dict(old)}
    for (section, key), new in MOVED.items():
        if key not in data[section]:
            continue
        value = data[section].pop(key)
        given = data.get(new)
        if given is not None and not isinstance(given, dict):
            continue  # validation names the section that is no mapping
        target = dict(given or {})
        if key in target and target[key] != value:
            raise ConfigError(
                f"{section}.{key} is the old name of {new}.{key}, and the two differ "
                f"({_show(value)}, {_show(target[key])}): give {new}.{key} alone"
            )
        target[key] = value
        data[new] = target
        if not quiet:
            notice(f"{section}.{key} is now {new}.{key}: read as {new}.{key}={value}")
    return data


def _from_dict(data: dict[str, Any]) -> Config:
    """Validate plain YAML data (no sweep) into a Config."""
    data = moved_keys(data)
    for key in data:
        if key not in SECTIONS:
            raise _unknown(
                key, (*SECTIONS, "sweep", "base") if key != "sweep" else SECTIONS, "section"
            )
    given = data.get("algorithms")
    if given is not None and not isinstance(given, dict):
        raise ConfigError(
            "algorithms: expected a mapping {algorithm: {option: value}}, got "
            f"{_show(given)} ({_yaml_type(given)})"
        )
    sections = {k: v for k, v in data.items() if k != "algorithms" and v is not None}
    try:
        config = Config.model_validate_json(json.dumps(sections))
    except pydantic.ValidationError as err:
        raise ConfigError(_message(err.errors()[0], Config, sections)) from None
    algorithms = {name: _algorithm_options(name, opts) for name, opts in (given or {}).items()}
    config = config.model_copy(update={"algorithms": algorithms})
    _check_creature_integers(config.creature)
    _check_float32(config)
    _check_factories(config)
    return config


# the most physics steps per control step and solver iterations per physics step: past these a
# generation takes days (the defaults are 4, 20 and 10; MuJoCo's own 100 and 50)
CREATURE_MOST = {"substeps": 1000, "iterations": 1000, "ls_iterations": 1000}


def _check_creature_integers(spec: QuadrupedSpec) -> None:
    """The creature's integers (substeps, solver iterations) go to MuJoCo and the device as int32,
    and multiply the work of every evaluation: refuse what does not fit, or CREATURE_MOST,
    instead of failing in generation 0 or running it for days."""
    for f in dataclasses.fields(spec):
        value = getattr(spec, f.name)
        if isinstance(value, int) and not isinstance(value, bool) and value >= INT32:
            raise ConfigError(f"creature.{f.name} must be an integer < 2^31, got {_show(value)}")
        most = CREATURE_MOST.get(f.name)
        if most is not None and value > most:
            raise ConfigError(
                f"creature.{f.name} must be an integer <= {most}, got {_show(value)}: each of "
                "them multiplies the physics of every evaluation (a generation would take days)"
            )


F32_MAX = 3.4028234663852886e38  # the largest finite float32
F32_SMALLEST = 2.0**-149  # the smallest float32 above 0; half of it and less round to 0


def _float32_problem(value: Any, key: str) -> str | None:
    """The message for a number the device's float32 turns into inf or 0; None where it fits."""
    if isinstance(value, dict):
        found = (_float32_problem(v, f"{key}.{k}") for k, v in value.items())
        return next((m for m in found if m), None)
    if isinstance(value, (list, tuple)):
        found = (_float32_problem(v, key) for v in value)
        return next((m for m in found if m), None)
    if not isinstance(value, float) or not math.isfinite(value):
        return None
    if abs(value) > F32_MAX or 0 < abs(value) < F32_SMALLEST:
        return (
            f"{key} must be a number float32 holds (0, or a magnitude in [1.4e-45, 3.4e38]: the "
            f"device computes in float32, where it would be {'inf' if value else 0}), got "
            f"{_show(value)}"
        )
    return None


def _check_float32(config: Config) -> None:
    """Refuse a float of the experiment that float32 makes inf or 0 (1e308, 1e-300)."""
    data = to_dict(config)
    for section in ("creature", "evolution", "algorithms"):
        message = _float32_problem(data[section], section)
        if message:
            raise ConfigError(message)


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
            f"got {_yaml_type(data)}"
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
        raise _unknown(parts[0], allowed_top, what="section")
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
        raise ConfigError(f"{child}: base must be a config name or file, got {_show(base)}")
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
    """_from_dict(data); an error that the file alone already has is prefixed with its path."""
    try:
        return _from_dict(data)
    except ConfigError as err:
        if path is not None and _json(data) != _json(file_data):
            try:
                _from_dict(file_data)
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
                f"{where}sweep point {_show(label)}: its label names its run directory, and must "
                f"be a folder name of at most {NAME_MAX} bytes without NUL: sweep fewer keys or "
                "shorter values"
            )
        try:
            points.append((label, _from_dict(point)))
        except ConfigError as err:
            raise ConfigError(f"{point_where}sweep point {clip(label)}: {err}") from None
    return points


def _label(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "-".join(_label(v) for v in value)
    return str(value).replace("/", "-").replace(" ", "")


# ----------------------------------------------------------------------------- environment


class Environment(BaseModel):
    """The environment variables that steer a run, validated like a config section (`environment`
    reads them) and recorded in the run's versions.json."""

    model_config = STRICT

    EVOLOCO_C_THREADS: int | None = Field(None, ge=1, lt=INT32)
    """threads stepping plain MuJoCo's worlds (impl "c"); unset: the cores this process may use"""
    EVOLOCO_MEMORY_LIMIT: int | None = Field(None, ge=1, lt=2**63)
    """bytes a study may use, capping what the device has free (e.g. 8G, 512M, 1e9)"""


_BYTE_UNITS = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def parse_bytes(text: str) -> int | str:
    """'2G', '512MiB', '1e9', '4096' -> bytes (K, M, G, T: powers of 1024); the text itself where
    it is no finite number of bytes (validation then refuses it)."""
    plain = text.strip().upper().removesuffix("B").removesuffix("I")
    scale = _BYTE_UNITS.get(plain[-1:], 1)
    try:
        value = float(plain[:-1] if scale > 1 else plain) * scale
    except ValueError:
        return text
    return int(value) if math.isfinite(value) and value == int(value) else text


GL_BACKENDS = ("egl", "osmesa", "glfw")  # MUJOCO_GL values MuJoCo knows
GL_OFF = ("", "disable", "disabled", "off", "false", "0")  # no backend asked for: try them all


def gl_backend(env: dict[str, str] | None = None) -> str:
    """The OpenGL backend asked for (MUJOCO_GL, which evoloco.cli keeps in EVOLOCO_MUJOCO_GL),
    lower-case; "" where none is; ConfigError for one MuJoCo does not know."""
    env = os.environ if env is None else env
    name = "EVOLOCO_MUJOCO_GL" if "EVOLOCO_MUJOCO_GL" in env else "MUJOCO_GL"
    text = env.get(name, "")
    if text.lower() in GL_OFF:
        return ""
    if text.lower() not in GL_BACKENDS:
        raise ConfigError(
            f"MUJOCO_GL must be one of {', '.join(GL_BACKENDS)} (or unset: evoloco tries egl, "
            f"then osmesa), got {clip(text)!r}"
        )
    return text.lower()


def _check_unrecorded(env: dict[str, str]) -> None:
    """The variables that steer no result (so are not recorded): the compile cache, OpenGL."""
    cache = env.get("EVOLOCO_COMPILE_CACHE", "")
    if cache not in ("", "0", "1"):
        raise ConfigError(
            f"EVOLOCO_COMPILE_CACHE must be 1 (keep compiled programs, the default) or 0 (off), "
            f"got {clip(cache)!r}"
        )
    gl_backend(env)


def environment(env: dict[str, str] | None = None) -> Environment:
    """The EVOLOCO_* settings of `env` (default os.environ), validated; ConfigError names the
    variable and what it takes. EVOLOCO_COMPILE_CACHE and MUJOCO_GL are checked too."""
    env = os.environ if env is None else env
    _check_unrecorded(env)
    given: dict[str, Any] = {}
    for name in Environment.model_fields:
        text = env.get(name, "")
        if not text:  # unset or empty: the default
            continue
        if name == "EVOLOCO_MEMORY_LIMIT":
            given[name] = parse_bytes(text)
        else:
            given[name] = int(text) if text.isdigit() else text
    try:
        return Environment.model_validate(given)
    except pydantic.ValidationError as err:
        error = err.errors()[0]
        name = error["loc"][0]
        field = Environment.model_fields[name]
        what = _describe(field.annotation, field.metadata).removeprefix("null or ")
        if name == "EVOLOCO_MEMORY_LIMIT":
            what = "a whole number of bytes >= 1 and < 2^63, e.g. 8G, 512M or 1e9"
        raise ConfigError(f"{name} must be {what}, got {env[name]!r}") from None


# ----------------------------------------------------------------------------- output


def to_dict(config: Config) -> dict[str, Any]:
    """The config as plain YAML-able values (tuples as lists)."""
    return config.model_dump(mode="json")


def to_yaml(config: Config) -> str:
    return yaml.dump(
        to_dict(config), Dumper=yamlio.Dumper, sort_keys=False, default_flow_style=None
    )


def from_dict(data: dict[str, Any]) -> Config:
    """Validate a plain dict (as to_dict returns) into a Config."""
    return _from_dict(_plain_yaml(data))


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
            raise _unknown(section, SECTIONS, what="section")
        data[section] = {**data[section], **changes}
    return from_dict(data)
