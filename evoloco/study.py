"""A whole study in one compiled program (SPEC sections 4 and 6).

Experiments (algorithm x architecture x seed) are grouped by algorithm: each group's states are
vmapped with that algorithm's functions (`algorithms.Algorithm`; states of different algorithms
may differ in structure); each generation the proposals of all groups are concatenated into one
flat population and simulated together (in device-sized batches), then split back; the
generation loop is a lax.scan inside one jit; the host only sees results per chunk of
generations. The initial population and the per-generation keys depend only on the seed, so
experiments with the same seed start from the same genomes and results pair up across
algorithms and architectures, as in the thesis. Keys are derived from (seed, generation), so any
chunking or a resume gives identical results.
"""

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import algorithms, devices, genome, pareto, physics, rollout
from evoloco.controllers import ARCHITECTURES
from evoloco.genome import Genome


class StudyState(NamedTuple):
    """All experiments, flattened on a leading axis E = A * T * S (algorithm-major)."""

    alg: tuple[Any, ...]  # one state per algorithm, every leaf (T * S, ...)
    arch: jax.Array  # (E,) int32 NNType code
    seed: jax.Array  # (E,) uint32
    generation: jax.Array  # () int32: generations run so far


LOW_RATE = 1e-3  # a rate below this has as good as stopped crossing or mutating (issue 23)


def hypervolume_reference(num_hidden: int) -> tuple[float, float]:
    """The reference point of History.hypervolume, (f1, f2) = (0 m, H + 1 hidden units): every
    controller that walks adds area, whatever its size."""
    return 0.0, float(num_hidden + 1)


class History(NamedTuple):
    """Per-generation metrics, leading axes (G, A, T, S)."""

    generation: jax.Array  # (G,) int32, 1-based: the generation just made
    best_distance: jax.Array  # (G, A, T, S) f1 of the best individual, m
    front_distance: jax.Array  # (G, A, T, S, N) f1 of the non-dominated set, NaN elsewhere
    front_hidden: jax.Array  # (G, A, T, S, N) f2 of the non-dominated set, NaN elsewhere
    mean_delta: jax.Array  # (G, A, T, S) NaN: the algorithm self-adapts no rates (evosax)
    mean_eta: jax.Array  # (G, A, T, S)
    bound_delta: jax.Array  # (G, A, T, S) share of the population with delta at the lowest value
    #   its rule gives (algorithms.lowest_rate: 0, or 0.01 for "floor"); NaN as above
    low_delta: jax.Array  # (G, A, T, S) share with delta < LOW_RATE
    bound_eta: jax.Array  # (G, A, T, S) share with eta at its rule's lowest value
    low_eta: jax.Array  # (G, A, T, S) share with eta < LOW_RATE
    num_survivors: jax.Array  # (G, A, T, S) int32
    failed: jax.Array  # (G, A, T, S) int32 failed simulations among this generation's children
    hypervolume: jax.Array  # (G, A, T, S) area (m x hidden units) the population dominates in
    #   (f1 maximised, f2 minimised), bounded by hypervolume_reference(H)


class Study(NamedTuple):
    init: Callable[[], StudyState]
    advance: Callable[[StudyState, int], tuple[StudyState, History]]
    algorithms: tuple[str, ...]
    architectures: tuple[str, ...]
    seeds: tuple[int, ...]


def arch_code(name: str) -> int:
    """'NNType2' -> 2."""
    if name not in ARCHITECTURES:
        raise ValueError(f"unknown architecture {name!r}; allowed: {ARCHITECTURES}")
    return ARCHITECTURES.index(name)


def objectives_of(fit: rollout.Fitness) -> jax.Array:
    """(N, 2) minimised objectives: (-f1, f2)."""
    return jnp.stack([-fit.distance, fit.hidden], axis=-1)


def repeated_positions(size: int, evaluations: int, xp: Any = np) -> Any:
    """(evaluations, size) int: the genome at each position of copy k of a flat batch of `size`
    genomes, copy k rotated by k * size // evaluations places, so that each genome's copies sit
    at `evaluations` different positions (for size >= evaluations) of the batch of all copies.
    xp=jnp builds it inside a program: no host array of the population's size."""
    shifts = xp.asarray(np.arange(evaluations) * size // evaluations)
    return (xp.arange(size)[None, :] - shifts[:, None]) % size


def copy_places(size: int, evaluations: int, xp: Any = np) -> Any:
    """(evaluations, size) int: where copy k of genome i sits within copy k of the batch (the
    inverse permutation of each row of repeated_positions)."""
    shifts = xp.asarray(np.arange(evaluations) * size // evaluations)
    return (xp.arange(size)[None, :] + shifts[:, None]) % size


def _seed_key(seed: jax.Array) -> jax.Array:
    return jax.random.key(seed)


def device_batch(config, max_batch: int | None, num_devices: int) -> int:
    """Creatures one device simulates at once in the study of `config` over `num_devices`
    devices, at most `max_batch` (None: `rollout.default_max_batch()`): what its Engine holds."""
    evo, plan = config.evolution, config.study
    experiments = len(plan.algorithms) * len(plan.architectures) * len(plan.seeds)
    flat = getattr(evo, "evaluations", 1) * experiments * evo.population
    max_batch = rollout.default_max_batch() if max_batch is None else max_batch
    return rollout.batch_size(devices.shard_size(flat, num_devices), max_batch)


def prepare(
    config, max_batch: int | None = None, on: tuple[jax.Device, ...] | None = None
) -> physics.Engine:
    """The Engine of the study of `config` (physics.prepare of its creature and physics sections)
    on the devices `on` (None: `devices.select()`), at most `max_batch` creatures at once."""
    on = devices.select() if on is None else on
    batch = device_batch(config, max_batch, len(on))
    # a config-like record without a physics section (a notebook's, a benchmark's): the defaults
    settings = getattr(config, "physics", None) or physics.Settings()
    return physics.prepare(config.creature, settings, batch)


def make_study(
    config,
    max_batch: int | None = None,
    on: tuple[jax.Device, ...] | None = None,
    engine: physics.Engine | None = None,
) -> Study:
    """Compile-ready study for a Config (evoloco.config.Config).

    Every generation, the populations of all E experiments are evaluated together as one flat
    population of E x N creatures, sharded over the devices `on` (None: `devices.select()`, all
    local devices), at most `max_batch` at a time per device (None:
    `rollout.default_max_batch()`), by `engine` (None: `prepare(config, max_batch, on)`; the
    runner passes the one it prepared). States and histories are replicated on those devices.
    """
    evo, plan = config.evolution, config.study
    names = tuple(plan.algorithms)
    algs, lowest = [], []
    for name in names:
        entry = algorithms.lookup(name)
        given = dict(config.algorithms.get(name, {}) or {})
        try:
            options = entry.options(**given)
        except TypeError as err:
            raise ValueError(f"algorithms.{name}: {err}") from None
        algs.append(entry.make(evo.population, options))
        lowest.append(algs[-1].lowest_rate)
    archs = np.array([arch_code(a) for a in plan.architectures], np.int32)
    seeds = np.array(plan.seeds, np.uint32)
    num_a, num_t, num_s, n = len(names), len(archs), len(seeds), evo.population
    # experiment grid, flattened as (A, T, S)
    grid_arch = np.tile(np.repeat(archs, num_s), num_a)
    grid_seed = np.tile(seeds, num_a * num_t)
    grid_lowest = np.repeat(np.asarray(lowest, np.float32), num_t * num_s)
    num_e = num_a * num_t * num_s
    on = devices.select() if on is None else on
    mesh = devices.make_mesh(on)
    evaluations = getattr(evo, "evaluations", 1)
    batch = device_batch(config, max_batch, mesh.size)
    engine = prepare(config, max_batch, on) if engine is None else engine
    if engine.spec != config.creature or engine.batch not in (None, batch):
        raise ValueError(
            f"this engine ({engine.batch} worlds) is not the study's (a device simulates {batch} "
            "at once): prepare it for the study (study.prepare)"
        )
    shape = (evaluations, num_e * n)  # the batch of all copies; positions built in the program
    aggregate = {"mean": jnp.mean, "min": jnp.min}[getattr(evo, "aggregate", "mean")]

    def evaluate(populations: Genome, arch: jax.Array):
        """Populations (E, N, ...), arch (E,) -> objectives (E, N, 2), failed (E, N)."""
        flat = jax.tree.map(lambda x: x.reshape((num_e * n,) + x.shape[2:]), populations)
        arch = jnp.repeat(arch, n)
        if evaluations > 1:  # every genome `evaluations` times, each copy at another position
            positions = repeated_positions(num_e * n, evaluations, jnp).ravel()
            flat, arch = jax.tree.map(lambda x: x[positions], (flat, arch))
        fit = devices.evaluate_flat(engine, flat, arch, evo.steps, batch, mesh)
        if evaluations > 1:
            # copy k of genome i sits at batch position k * E * N + copy_places(...)[k, i]
            copy_of = jnp.arange(evaluations)[:, None], copy_places(num_e * n, evaluations, jnp)
            per, failed = (x.reshape(shape)[copy_of] for x in (fit.distance, fit.failed))
            fit = rollout.Fitness(
                jnp.where(failed.any(0), 0.0, aggregate(per, axis=0)),
                fit.hidden[: num_e * n],
                failed.any(0),
            )
        fit = jax.tree.map(lambda x: x.reshape((num_e, n) + x.shape[1:]), fit)
        return objectives_of(fit), fit.failed

    def first_population(seed):
        key = jax.random.fold_in(_seed_key(seed), 0)
        return genome.init_population(key, n, num_hidden=evo.num_hidden)

    def init_key(seed):  # the algorithm's own init (the DE family's draws nothing)
        return jax.random.fold_in(jax.random.fold_in(_seed_key(seed), 0), 1)

    lanes = num_t * num_s  # experiments per algorithm

    def groups(tree):
        """Leading axis E -> one piece of T * S per algorithm."""
        return [
            jax.tree.map(lambda x, a=a: x[a * lanes : (a + 1) * lanes], tree) for a in range(num_a)
        ]

    def concatenate(trees):
        return jax.tree.map(lambda *x: jnp.concatenate(x), *trees)

    everywhere = devices.replicated(mesh)

    @functools.partial(jax.jit, out_shardings=everywhere)
    def init() -> StudyState:
        pops = jax.vmap(first_population)(jnp.asarray(grid_seed))
        arch = jnp.asarray(grid_arch)
        objectives, _ = evaluate(pops, arch)
        keys = jax.vmap(init_key)(jnp.asarray(grid_seed))
        parts = zip(groups(pops), groups(objectives), groups(keys), strict=True)
        states = tuple(jax.vmap(alg.init)(*part) for alg, part in zip(algs, parts, strict=True))
        return StudyState(states, arch, jnp.asarray(grid_seed), jnp.zeros((), jnp.int32))

    def one_generation(state: StudyState, _):
        def key_of(seed):
            return jax.random.fold_in(_seed_key(seed), state.generation + 1)

        keys = groups(jax.vmap(key_of)(state.seed))
        proposals = [
            jax.vmap(alg.propose)(s, k) for alg, s, k in zip(algs, state.alg, keys, strict=True)
        ]
        population = concatenate([p.population for p in proposals])
        objectives, failed = evaluate(population, state.arch)
        accepted = [
            jax.vmap(alg.accept)(s, p, o, f)
            for alg, s, p, o, f in zip(
                algs, state.alg, proposals, groups(objectives), groups(failed), strict=True
            )
        ]
        alg_states = tuple(s for s, _ in accepted)
        info = concatenate([i for _, i in accepted])
        kept = concatenate([s.objectives for s in alg_states])
        distance = -kept[..., 0]
        front = jax.vmap(pareto.nondominated)(kept)
        has_rates = jnp.isfinite(info.mean_delta)  # (E,)
        reference = jnp.asarray(hypervolume_reference(evo.num_hidden), jnp.float32)
        reference = reference * jnp.asarray([-1.0, 1.0], jnp.float32)  # minimised: (-f1, f2)

        def share(rate: str, below: float | None) -> jax.Array:
            """(E,) share of each population with rate at its rule's lowest value (below None)
            or < below."""
            x = jnp.concatenate([getattr(s.population, rate) for s in alg_states])  # (E, N)
            hit = x <= jnp.asarray(grid_lowest)[:, None] if below is None else x < below
            return jnp.where(has_rates, jnp.mean(hit, axis=-1), jnp.nan)

        record = History(
            generation=state.generation + 1,
            best_distance=distance.max(axis=-1),
            front_distance=jnp.where(front, distance, jnp.nan),
            front_hidden=jnp.where(front, kept[..., 1], jnp.nan),
            mean_delta=info.mean_delta,
            mean_eta=info.mean_eta,
            bound_delta=share("delta", None),
            low_delta=share("delta", LOW_RATE),
            bound_eta=share("eta", None),
            low_eta=share("eta", LOW_RATE),
            num_survivors=info.num_survivors,
            failed=info.failed.sum(axis=-1, dtype=jnp.int32),
            hypervolume=jax.vmap(pareto.hypervolume_2d, (0, None))(kept, reference),
        )
        return StudyState(alg_states, state.arch, state.seed, state.generation + 1), record

    def unflatten(x):
        return x.reshape(x.shape[:1] + (num_a, num_t, num_s) + x.shape[2:])

    @functools.partial(
        jax.jit,
        static_argnums=1,
        donate_argnums=0,
        in_shardings=(everywhere,),
        out_shardings=everywhere,
    )
    def advance(state: StudyState, num_generations: int):
        state, hist = jax.lax.scan(one_generation, state, None, length=num_generations)
        fields = {k: unflatten(v) for k, v in hist._asdict().items() if k != "generation"}
        return state, History(generation=hist.generation, **fields)

    return Study(init, advance, names, tuple(plan.architectures), tuple(int(s) for s in seeds))


def objectives(state: StudyState) -> jax.Array:
    """(E, N, K) stored objectives of every experiment, algorithm groups concatenated."""
    return jnp.concatenate([s.objectives for s in state.alg])


def populations(state: StudyState) -> Genome:
    """Genome with leading axes (E, N) of every experiment, algorithm groups concatenated."""
    return jax.tree.map(lambda *x: jnp.concatenate(x), *[s.population for s in state.alg])


def best_genomes(state: StudyState) -> tuple[Genome, jax.Array]:
    """Best genome per experiment by f1: Genome with leading axes (A, T, S), distances (A, T, S).

    Host side (on a host copy of the state, so no device call spans hosts): the grid shape is
    read off the state's seed and architecture lanes.
    """
    state = jax.device_get(state)
    seeds, archs = np.asarray(state.seed), np.asarray(state.arch)
    num_s, num_t = len(np.unique(seeds)), len(np.unique(archs))
    shape = (len(seeds) // (num_s * num_t), num_t, num_s)
    population = populations(state)
    distance = -objectives(state)[..., 0]
    best = jnp.argmax(distance, axis=-1)
    pick = jax.vmap(lambda leaf, i: leaf[i])
    genomes = jax.tree.map(lambda leaf: pick(leaf, best), population)
    reshape = lambda x: x.reshape(shape + x.shape[1:])  # noqa: E731
    return jax.tree.map(reshape, genomes), reshape(pick(distance, best))
