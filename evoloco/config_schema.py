"""The config's models (frozen pydantic, validated in strict JSON mode: see evoloco.config) and
their validation from plain data: the sections, their fields and checks, the moved keys."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import re
from typing import Annotated, Any, Literal

import pydantic
from pydantic import BaseModel, ConfigDict, Field, field_validator

from evoloco.algorithms import (
    ALGORITHMS,
    THESIS_ALGORITHMS,
    WeightedSumOptions,
    evosax_names,
    lookup,
)
from evoloco.config_errors import (
    INT32,
    ConfigError,
    closest,
    message_of,
    show,
    unknown,
    yaml_type,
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

# Strict JSON-mode validation; the same rules reach the dataclasses nested in a model.
STRICT = ConfigDict(
    extra="forbid", strict=True, allow_inf_nan=False, frozen=True, use_attribute_docstrings=True
)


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
            raise ValueError(f"unknown name {show(value)}.{hint} Allowed: {', '.join(allowed)}")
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
        raise ConfigError(f"{key}: expected a mapping of options, got {show(given)}")
    try:
        record = _options_model(options_type).model_validate_json(json.dumps({"options": given}))
    except pydantic.ValidationError as err:
        raise ConfigError(
            message_of(err.errors()[0], _options_model(options_type), {"options": given}, key)
        ) from None
    weighted = isinstance(record.options, WeightedSumOptions)
    weights = record.options.weights if weighted else None
    if weights is not None and len(weights) != NUM_OBJECTIVES:
        raise ConfigError(
            f"{key}.weights must be a list of {NUM_OBJECTIVES} numbers, one per objective "
            f"(f1, f2), got {show(given['weights'])}"
        )
    if weights is not None and (min(weights) < 0 or max(weights) == 0):
        raise ConfigError(
            f"{key}.weights must be numbers >= 0, at least one of them > 0 (all 0 would select "
            f"at random), got {show(given['weights'])}"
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
                f"({show(value)}, {show(target[key])}): give {new}.{key} alone"
            )
        target[key] = value
        data[new] = target
        if not quiet:
            notice(f"{section}.{key} is now {new}.{key}: read as {new}.{key}={value}")
    return data


def from_data(data: dict[str, Any]) -> Config:
    """Validate plain YAML data (no sweep) into a Config."""
    data = moved_keys(data)
    for key in data:
        if key not in SECTIONS:
            raise unknown(
                key, (*SECTIONS, "sweep", "base") if key != "sweep" else SECTIONS, "section"
            )
    given = data.get("algorithms")
    if given is not None and not isinstance(given, dict):
        raise ConfigError(
            "algorithms: expected a mapping {algorithm: {option: value}}, got "
            f"{show(given)} ({yaml_type(given)})"
        )
    sections = {k: v for k, v in data.items() if k != "algorithms" and v is not None}
    try:
        config = Config.model_validate_json(json.dumps(sections))
    except pydantic.ValidationError as err:
        raise ConfigError(message_of(err.errors()[0], Config, sections)) from None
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
            raise ConfigError(f"creature.{f.name} must be an integer < 2^31, got {show(value)}")
        most = CREATURE_MOST.get(f.name)
        if most is not None and value > most:
            raise ConfigError(
                f"creature.{f.name} must be an integer <= {most}, got {show(value)}: each of "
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
            f"{show(value)}"
        )
    return None


def _check_float32(config: Config) -> None:
    """Refuse a float of the experiment that float32 makes inf or 0 (1e308, 1e-300)."""
    data = to_dict(config)
    for section in ("creature", "evolution", "algorithms"):
        message = _float32_problem(data[section], section)
        if message:
            raise ConfigError(message)


def to_dict(config: Config) -> dict[str, Any]:
    """The config as plain YAML-able values (tuples as lists)."""
    return config.model_dump(mode="json")
