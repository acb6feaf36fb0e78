"""What every physics backend is (`Backend`), what an episode holds of one (`Physics`), and the
helpers several backends share."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from evoloco import creature

if TYPE_CHECKING:
    from evoloco.physics.engine import Settings


class Physics(NamedTuple):
    """What an episode needs from the model. A pytree: pass it into jitted functions."""

    model: Any  # the device model (an mjx.Model), or the host backends' stepper (a pytree
    # without leaves: mujoco_c.Stepper, mujoco_rollout.Roller), which holds the host model
    home: Any  # the home world, or `batch` worlds on axis 0 (Backend.home_axis)


class Backend(NamedTuple):
    """One physics implementation: what an episode and a study ask of it.

    World: the backend's state of one world (mjx.Data, mujoco_c.World), with qpos, qvel,
    sensordata and ctrl fields and `replace(**fields)`; under vmap in an episode.
    """

    name: str  # the `physics.impl` value, recorded in a run's config.yaml
    home_axis: int | None  # batch axis of the home state: 0 (it holds the batch) or None (one)
    calls_host: bool  # its programs call back into Python: JAX's persistent cache keeps none
    libraries: tuple[str, ...]  # the distributions its numbers depend on (a resume checks them)
    failure_flags: tuple[str, ...]  # what raises `advance`'s bad flag (MuJoCo warnings); besides
    # these, an episode fails any world whose state or command goes non-finite
    capacity: Callable[[int], dict[str, int]]  # batch -> sizes the engine allocates (Warp's)
    model: Callable[[creature.QuadrupedSpec, Settings, mujoco.MjModel, dict], Any]
    # (spec, settings, host model, put_model options) -> Physics.model
    home: Callable[[mujoco.MjModel, Any, int | None], Any]  # (m, model, batch) -> world(s)
    advance: Callable[[creature.QuadrupedSpec, Any, Any, jax.Array], tuple[Any, Any]]
    # (spec, model, world, ctrl (nu,)) -> (the world after spec.substeps steps, bad ())
    freeze: Callable[[Any, Any, jax.Array], Any]  # (world before, after, failed) -> kept world
    replay_note: str  # why a best genome replayed alone can miss its recorded f1 (report.py)


def home_qpos(m: mujoco.MjModel) -> np.ndarray:
    """The model's "home" keyframe qpos, else qpos0."""
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    return m.key_qpos[key].copy() if key >= 0 else m.qpos0.copy()


def no_capacity(batch: int) -> dict[str, int]:
    """A backend that allocates as it goes: nothing to size."""
    return {}


def no_put_options(options: dict) -> None:
    """A host backend has no device model to pass put_model options to: refuse any."""
    if options:
        raise ValueError(f"a host backend takes no put_model options, got {sorted(options)}")


def keep_whole_world(before, after, failed: jax.Array):
    """A failed world keeps all of its last good state (a host backend's float64 state too)."""
    return jax.tree.map(lambda old, new: jnp.where(failed, old, new), before, after)


def host_pytree(cls: type) -> type:
    """Register `cls` as a pytree without leaves whose instance is its own static part: a host
    stepper travels inside Physics through jit, vmap and shard_map as part of the tree's
    structure (compared by identity), adding no argument to a program."""
    jax.tree_util.register_pytree_node(cls, lambda x: ((), x), lambda x, _: x)
    return cls
