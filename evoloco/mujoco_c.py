"""Plain MuJoCo (C) inside jitted programs: the physics implementation "c", the CPU's default.

A control step's substeps run in C for every world of a batch through one host callback
(jax.pure_callback), the worlds spread over the process's cores. A world's state travels through
the program as the bits of MuJoCo's float64 integration state (mjSTATE_INTEGRATION: time, qpos,
qvel, act, the solver's warm start, ...) held as uint32 pairs (JAX computes in float32), so an
episode goes exactly as one mj_step loop in C goes: the same numbers bit for bit, whatever the
batch, a world's place in it, the thread count or the sharding. Nothing of it is compiled by XLA.

A world fails where MuJoCo meets a bad qpos, qvel, qacc or ctrl (it warns and resets the world;
the episode keeps the world's last good state) or its state does not fit float32.
"""

from __future__ import annotations

import concurrent.futures
import functools
import os
import queue
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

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
# worlds per task handed to a thread: fewer tasks than worlds keeps Python's share small
WORLDS_PER_TASK = 16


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
    """Threads that step worlds: the cores this process may use (EVOLOCO_C_THREADS overrides)."""
    given = os.environ.get("EVOLOCO_C_THREADS", "")
    if given:
        return max(1, int(given))
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


class Stepper:
    """`substeps` mj_step calls for a batch of worlds: the host side of `step`."""

    def __init__(self, m: mujoco.MjModel, substeps: int, threads: int | None = None):
        self.m, self.substeps = m, substeps
        self.size = mujoco.mj_stateSize(m, STATE)
        self.datas: queue.SimpleQueue[mujoco.MjData] = queue.SimpleQueue()
        self.threads = num_threads() if threads is None else threads
        self.pool = (
            concurrent.futures.ThreadPoolExecutor(self.threads, thread_name_prefix="evoloco-c")
            if self.threads > 1
            else None
        )

    def _run(self, rows: range, state, ctrl, out) -> None:
        """Step worlds `rows` of `state` (B, S) float64 under `ctrl` (B, nu) into `out`."""
        m = self.m
        try:
            d = self.datas.get_nowait()
        except queue.Empty:
            d = mujoco.MjData(m)
        new_state, qpos, qvel, sensordata, bad = out
        warning = d.warning
        for i in rows:
            mujoco.mj_setState(m, d, state[i], STATE)
            d.ctrl[:] = ctrl[i]
            before = [warning[w].number for w in BAD]
            mujoco.mj_step(m, d, self.substeps)
            bad[i] = [warning[w].number for w in BAD] != before
            mujoco.mj_getState(m, d, new_state[i], STATE)
            qpos[i], qvel[i], sensordata[i] = d.qpos, d.qvel, d.sensordata
        self.datas.put(d)

    def __call__(self, state: np.ndarray, ctrl: np.ndarray):
        """state (..., 2 S) uint32, ctrl (..., nu) float32 -> the World after the substeps
        (without its ctrl) and bad (...,) bool, as NumPy arrays of the same leading shape."""
        lead = state.shape[:-1]
        s = np.ascontiguousarray(state).reshape(-1, 2 * self.size).view(np.float64)
        u = np.broadcast_to(ctrl, lead + ctrl.shape[-1:]).reshape(-1, self.m.nu)
        b = s.shape[0]
        m = self.m
        out = (
            np.empty_like(s),
            np.empty((b, m.nq)),
            np.empty((b, m.nv)),
            np.empty((b, m.nsensordata)),
            np.zeros(b, bool),
        )
        tasks = [range(i, min(i + WORLDS_PER_TASK, b)) for i in range(0, b, WORLDS_PER_TASK)]
        if self.pool is None or len(tasks) == 1:
            for rows in tasks:
                self._run(rows, s, u, out)
        else:
            for done in [self.pool.submit(self._run, rows, s, u, out) for rows in tasks]:
                done.result()
        new_state, qpos, qvel, sensordata, bad = out
        with np.errstate(over="ignore"):  # a value beyond float32 becomes inf: the world fails
            floats = [
                x.astype(np.float32).reshape(lead + x.shape[1:]) for x in (qpos, qvel, sensordata)
            ]
        return (
            new_state.view(np.uint32).reshape(lead + (2 * self.size,)),
            *floats,
            bad.reshape(lead),
        )


@functools.lru_cache(maxsize=16)
def stepper(m: mujoco.MjModel, substeps: int) -> Stepper:
    """The Stepper of a host model (cached: one thread pool and MjData pool per model)."""
    return Stepper(m, substeps)


def home(m: mujoco.MjModel, qpos: np.ndarray) -> World:
    """One world at `qpos` at rest, after mj_forward (its sensors read), on the default device."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    state = np.empty(mujoco.mj_stateSize(m, STATE))
    mujoco.mj_getState(m, d, state, STATE)
    world = World(
        state.view(np.uint32),
        d.qpos.astype(np.float32),
        d.qvel.astype(np.float32),
        d.sensordata.astype(np.float32),
        np.zeros(m.nu, np.float32),
    )
    return jax.tree.map(lambda x: jax.device_put(x, jax.local_devices()[0]), world)


def step(run: Stepper, world: World) -> tuple[World, jax.Array]:
    """`run.substeps` physics steps of one world (vmappable: batches go to C as one call) under
    its ctrl -> (the world after them, bad: MuJoCo warned of a bad state or control)."""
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
