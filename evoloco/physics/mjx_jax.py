"""Backend "jax": MJX's JAX implementation (XLA compiles the physics, on any device). Also the
MJX helpers that backend "warp" shares: the lazy import of mujoco.mjx, its dtype promotion, the
device model and home world."""

from __future__ import annotations

import contextlib
import functools
import importlib
import importlib.util
import io
import os
import sys
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import mujoco

from evoloco import creature
from evoloco.physics.base import Backend, home_qpos, no_capacity

if TYPE_CHECKING:  # imported on first use: `mjx`
    from mujoco import mjx as mjx_module


def _quiet_import_mjx():
    """mujoco.mjx, without the two lines it prints on stdout when the optional warp-lang is not
    installed ("Failed to import warp: No module named 'warp'", and the same for mujoco_warp).
    Anything else it prints, and those lines too where warp is installed (a real failure) or
    EVOLOCO_VERBOSE=1, is passed on."""
    if "mujoco.mjx" in sys.modules or os.environ.get("EVOLOCO_VERBOSE", "0") not in ("", "0"):
        return importlib.import_module("mujoco.mjx")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        module = importlib.import_module("mujoco.mjx")
    warp_absent = importlib.util.find_spec("warp") is None
    expected = ("Failed to import warp:", "Failed to import mujoco_warp:")
    for line in printed.getvalue().splitlines():
        if not (warp_absent and line.startswith(expected)):
            print(line)
    return module


@functools.cache
def mjx():
    """mujoco.mjx, imported on first use (about 3 s: the host backends do without it)."""
    return _quiet_import_mjx()


def promotion():
    """MJX mixes dtypes implicitly; let it, even where the caller runs with strict promotion."""
    return jax.numpy_dtype_promotion("standard")


def put_model(m: mujoco.MjModel, impl: str, **options) -> mjx_module.Model:
    """The device model of MJX implementation `impl` ("jax", "warp"); `options`: more keywords
    of mjx.put_model (benchmarks/latency.py: Warp's graph_mode)."""
    # MJX's default device, jax.devices()[0], belongs to another process on all hosts but one
    return mjx().put_model(m, device=jax.local_devices()[0], impl=impl, **options)


def home_world(m: mujoco.MjModel, model: mjx_module.Model, impl: str, sizes: dict):
    """`f(_) -> mjx.Data`: one world at home after mjx.forward, for jit (and vmap over a batch);
    `sizes`: make_data's capacities (Backend.capacity)."""
    qpos = jnp.asarray(home_qpos(m), jnp.float32)
    mjx_ = mjx()

    def world(_):
        with promotion():
            d = mjx_.make_data(m, device=jax.local_devices()[0], impl=impl, **sizes).replace(
                qpos=qpos
            )
            return mjx_.forward(model, d)

    return world


def home(m: mujoco.MjModel, model: mjx_module.Model, batch: int | None) -> mjx_module.Data:
    """One world at home on the device (the batch broadcasts it)."""
    return jax.jit(home_world(m, model, "jax", {}))(0)


def advance(spec: creature.QuadrupedSpec, model: mjx_module.Model, d: mjx_module.Data, ctrl):
    """spec.substeps mjx.step calls (a lax.scan) under `ctrl` -> (world, bad: False)."""

    def physics_step(d, _):
        with promotion():
            return mjx().step(model, d), None

    return jax.lax.scan(physics_step, d.replace(ctrl=ctrl), None, length=spec.substeps)[0], False


def keep_qpos_qvel(before: mjx_module.Data, after: mjx_module.Data, failed: jax.Array):
    """A failed world keeps its last finite qpos and qvel (all the next step integrates from)."""
    return after.replace(
        qpos=jnp.where(failed, before.qpos, after.qpos),
        qvel=jnp.where(failed, before.qvel, after.qvel),
    )


BACKEND = Backend(
    name="jax",
    home_axis=None,
    calls_host=False,
    libraries=("mujoco", "mujoco-mjx"),
    failure_flags=(),
    capacity=no_capacity,
    model=lambda spec, settings, m, put_options: put_model(m, "jax", **put_options),
    home=home,
    advance=advance,
    freeze=keep_qpos_qvel,
    replay_note="MJX-JAX rounds differently at different positions of a batch, and contact "
    "amplifies it.",
)
