"""The physics backends, one module each behind one interface (`base.Backend`), and the one call
that chooses among them and builds one (`prepare` -> `Engine`, in engine.py).

  c        plain MuJoCo in C through a host callback (mujoco_c.py): the CPU's default
  jax      MJX's JAX implementation: any device
  warp     MJX's Warp implementation: NVIDIA GPUs (the CPU too, slowly)
  rollout  MuJoCo's own multi-threaded rollout (mujoco.rollout) through a host callback

A backend's name is the `physics.impl` a run records in its config.yaml; "auto" stands for the
fastest measured here and is resolved once, by `prepare`, when a run starts.
"""

from __future__ import annotations

from evoloco.physics import c, mjx_jax, mjx_warp, mujoco_c, mujoco_rollout
from evoloco.physics.base import Backend, Physics, home_qpos
from evoloco.physics.engine import (
    AUTO,
    BACKENDS,
    IMPLS,
    Engine,
    Settings,
    holds_batch,
    prepare,
    resolve,
    with_model,
)

__all__ = [
    "AUTO", "BACKENDS", "IMPLS", "Backend", "Engine", "Physics", "Settings", "c", "holds_batch",
    "home_qpos", "mjx_jax", "mjx_warp", "mujoco_c", "mujoco_rollout", "prepare", "resolve",
    "with_model",
]  # fmt: skip
