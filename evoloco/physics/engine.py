"""The physics settings of a study (`Settings`, a config's `physics:` section) and the one call
that turns them into what its programs simulate with (`prepare` -> `Engine`): "auto" resolved,
the host model built, the backend's device model (or host stepper) and home state made, once.

The Engine is what travels: rollout, devices, study, programs, report and the benchmarks take
it, and none of them looks a backend up by name.
"""

from __future__ import annotations

import dataclasses
import importlib.util

import jax
import mujoco
import numpy as np

from evoloco import creature
from evoloco.physics import c, mjx_jax, mjx_warp, mujoco_rollout
from evoloco.physics.base import Backend, Physics

AUTO = "auto"
BACKENDS: dict[str, Backend] = {
    b.BACKEND.name: b.BACKEND for b in (c, mjx_jax, mjx_warp, mujoco_rollout)
}
IMPLS = (AUTO, *BACKENDS)


@dataclasses.dataclass(frozen=True)
class Settings:
    """How the creature is simulated (the `physics:` section of a config); none of it is the
    creature itself. Older configs named impl and deterministic under `creature:`."""

    # the backend: "c" (plain MuJoCo through a host callback, physics/mujoco_c.py: the CPU),
    # "jax" (MJX, anywhere), "warp" (MJX-Warp: NVIDIA GPUs; the CPU too, slowly), "rollout"
    # (MuJoCo's own mujoco.rollout through a host callback: the CPU) or "auto" (`resolve`: C on
    # the CPU, Warp on an NVIDIA GPU where warp-lang is installed, 7x faster there on the thesis
    # design, benchmarks/results/loop_*_h200.json; JAX elsewhere)
    impl: str = AUTO
    # MuJoCo Warp's deterministic execution (impl "warp"; C and MJX-JAX are deterministic
    # already): "none", "all", or any of "contacts" (contacts in a stable geometric order),
    # "constraint" (constraint rows in a canonical order), "atomics" (float reductions that do not
    # depend on the launch) joined by "+", e.g. "contacts+constraint". mjx_warp.determinism_flags
    # maps it to opt.deterministic; its cost and effect on a GPU: benchmarks/NOTES.md (issue 28)
    deterministic: str = "none"
    # threads stepping the worlds of the host backends (c, rollout); null: EVOLOCO_C_THREADS, else
    # the cores this process may use. Bit for bit the same results at any count.
    threads: int | None = None

    def __post_init__(self):
        if self.impl not in IMPLS:
            raise ValueError(f"impl must be one of {IMPLS}, got {self.impl!r}")
        mjx_warp.check_determinism(self.deterministic)
        t = self.threads
        if t is not None and (isinstance(t, bool) or not isinstance(t, int) or not 1 <= t < 2**31):
            raise ValueError(f"threads must be null or an integer in [1, 2^31), got {t!r}")


def resolve(impl: str) -> str:
    """The backend "auto" stands for here, the fastest measured (benchmarks/NOTES.md): "c" on the
    CPU (an uninterrupted mj_step loop's bits; "rollout", a cold-started one, measured 0.92-1.4x
    its speed: benchmarks/NOTES.md, issue 30), "warp" on an NVIDIA GPU where warp-lang is
    installed, else "jax"; other names unchanged."""
    if impl != AUTO:
        return impl
    if jax.default_backend() == "cpu":
        return c.BACKEND.name
    nvidia = any(d.platform == "gpu" and "NVIDIA" in d.device_kind for d in jax.devices())
    if nvidia and importlib.util.find_spec("warp") is not None:
        return mjx_warp.BACKEND.name
    return mjx_jax.BACKEND.name


@dataclasses.dataclass(frozen=True, eq=False)
class Engine:
    """A study's physics, resolved and built (`prepare`). A pytree: its leaves are the device
    model's and the home state's arrays (`physics`); the rest is static, so jit, vmap and
    shard_map take an Engine as they take a Physics. Compared by identity: make one, reuse it."""

    physics: Physics  # the device model (or host stepper) and the home world(s)
    spec: creature.QuadrupedSpec
    settings: Settings  # impl concrete
    backend: Backend
    host: mujoco.MjModel  # the host model it was built from
    batch: int | None  # worlds the home holds (Backend.home_axis), None: one, broadcast

    @property
    def impl(self) -> str:
        """The backend's name, as a run's config.yaml records it."""
        return self.backend.name

    @property
    def qpos_index(self) -> np.ndarray:
        """qpos addresses of the 8 hinges in sensor order, int (8,)."""
        return creature.joint_qpos_indices(self.host)


jax.tree_util.register_dataclass(
    Engine, data_fields=["physics"], meta_fields=["spec", "settings", "backend", "host", "batch"]
)


def prepare(
    spec: creature.QuadrupedSpec,
    settings: Settings,
    batch: int | None = None,
    host: mujoco.MjModel | None = None,
    put_options: dict | None = None,
) -> Engine:
    """The Engine of `spec` under `settings` ("auto" resolved here) for batches of `batch` worlds
    (used where the backend's home holds the batch, Backend.home_axis; MJX-Warp needs it).

    host: the host model (default creature.build_model(spec)); put_options: more keywords of
    mjx.put_model for the MJX backends (benchmarks/latency.py). Raises ValueError for MJX-Warp
    without a batch."""
    settings = dataclasses.replace(settings, impl=resolve(settings.impl))
    backend = BACKENDS[settings.impl]
    m = creature.build_model(spec) if host is None else host
    model = backend.model(spec, settings, m, dict(put_options or {}))
    batch = batch if backend.home_axis is not None else None
    return Engine(Physics(model, backend.home(m, model, batch)), spec, settings, backend, m, batch)


def holds_batch(settings: Settings) -> bool:
    """Whether the backend of `settings` ("auto" resolved) keeps its batch of worlds in its home
    state (Backend.home_axis), so that one of its Engines serves one batch size (MJX-Warp)."""
    return BACKENDS[resolve(settings.impl)].home_axis is not None


def with_model(engine: Engine, model) -> Engine:
    """`engine` with another device model of the same backend (e.g. mjx_warp.with_options of its
    own) and the home made again from it."""
    home = engine.backend.home(engine.host, model, engine.batch)
    return dataclasses.replace(engine, physics=Physics(model, home))
