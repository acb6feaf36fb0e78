"""Backend "rollout": MuJoCo's own multi-threaded rollout module (`mujoco.rollout`), the CPU
anchor users compare against, running each control step's substeps for a batch of worlds from
inside the jitted program (one host callback, as backend "c" does through physics/mujoco_c.py).

mujoco.rollout takes and gives back the physics state (mjSTATE_FULLPHYSICS: time, qpos, qvel,
act, ...), not the constraint solver's warm start (qacc_warmstart), so the first substep of each
control step starts the solver cold. The physics is plain mj_step in float64, bit for bit an
mj_step loop that zeroes qacc_warmstart before each control step, at any batch, position or thread
count; against backend "c" (which carries the warm start) it differs by the solver's tolerance, a
difference that contact chaos grows over an episode (tests/test_mujoco_rollout.py measures it).

mujoco.rollout stops a world at MuJoCo's first warning, and a bad qpos, qvel or qacc resets it;
either leaves the world's clock short of the control step's end, and the world fails (the episode
keeps its last good state; the warning is not printed or logged). The one case the clock cannot
show: a reset in the very first physics step of an episode of substeps 1.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

import jax
import mujoco
import mujoco.rollout
import numpy as np

from evoloco import creature
from evoloco.physics import mujoco_c
from evoloco.physics.base import (
    Backend,
    home_qpos,
    host_pytree,
    keep_whole_world,
    no_capacity,
    no_put_options,
)

if TYPE_CHECKING:
    from evoloco.physics.engine import Settings

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_LOCK = threading.Lock()


@host_pytree
class Roller:
    """`substeps` mj_step calls for a batch of worlds by mujoco.rollout (its thread pool over
    worlds, kept): the host side of `advance`, with the signature of mujoco_c.Stepper. Backend
    "rollout"'s Physics.model: a pytree without leaves, made once per Engine."""

    def __init__(self, m: mujoco.MjModel, substeps: int, threads: int | None = None):
        self.m, self.substeps = m, substeps
        self.size = mujoco.mj_stateSize(m, STATE)
        self.threads = mujoco_c.num_threads() if threads is None else threads
        # nthread 0: the calling thread steps every world
        self.pool = mujoco.rollout.Rollout(nthread=self.threads if self.threads > 1 else 0)
        self.datas = [mujoco.MjData(m) for _ in range(self.threads)]
        self.qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        self.qvel_at = self.qpos_at + m.nq

    def __call__(self, state: np.ndarray, ctrl: np.ndarray):
        """state (..., 2 S) uint32 (S = FULLPHYSICS size), ctrl (..., nu) float32 -> (state,
        qpos, qvel, sensordata, bad (...,)) after the substeps, as NumPy arrays of that shape."""
        lead = state.shape[:-1]
        rows = np.ascontiguousarray(state).reshape(-1, 2 * self.size).view(np.float64)
        n, m = len(rows), self.m
        control = np.repeat(np.asarray(ctrl, np.float64).reshape(n, 1, m.nu), self.substeps, axis=1)
        states = np.empty((n, self.substeps, self.size))
        sensors = np.empty((n, self.substeps, m.nsensordata))
        with _LOCK, mujoco_c.quiet():  # one call at a time: the pool and its MjData are shared
            self.pool.rollout(
                [m] * n,
                self.datas,
                rows,
                control,
                skip_checks=True,
                nstep=self.substeps,
                state=states,
                sensordata=sensors,
            )
        end = states[:, -1]
        clock = rows[:, 0].copy()
        for _ in range(self.substeps):  # as mj_step advances it: time += timestep
            clock += m.opt.timestep
        bad = end[:, 0] != clock
        fields = (
            end[:, self.qpos_at : self.qvel_at],
            end[:, self.qvel_at : self.qvel_at + m.nv],
            sensors[:, -1],
        )
        with np.errstate(over="ignore"):  # beyond float32: inf, and the world fails
            floats = [x.astype(np.float32).reshape(lead + x.shape[1:]) for x in fields]
        return (np.ascontiguousarray(end).view(np.uint32).reshape(state.shape), *floats,
                bad.reshape(lead))  # fmt: skip


def roller(
    spec: creature.QuadrupedSpec, settings: Settings, m: mujoco.MjModel, put_options: dict
) -> Roller:
    """The Physics.model of backend "rollout": the host model's Roller, on settings.threads
    threads (null: mujoco_c.num_threads())."""
    no_put_options(put_options)
    return Roller(m, spec.substeps, settings.threads)


def home(m: mujoco.MjModel, model: Roller, batch: int | None) -> mujoco_c.World:
    """One world at home, carrying the FULLPHYSICS state (the batch broadcasts it)."""
    return mujoco_c.home(m, home_qpos(m), STATE)


def advance(spec: creature.QuadrupedSpec, model: Roller, world: mujoco_c.World, ctrl: jax.Array):
    """spec.substeps mj_step calls by mujoco.rollout under `ctrl` -> (world, bad: MuJoCo reset or
    stopped the world)."""
    return mujoco_c.step(model, world.replace(ctrl=ctrl))


BACKEND = Backend(
    name="rollout",
    home_axis=None,
    calls_host=True,
    libraries=("mujoco",),
    # a reset (bad qpos, qvel, qacc) always; any warning where it stops the world before the end
    failure_flags=tuple(w for w in mujoco.mjtWarning.__members__ if w != "mjNWARNING"),
    capacity=no_capacity,
    model=roller,
    home=home,
    advance=advance,
    freeze=keep_whole_world,
    replay_note="MuJoCo's rollout steps each world on its own, bit for bit at any batch position, "
    "so the batch is not the cause: compare versions.json with this machine's versions.",
)
