"""Rollouts: genomes -> trajectories and fitness (SPEC section 3, DESIGN "rollout"), on any
physics backend (evoloco.physics: "c", the CPU's default, "jax", "warp", "rollout").

A control step reads the 12 controller inputs from the current state (joint angles from qpos,
touch as `sensordata > 0` from the last physics step's contacts), runs the controller, sets the
servo targets to 10 y - 5 rad/s and advances the physics by `substeps` steps. An episode starts
from the model's "home" keyframe. A world whose state or command goes non-finite (or that its
backend flags bad) is frozen at its last finite state, flagged `failed`, and given the worst f1
(distance 0).

`simulate` and `evaluate` take physics options as keywords (QuadrupedSpec and physics.Settings
field names) and keep the Engine they prepare (`engine`); `episode_batch` and `trajectory` are
the pure cores that take an explicit `physics.Engine` (physics.prepare), for use inside one's own
jitted programs.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import controllers, creature, physics
from evoloco.genome import Genome, num_active_hidden

NUM_SENSORS = 12


class Trajectory(NamedTuple):
    """One episode. T = steps."""

    torso_xy: jax.Array  # (T+1, 2) m
    sensors: jax.Array  # (T+1, 12) controller inputs: 8 joint angles (rad), 4 touch in {0, 1}
    ctrl: jax.Array  # (T, 8) servo targets, rad/s
    qpos: jax.Array  # (T+1, nq)
    failed: jax.Array  # () bool


class Fitness(NamedTuple):
    distance: jax.Array  # (N,) f1, metres, maximised; 0 for a failed simulation
    hidden: jax.Array  # (N,) f2, active hidden units, minimised
    failed: jax.Array  # (N,) bool: the simulation went non-finite


SPEC_FIELDS = tuple(f.name for f in dataclasses.fields(creature.QuadrupedSpec))
SETTINGS_FIELDS = tuple(f.name for f in dataclasses.fields(physics.Settings))


def options(**physics_options) -> tuple[creature.QuadrupedSpec, physics.Settings]:
    """The QuadrupedSpec and physics.Settings of keyword options (their field names, e.g.
    substeps=2, impl="c"), defaults elsewhere; unknown names raise TypeError."""
    unknown = sorted(set(physics_options) - {*SPEC_FIELDS, *SETTINGS_FIELDS})
    if unknown:
        raise TypeError(
            f"unknown physics options {unknown}; allowed: {sorted(SPEC_FIELDS + SETTINGS_FIELDS)}"
        )
    spec = {k: v for k, v in physics_options.items() if k in SPEC_FIELDS}
    settings = {k: v for k, v in physics_options.items() if k in SETTINGS_FIELDS}
    return creature.QuadrupedSpec(**spec), physics.Settings(**settings)


def engine(
    spec: creature.QuadrupedSpec, settings: physics.Settings, batch: int | None = None
) -> physics.Engine:
    """physics.prepare(spec, settings, batch), kept: `evaluate` and `simulate` called again with
    the same options reuse the Engine, and so their compiled programs; one Engine serves every
    batch size where the backend's home is one world (physics.holds_batch)."""
    return _engine(spec, settings, batch if physics.holds_batch(settings) else None)


@functools.lru_cache(maxsize=16)
def _engine(spec, settings, batch):
    return physics.prepare(spec, settings, batch)


def sense(d: Any, qpos_index: np.ndarray) -> jax.Array:
    """The 12 controller inputs of one world (a backend's World: mjx.Data, mujoco_c.World):
    joint angles x1..x8, binary touch x9..x12."""
    touch = (d.sensordata[8:NUM_SENSORS] > 0).astype(jnp.float32)
    return jnp.concatenate([d.qpos[qpos_index], touch])


def _finite(d: Any) -> jax.Array:
    return jnp.isfinite(d.qpos).all() & jnp.isfinite(d.qvel).all()


def _episode(
    model,
    home,
    g: Genome,
    arch: jax.Array,
    steps: int,
    engine: physics.Engine,
    qpos_index: np.ndarray,
    record: bool,
):
    """One world's episode on the engine's backend (its static part: `model` and `home` come
    explicitly, for vmap's in_axes); vmapped by callers. Returns (final carry, per-step records
    or None)."""
    num_hidden = g.rho.shape[-1]
    backend, spec = engine.backend, engine.spec

    def control_step(carry, _):
        d, context, failed = carry
        x = sense(d, qpos_index)
        y, context = controllers.forward(g, arch, x, context)
        target = controllers.motor_targets(y, spec.max_speed)
        d_next, bad = backend.advance(spec, model, d, target)
        # a non-finite command fails the world too: Warp's clamps turn NaN into a bound
        failed = failed | bad | ~_finite(d_next) | ~jnp.isfinite(target).all()
        d_next = backend.freeze(d, d_next, failed)
        out = (d_next.qpos, sense(d_next, qpos_index), target) if record else None
        return (d_next, context, failed), out

    carry0 = (home, jnp.zeros(num_hidden, jnp.float32), jnp.zeros((), bool))
    return jax.lax.scan(control_step, carry0, None, length=steps)


def _episode_of(engine: physics.Engine, steps: int, record: bool):
    """`_episode` with the engine's static settings bound: (model, home, genome, arch) -> ..."""
    return functools.partial(
        _episode, steps=steps, engine=engine, qpos_index=engine.qpos_index, record=record
    )


def planar_distance(xy: jax.Array, start: jax.Array) -> jax.Array:
    """(N, 2), start (2,) or (N, 2) -> (N,) float32: |xy - start|, the same bits at every batch
    size N.

    Written out, not jnp.linalg.norm: XLA on the CPU (jax 0.10) compiles norm's reduction
    differently from some width on (between 1,200 and 4,800 worlds), and the last bit of 16% of
    distances then changed with the batch size (benchmarks/NOTES.md, 2026-12-21). Below that
    width the two give the same bits.
    """
    dx, dy = xy[:, 0] - start[..., 0], xy[:, 1] - start[..., 1]
    return jnp.sqrt(dx * dx + dy * dy)


def episode_batch(
    engine: physics.Engine, population: Genome, arch: jax.Array, steps: int
) -> Fitness:
    """Pure core of `evaluate`: population with leading axis N, arch (N,) int32 -> Fitness.
    Where the engine's home holds the batch (impl "warp"), it must hold N worlds."""
    n = population.rho.shape[0]
    if engine.batch is not None and engine.batch != n:
        raise ValueError(
            f"this {engine.impl} engine holds {engine.batch} worlds, the batch has {n}: prepare "
            "it for the batch (physics.prepare(spec, settings, batch))"
        )
    phys = engine.physics
    run = _episode_of(engine, steps, record=False)
    (d_end, _, failed), _ = jax.vmap(run, in_axes=(None, engine.backend.home_axis, 0, 0))(
        phys.model, phys.home, population, jnp.broadcast_to(arch, (n,))
    )
    distance = planar_distance(d_end.qpos[:, :2], phys.home.qpos[..., :2])
    return Fitness(
        distance=jnp.where(failed, 0.0, distance),
        hidden=num_active_hidden(population),
        failed=failed,
    )


CPU_MAX_BATCH = 128


def default_max_batch() -> int | None:
    """Most creatures simulated at once by default: all (None) on an accelerator, 128 on the CPU,
    where XLA (jax 0.10, 2 cores) stalls on a single batch of about 240 or more MJX worlds."""
    return CPU_MAX_BATCH if jax.default_backend() == "cpu" else None


def episode_batches(
    engine: physics.Engine,
    population: Genome,
    arch: jax.Array,
    steps: int,
    max_batch: int | None,
) -> Fitness:
    """`episode_batch` for a population of any size N, at most `max_batch` creatures at a time.

    Above `max_batch` the population goes through a lax.map over batches inside the caller's
    program (memory in flight: one batch); the last batch is padded by repeating the last
    individual, and the padding is dropped. Where the backend's home holds the batch (impl
    "warp"), the engine must hold min(N, max_batch) worlds (`batch_size(N, max_batch)`).
    """
    n = population.rho.shape[0]
    size = batch_size(n, max_batch)
    if size == n:
        return episode_batch(engine, population, arch, steps)
    num = -(-n // size)
    pad = num * size - n

    def split(x):
        x = jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]) if pad else x
        return x.reshape((num, size) + x.shape[1:])

    batches = jax.tree.map(split, (population, arch))
    fit = jax.lax.map(lambda b: episode_batch(engine, b[0], b[1], steps), batches)
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:])[:n], fit)


def batch_size(n: int, max_batch: int | None) -> int:
    """Creatures per device batch for a population of n."""
    if max_batch is not None and max_batch < 1:
        raise ValueError(f"max_batch must be a positive integer or None, got {max_batch}")
    return n if max_batch is None else min(n, max_batch)


def _concrete(x) -> np.ndarray | None:
    """x as a NumPy array, or None where it is traced (then it cannot be checked here)."""
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x)):
        return None
    return np.asarray(x)


def check_arch(arch) -> jax.Array:
    """An architecture as an int32 code: 0..3, "NNType0".."NNType3" or controllers.NNType, or an
    array of codes; ValueError otherwise. A traced array is passed through unchecked."""
    names = {f"NNType{t.value}": t.value for t in controllers.NNType}
    if isinstance(arch, str) or (
        isinstance(arch, (list, tuple)) and arch and isinstance(arch[0], str)
    ):
        given = [arch] if isinstance(arch, str) else list(arch)
        unknown = [a for a in given if a not in names]
        if unknown:
            raise ValueError(f"unknown architecture {unknown[0]!r}; allowed: {tuple(names)}")
        codes = [names[a] for a in given]
        return jnp.asarray(codes[0] if isinstance(arch, str) else codes, jnp.int32)
    value = _concrete(arch)
    if value is not None:
        if not (np.issubdtype(value.dtype, np.integer) or value.dtype == bool) and not np.all(
            value == np.round(value)
        ):
            raise ValueError(f"arch must be an integer code 0..3 or a name, got {arch!r}")
        if value.size and (value.min() < 0 or value.max() > 3):
            bad = value[(value < 0) | (value > 3)].ravel()[0]
            raise ValueError(
                f"unknown architecture code {bad}; allowed: 0..3 or the names {tuple(names)}"
            )
    return jnp.asarray(arch, jnp.int32)


def check_steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be a positive integer (control steps), got {steps!r}")
    return int(steps)


def check_genomes(g: Genome, batched: bool) -> None:
    """Shapes of a Genome (with a leading axis N where `batched`) and its mask rho in {0, 1}.

    rho is the hidden-unit mask: a value other than 0 or 1 (NaN included) would scale a hidden
    unit and make f2 meaningless, so it is refused where rho is concrete (not traced).
    """
    if not all(hasattr(g, f) for f in Genome._fields):
        raise ValueError(f"expected an evoloco.genome.Genome, got {type(g).__name__}")
    want = 2 if batched else 1
    rho = np.shape(g.rho)
    if len(rho) != want or np.ndim(g.omega) != want + 1:
        shapes = f"omega {tuple(np.shape(g.omega))}, rho {rho}"
        if batched:
            raise ValueError(
                f"the population needs a leading axis N on every leaf ({shapes}); for one genome "
                "use simulate(g, ...) or evaluate(jax.tree.map(lambda x: x[None], g), ...)"
            )
        raise ValueError(
            f"simulate takes one genome, without a leading axis ({shapes}); for a population "
            "use evaluate"
        )
    mask = _concrete(g.rho)
    if mask is not None and not np.isin(mask, (0.0, 1.0)).all():
        bad = mask[~np.isin(mask, (0.0, 1.0))].ravel()[0]
        raise ValueError(f"rho is the hidden-unit mask: every value must be 0 or 1, got {bad}")


def evaluate(
    population: Genome, arch, steps: int = 500, max_batch: int | None = None, **physics_options
) -> Fitness:
    """Fitness of a population.

    Args:
      population: Genome with a leading axis N on every leaf; rho in {0, 1}.
      arch: architecture, scalar or (N,): NNType code 0..3 (may be traced) or name "NNType0"..
        "NNType3".
      steps: control steps per episode, >= 1.
      max_batch: most creatures simulated at once; a larger population goes through in batches
        inside one compiled program. None: `default_max_batch()`.
      **physics_options: QuadrupedSpec and physics.Settings fields (timestep, substeps,
        iterations, impl, deterministic, threads, ...).
    Returns:
      Fitness(distance (N,), hidden (N,), failed (N,)).
    Raises:
      ValueError: an unknown architecture, steps < 1, a population without its leading axis, or
        rho outside {0, 1} (NaN included). Traced values (inside jit) cannot be checked: an
        architecture code outside 0..3 then acts as NNType3, and a rho outside {0, 1} scales
        hidden units.
      TypeError: an unknown physics option.
    """
    spec, settings = options(**physics_options)
    steps = check_steps(steps)
    check_genomes(population, batched=True)
    arch = check_arch(arch)
    n = population.rho.shape[0]
    if arch.ndim > 1 or (arch.ndim == 1 and arch.shape[0] != n):
        raise ValueError(f"arch must be a scalar or have shape ({n},), got {arch.shape}")
    max_batch = default_max_batch() if max_batch is None else max_batch
    size = batch_size(n, max_batch)
    arch = jnp.broadcast_to(arch, (n,))
    return _evaluate_jit(engine(spec, settings, size), population, arch, steps, size)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _evaluate_jit(engine, population, arch, steps, max_batch):
    return episode_batches(engine, population, arch, steps, max_batch)


def simulate(g: Genome, arch, steps: int = 500, **physics_options) -> Trajectory:
    """Trajectory of one genome (no leading axis) under architecture `arch` (a code 0..3 or a
    name); checks its arguments as `evaluate` does (arch must be a scalar here)."""
    spec, settings = options(**physics_options)
    steps = check_steps(steps)
    check_genomes(g, batched=False)
    arch = check_arch(arch)
    if arch.ndim:
        raise ValueError(f"simulate takes one architecture (a scalar), got shape {arch.shape}")
    return trajectory(engine(spec, settings, 1), g, arch, steps)


@functools.partial(jax.jit, static_argnums=3)
def trajectory(engine: physics.Engine, g: Genome, arch: jax.Array, steps: int) -> Trajectory:
    """Jitted core of `simulate` with an explicit Engine (e.g. one with a modified home state,
    dataclasses.replace(engine, physics=...)); a home that holds the batch holds one world."""
    phys, qpos_index = engine.physics, engine.qpos_index
    add = lambda x: x[None]  # noqa: E731
    # a home that holds the batch (impl warp) holds a batch of one world already
    one = engine.backend.home_axis is None
    home = jax.tree.map(add, phys.home) if one else phys.home
    run = _episode_of(engine, steps, record=True)
    (_, _, failed), (qpos, sensors, ctrl) = jax.vmap(run, in_axes=(None, 0, 0, 0))(
        phys.model, home, jax.tree.map(add, g), arch[None]
    )
    sensors0 = jax.vmap(sense, in_axes=(0, None))(home, qpos_index)
    qpos = jnp.concatenate([home.qpos[:1], qpos[0]])
    sensors = jnp.concatenate([sensors0[:1], sensors[0]])
    return Trajectory(
        torso_xy=qpos[:, :2], sensors=sensors, ctrl=ctrl[0], qpos=qpos, failed=failed[0]
    )
