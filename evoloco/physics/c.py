"""Backend "c": plain MuJoCo in C through one host callback per control step (physics/mujoco_c.py,
mujoco.batch), the CPU's default. Bit for bit an mj_step loop, whatever the batch or threads."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco

from evoloco import creature
from evoloco.physics import mujoco_c
from evoloco.physics.base import Backend, home_qpos, keep_whole_world, no_capacity, no_put_options

if TYPE_CHECKING:
    from evoloco.physics.engine import Settings


def stepper(
    spec: creature.QuadrupedSpec, settings: Settings, m: mujoco.MjModel, put_options: dict
) -> mujoco_c.Stepper:
    """The Physics.model of backend "c": the host model's Stepper, on settings.threads threads
    (null: mujoco_c.num_threads())."""
    no_put_options(put_options)
    return mujoco_c.Stepper(m, spec.substeps, settings.threads)


def home(m: mujoco.MjModel, model: mujoco_c.Stepper, batch: int | None) -> mujoco_c.World:
    """One world at home (the batch broadcasts it)."""
    return mujoco_c.home(m, home_qpos(m))


def advance(spec: creature.QuadrupedSpec, model: mujoco_c.Stepper, world: mujoco_c.World, ctrl):
    """spec.substeps mj_step calls under `ctrl` -> (world, bad: MuJoCo warned of a bad state)."""
    return mujoco_c.step(model, world.replace(ctrl=ctrl))


BACKEND = Backend(
    name="c",
    home_axis=None,
    calls_host=True,
    libraries=("mujoco",),
    failure_flags=tuple(mujoco.mjtWarning(w).name for w in mujoco_c.BAD),
    capacity=no_capacity,
    model=stepper,
    home=home,
    advance=advance,
    freeze=keep_whole_world,
    replay_note="Plain MuJoCo steps each world on its own, bit for bit at any batch position, "
    "so the batch is not the cause: compare versions.json with this machine's versions.",
)
