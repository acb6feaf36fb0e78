"""Plain MuJoCo (C) inside jitted programs: the host side of physics backend "c" (physics/c.py,
the CPU's default); its World, home, step and quiet serve backend "rollout" too.

A control step's substeps run in C for every world of a batch through one host callback
(jax.pure_callback), the worlds spread over the process's cores by mujoco.batch. A world's state
travels through the program as the bits of MuJoCo's float64 integration state
(mjSTATE_INTEGRATION: time, qpos, qvel, act, the solver's warm start, ...) held as uint32 pairs
(JAX computes in float32), so an episode goes exactly as one mj_step loop in C goes: the same
numbers bit for bit, whatever the batch, a world's place in it, the thread count or the sharding.
Nothing of it is compiled by XLA.

A world fails where MuJoCo meets a bad qpos, qvel, qacc or ctrl (it warns and resets the world;
the episode keeps the world's last good state; the warning is not printed or logged) or its state
does not fit float32.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import mujoco.batch
import numpy as np

from evoloco.physics.base import host_pytree

STATE = mujoco.mjtState.mjSTATE_INTEGRATION
BAD = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    )
)
_LOCK = threading.Lock()


class World(NamedTuple):
    """One world (or a batch, with leading axes) as an episode carries it."""

    state: jax.Array  # (2 S,) uint32: the float64 integration state's bits, S = state size
    qpos: jax.Array  # (nq,) float32
    qvel: jax.Array  # (nv,) float32
    sensordata: jax.Array  # (nsensordata,) float32
    ctrl: jax.Array  # (nu,) float32: the command of the next step

    def replace(self, **fields) -> World:
        """A copy with `fields` replaced (as mjx.Data.replace)."""
        return self._replace(**fields)


def num_threads() -> int:
    """Threads that step worlds where physics.threads is null: the cores this process may use
    (EVOLOCO_C_THREADS overrides)."""
    given = os.environ.get("EVOLOCO_C_THREADS", "")
    if given:
        if not given.isdigit() or int(given) < 1:
            raise ValueError(f"EVOLOCO_C_THREADS must be a positive integer, got {given!r}")
        return int(given)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


@host_pytree
class Stepper:
    """`substeps` mj_step calls for a batch of worlds: the host side of `step`, on
    mujoco.batch.Batch (MuJoCo's own thread pool over simulations, bit-identical to one MjData per
    world at any thread count). Backend "c"'s Physics.model: a pytree without leaves, made once
    per Engine (physics.prepare), which keeps its mujoco.batch of each batch size."""

    def __init__(self, m: mujoco.MjModel, substeps: int, threads: int | None = None):
        self.m, self.substeps = m, substeps
        self.size = mujoco.mj_stateSize(m, STATE)
        self.threads = num_threads() if threads is None else threads
        self.batches: dict[int, mujoco.batch.Batch] = {}  # by number of worlds

    def __call__(self, state: np.ndarray, ctrl: np.ndarray):
        """state (..., 2 S) uint32, ctrl (..., nu) float32 (the same leading shape: `step`'s
        callback broadcasts) -> the World after the substeps (without its ctrl) and bad (...,)
        bool, as NumPy arrays of that leading shape."""
        lead = state.shape[:-1]
        rows = np.ascontiguousarray(state).reshape(-1, 2 * self.size).view(np.float64)
        u = ctrl.reshape(-1, self.m.nu)
        with _LOCK:  # one batch call at a time (devices of a sharded study call at once)
            sims = self.batches.get(len(rows))
            if sims is None:
                sims = self.batches[len(rows)] = mujoco.batch.Batch(
                    self.m, len(rows), nthread=self.threads
                )
                sims.bind("sensordata")  # an output is copied out from the next call on
            sims.state[:] = rows
            sims.bind("ctrl")[:] = u
            sims.warning[:] = 0
            with quiet():
                sims.step(nstep=self.substeps)
            new_state = sims.state.copy()
            bad = sims.warning[:, BAD, 1].any(axis=1)
            fields = [sims.bind(name) for name in ("qpos", "qvel", "sensordata")]
            with np.errstate(over="ignore"):  # beyond float32: inf, and the world fails
                floats = [x.astype(np.float32).reshape(lead + x.shape[1:]) for x in fields]
        return (new_state.view(np.uint32).reshape(state.shape), *floats, bad.reshape(lead))


def _ignore(message: str) -> None:
    """MuJoCo's warnings while it steps (a bad state: the world is flagged failed instead)."""


@contextlib.contextmanager
def quiet():
    """MuJoCo's warnings ignored inside: no print, no MUJOCO_LOG.TXT (the world fails instead)."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(_ignore)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def home(m: mujoco.MjModel, qpos: np.ndarray, spec: mujoco.mjtState = STATE) -> World:
    """One world at `qpos` at rest, after mj_forward (its sensors read), on the default device;
    `spec`: the state it carries (STATE; the rollout backend's mjSTATE_FULLPHYSICS)."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    world = World(
        state.view(np.uint32),
        d.qpos.astype(np.float32),
        d.qvel.astype(np.float32),
        d.sensordata.astype(np.float32),
        np.zeros(m.nu, np.float32),
    )
    return jax.tree.map(lambda x: jax.device_put(x, jax.local_devices()[0]), world)


def step(run: Callable, world: World) -> tuple[World, jax.Array]:
    """`run.substeps` physics steps of one world (vmappable: batches go to C as one call) under
    its ctrl -> (the world after them, bad: MuJoCo warned of a bad state or control). `run`: a
    Stepper, or any host function of its signature (the rollout backend's)."""
    shapes = (
        jax.ShapeDtypeStruct(world.state.shape, jnp.uint32),
        jax.ShapeDtypeStruct(world.qpos.shape, jnp.float32),
        jax.ShapeDtypeStruct(world.qvel.shape, jnp.float32),
        jax.ShapeDtypeStruct(world.sensordata.shape, jnp.float32),
        jax.ShapeDtypeStruct((), jnp.bool_),
    )
    state, qpos, qvel, sensordata, bad = jax.pure_callback(
        run, shapes, world.state, world.ctrl, vmap_method="broadcast_all"
    )
    return World(state, qpos, qvel, sensordata, world.ctrl), bad
