"""Backend "warp": MJX's Warp implementation (MuJoCo Warp's kernels as foreign calls; NVIDIA GPUs,
and the CPU too, slowly): a control step's substeps fused into one call (`warp_steps`), and
MuJoCo Warp's deterministic mode (physics.deterministic, `determinism_flags`)."""

from __future__ import annotations

import functools
import importlib
import types
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import mujoco

from evoloco import creature
from evoloco.physics.base import Backend
from evoloco.physics.mjx_jax import home_world, keep_qpos_qvel, promotion, put_model

if TYPE_CHECKING:
    from mujoco import mjx

    from evoloco.physics.engine import Settings

# MuJoCo Warp's opt.deterministic (DeterminismType) by name; a setting joins names with "+"
DETERMINISM = {"none": 0, "contacts": 1, "constraint": 2, "atomics": 4, "all": 7}


def check_determinism(setting: Any) -> None:
    """ValueError unless `setting` is a physics.deterministic value: "none", "all", or names of
    DETERMINISM joined by "+" ("contacts+constraint"), "none" alone."""
    parts = setting.split("+") if isinstance(setting, str) else [None]
    if any(p not in DETERMINISM for p in parts) or (len(parts) > 1 and "none" in parts):
        raise ValueError(
            f"deterministic must be one of {tuple(DETERMINISM)} or names joined by '+' (e.g. "
            f"'contacts+constraint'), got {setting!r}"
        )


def determinism_flags(setting: str) -> int:
    """A physics.deterministic setting as MuJoCo Warp's DeterminismType bitmask:
    "none" -> 0, "contacts" -> 1, "constraint" -> 2, "atomics" -> 4, "all" -> 7; names joined
    by "+" are or-ed ("contacts+constraint" -> 3)."""
    flags = 0
    for name in setting.split("+"):
        flags |= DETERMINISM[name]
    return flags


def with_options(model: mjx.Model, **options) -> mjx.Model:
    """A Warp mjx.Model with MuJoCo Warp options (model.opt._impl fields) replaced."""
    return model.replace(opt=model.opt.replace(_impl=model.opt._impl.replace(**options)))


def with_determinism(model: mjx.Model, setting: str) -> mjx.Model:
    """A Warp mjx.Model with opt.deterministic set from `setting` (physics.deterministic)."""
    return with_options(model, deterministic=determinism_flags(setting))


def warp_sizes(batch: int) -> dict[str, int]:
    """Contact and constraint capacities for MJX-Warp: 9 box-floor pairs x 4 points per world."""
    return dict(naconmax=batch * 40, njmax=200)


def device_model(
    spec: creature.QuadrupedSpec, settings: Settings, m: mujoco.MjModel, put_options: dict
) -> mjx.Model:
    """The Warp mjx.Model with the settings' deterministic mode."""
    return with_determinism(put_model(m, "warp", **put_options), settings.deterministic)


def home(m: mujoco.MjModel, model: mjx.Model, batch: int | None) -> mjx.Data:
    """`batch` worlds at home on the device (Warp's data holds the batch: axis 0)."""
    if batch is None:
        raise ValueError("impl='warp' needs the batch size")
    return jax.jit(jax.vmap(home_world(m, model, "warp", warp_sizes(batch))))(jnp.arange(batch))


@functools.lru_cache(maxsize=8)
def warp_steps(substeps: int):
    """`step(model, data)`: `substeps` physics steps of MJX's Warp implementation in one call.

    MJX wraps each MuJoCo Warp step in one foreign call (one CUDA graph on a GPU); this is MJX's
    own generated step (mujoco.mjx.warp.forward, mujoco-mjx 3.17) with MuJoCo Warp's step
    repeated inside it: the same kernels in the same order as `substeps` calls of mjx.step (so the
    same numbers), in one foreign call and one graph. Batched under jax.vmap like mjx.step.
    """
    forward = importlib.import_module("mujoco.mjx.warp.forward")
    ffi = importlib.import_module("mujoco.mjx.warp.ffi")
    one_step = forward.mjwarp.step

    def repeated(m, d):
        for _ in range(substeps):
            one_step(m, d)

    names = dict(vars(forward), mjwarp=types.SimpleNamespace(step=repeated))
    one_shim = forward._step_shim.__wrapped__
    shim = types.FunctionType(one_shim.__code__, names, f"_step_x{substeps}_shim")
    shim.__annotations__ = one_shim.__annotations__
    names["_step_shim"] = ffi.format_args_for_warp(shim)
    impl = types.FunctionType(forward._step_jax_impl.__code__, names)

    @jax.custom_batching.custom_vmap
    @ffi.marshal_jax_warp_callable
    def step(m, d):
        return impl(m, d)

    @step.def_vmap
    @ffi.marshal_custom_vmap
    def step_vmap(axis_size, is_batched, m, d):
        return step(m, d), is_batched[1]

    return step


def advance(spec: creature.QuadrupedSpec, model: mjx.Model, d: mjx.Data, ctrl):
    """The substeps in one foreign call (`warp_steps`) under `ctrl` -> (world, bad: False)."""
    with promotion():
        return warp_steps(spec.substeps)(model, d.replace(ctrl=ctrl)), False


BACKEND = Backend(
    name="warp",
    home_axis=0,
    calls_host=False,
    libraries=("mujoco", "mujoco-mjx", "warp-lang"),
    failure_flags=(),
    capacity=warp_sizes,
    model=device_model,
    home=home,
    advance=advance,
    freeze=keep_qpos_qvel,
    replay_note="MJX-Warp simulates each world on its own; on a GPU its contact sums may still "
    "add in another order from run to run unless physics.deterministic is on.",
)
