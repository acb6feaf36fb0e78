"""The environment variables that steer a run (EVOLOCO_*), validated like a config section and
recorded in a run's versions.json, and the ones checked but not recorded (the compile cache,
MUJOCO_GL)."""

from __future__ import annotations

import math
import os
from typing import Any

import pydantic
from pydantic import BaseModel, Field

from evoloco.config_errors import INT32, ConfigError, clip, describe
from evoloco.config_schema import STRICT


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
        what = describe(field.annotation, field.metadata).removeprefix("null or ")
        if name == "EVOLOCO_MEMORY_LIMIT":
            what = "a whole number of bytes >= 1 and < 2^63, e.g. 8G, 512M or 1e9"
        raise ConfigError(f"{name} must be {what}, got {env[name]!r}") from None
