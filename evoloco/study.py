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

The algorithms' numeric hyperparameters are arguments of the programs (`Study.params_of`), so
sweep points that differ only in them run side by side as one more experiment axis
(`make_study(..., points=P)`, `point_state`, `join_points`, `point_history`; issue 37).
"""

import dataclasses
import functools
import hashlib
import json
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import algorithms, devices, genome, pareto, physics, rollout
from evoloco.controllers import ARCHITECTURES
from evoloco.genome import Genome


class StudyState(NamedTuple):
    """All experiments, flattened on a leading axis E = A * P * T * S (algorithm-major; P, the
    sweep points side by side, is 1 but in `runner.run_group`)."""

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
    """A study's two jitted programs and its axes.

    `init(params=None)` -> StudyState; `advance(state, n, params=None, active=None)` -> (state,
    History of n generations). `params`: the algorithms' runtime hyperparameters, a tuple of one
    record per algorithm, every leaf (P * T * S, ...) (`params_of`); None: the config's values,
    compiled in as constants. Passed, they are traced: one compiled program serves every value
    (sweep points, issue 37). `active` (int32 (), traced, <= n): only the first `active`
    generations run, the others leave the state as it is and their History rows are zeros, so that
    one compiled program of n generations serves any shorter chunk; None: all n.
    """

    init: Callable[..., StudyState]
    advance: Callable[..., tuple[StudyState, History]]
    algorithms: tuple[str, ...]
    architectures: tuple[str, ...]
    seeds: tuple[int, ...]
    points: int = 1  # sweep points side by side; History's axes are (G, A, P, T, S) where > 1
    params_of: Callable[[Sequence[Any]], tuple[Any, ...]] | None = None
    """params_of(configs): the params record of P configs of this study's shape (`shape_key`)."""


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


def device_batch(config, max_batch: int | None, num_devices: int, points: int = 1) -> int:
    """Creatures one device simulates at once in the study of `config` (`points` sweep points of
    it side by side) over `num_devices` devices, at most `max_batch` (None:
    `rollout.default_max_batch()`): what its Engine holds."""
    evo, plan = config.evolution, config.study
    experiments = points * len(plan.algorithms) * len(plan.architectures) * len(plan.seeds)
    flat = getattr(evo, "evaluations", 1) * experiments * evo.population
    max_batch = rollout.default_max_batch() if max_batch is None else max_batch
    return rollout.batch_size(devices.shard_size(flat, num_devices), max_batch)


def prepare(
    config,
    max_batch: int | None = None,
    on: tuple[jax.Device, ...] | None = None,
    points: int = 1,
) -> physics.Engine:
    """The Engine of the study of `config` (`points` sweep points of it side by side;
    physics.prepare of its creature and physics sections) on the devices `on` (None:
    `devices.select()`), at most `max_batch` creatures at once."""
    on = devices.select() if on is None else on
    batch = device_batch(config, max_batch, len(on), points)
    # a config-like record without a physics section (a notebook's, a benchmark's): the defaults
    settings = getattr(config, "physics", None) or physics.Settings()
    return physics.prepare(config.creature, settings, batch)


def make_algorithms(config) -> tuple[algorithms.Algorithm, ...]:
    """The study's algorithms, made from the config's options (ValueError naming a bad option)."""
    made = []
    for name in config.study.algorithms:
        entry = algorithms.lookup(name)
        given = dict(config.algorithms.get(name, {}) or {})
        try:
            options = entry.options(**given)
        except TypeError as err:
            raise ValueError(f"algorithms.{name}: {err}") from None
        made.append(entry.make(config.evolution.population, options))
    return tuple(made)


def runtime_options(config, made: Sequence[algorithms.Algorithm] | None = None):
    """{algorithm: the options its runtime params record holds}: those a sweep may vary within
    one compiled program (an option of the same name as a field of the algorithm's params).
    `made`: the config's algorithms where they are made already (make_algorithms)."""
    made = make_algorithms(config) if made is None else made
    out: dict[str, tuple[str, ...]] = {}
    for name, alg in zip(config.study.algorithms, made, strict=True):
        fields = {f.name for f in dataclasses.fields(algorithms.lookup(name).options)}
        out[name] = tuple(f for f in getattr(alg.params, "_fields", ()) if f in fields)
    return out


def shape_key(config) -> str:
    """sha256 of what a study's compiled programs depend on: the whole config but for the run's
    name and folder and the algorithms' runtime options (`runtime_options`), with the structure
    and shapes of their params. Studies of one key run through the same programs."""
    data = config.model_dump(mode="json") if hasattr(config, "model_dump") else _plain(config)
    run = {k: v for k, v in data.get("run", {}).items() if k not in ("name", "out_dir")}
    made = make_algorithms(config)
    runtime = runtime_options(config, made)
    given = {}  # every option, defaults included, but the runtime ones
    for name in config.study.algorithms:
        options = algorithms.lookup(name).options(**dict(config.algorithms.get(name, {}) or {}))
        fields = dataclasses.asdict(options).items()
        given[name] = {k: v for k, v in fields if k not in runtime[name]}
    params = [
        [(str(np.shape(x)), str(np.asarray(x).dtype)) for x in jax.tree.leaves(a.params)]
        + [str(jax.tree.structure(a.params))]
        for a in made
    ]
    key = {**data, "run": run, "algorithms": given, "params": params}
    text = json.dumps(key, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _plain(record: Any) -> Any:
    """A config-like record (SimpleNamespace, dataclass, NamedTuple) as plain data."""
    if dataclasses.is_dataclass(record) and not isinstance(record, type):
        return {f.name: _plain(getattr(record, f.name)) for f in dataclasses.fields(record)}
    if hasattr(record, "_asdict"):
        return {k: _plain(v) for k, v in record._asdict().items()}
    if hasattr(record, "__dict__"):
        return {k: _plain(v) for k, v in vars(record).items()}
    if isinstance(record, dict):
        return {k: _plain(v) for k, v in record.items()}
    if isinstance(record, list | tuple):
        return [_plain(v) for v in record]
    return record


def make_study(
    config,
    max_batch: int | None = None,
    on: tuple[jax.Device, ...] | None = None,
    engine: physics.Engine | None = None,
    points: int = 1,
) -> Study:
    """Compile-ready study for a Config (evoloco.config.Config).

    Every generation, the populations of all E experiments are evaluated together as one flat
    population of E x N creatures, sharded over the devices `on` (None: `devices.select()`, all
    local devices), at most `max_batch` at a time per device (None:
    `rollout.default_max_batch()`), by `engine` (None: `prepare(config, max_batch, on)`; the
    runner passes the one it prepared). States and histories are replicated on those devices.

    `points` > 1: that many sweep points of this config's shape side by side, one more
    experiment axis (E = A * P * T * S), each with its own params (`Study.params_of`); the engine
    must then be prepared for them (`prepare(config, ..., points=points)`).
    """
    evo, plan = config.evolution, config.study
    names = tuple(plan.algorithms)
    algs = make_algorithms(config)
    lowest = [alg.lowest_rate for alg in algs]
    archs = np.array([arch_code(a) for a in plan.architectures], np.int32)
    seeds = np.array(plan.seeds, np.uint32)
    num_a, num_t, num_s, n = len(names), len(archs), len(seeds), evo.population
    num_p = points
    # experiment grid, flattened as (A, P, T, S)
    grid_arch = np.tile(np.repeat(archs, num_s), num_a * num_p)
    grid_seed = np.tile(seeds, num_a * num_p * num_t)
    grid_lowest = np.repeat(np.asarray(lowest, np.float32), num_p * num_t * num_s)
    num_e = num_a * num_p * num_t * num_s
    on = devices.select() if on is None else on
    mesh = devices.make_mesh(on)
    evaluations = getattr(evo, "evaluations", 1)
    batch = device_batch(config, max_batch, mesh.size, points)
    engine = prepare(config, max_batch, on, points) if engine is None else engine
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

    lanes = num_p * num_t * num_s  # experiments per algorithm

    def params_of(configs: Sequence[Any]) -> tuple[Any, ...]:
        """The runtime params of `points` configs of this study's shape, one record per
        algorithm, every leaf (P * T * S, ...): each point's value for its T * S lanes."""
        if len(configs) != num_p:
            raise ValueError(f"{len(configs)} configs for a study of {num_p} points")
        made = [make_algorithms(c) for c in configs]
        own = shape_key(config)
        if any(shape_key(c) != own for c in configs):
            raise ValueError("sweep points of other shapes cannot share a study (shape_key)")
        return tuple(
            jax.tree.map(
                lambda *x: np.repeat(np.stack(x), num_t * num_s, axis=0),
                *[m[a].params for m in made],
            )
            for a in range(num_a)
        )

    def lane_params(params):
        """Per algorithm, the params its vmapped functions take (None: closed-over constants)."""
        return [None] * num_a if params is None else list(params)

    def groups(tree):
        """Leading axis E -> one piece of T * S per algorithm."""
        return [
            jax.tree.map(lambda x, a=a: x[a * lanes : (a + 1) * lanes], tree) for a in range(num_a)
        ]

    def concatenate(trees):
        return jax.tree.map(lambda *x: jnp.concatenate(x), *trees)

    everywhere = devices.replicated(mesh)

    @functools.partial(jax.jit, out_shardings=everywhere)
    def init(params=None) -> StudyState:
        pops = jax.vmap(first_population)(jnp.asarray(grid_seed))
        arch = jnp.asarray(grid_arch)
        objectives, _ = evaluate(pops, arch)
        keys = jax.vmap(init_key)(jnp.asarray(grid_seed))
        given = lane_params(params)
        parts = zip(groups(pops), groups(objectives), groups(keys), given, strict=True)
        states = tuple(jax.vmap(alg.init)(*part) for alg, part in zip(algs, parts, strict=True))
        return StudyState(states, arch, jnp.asarray(grid_seed), jnp.zeros((), jnp.int32))

    def one_generation(state: StudyState, params):
        def key_of(seed):
            return jax.random.fold_in(_seed_key(seed), state.generation + 1)

        keys = groups(jax.vmap(key_of)(state.seed))
        params = lane_params(params)
        proposals = [
            jax.vmap(alg.propose)(s, k, q)
            for alg, s, k, q in zip(algs, state.alg, keys, params, strict=True)
        ]
        population = concatenate([p.population for p in proposals])
        objectives, failed = evaluate(population, state.arch)
        accepted = [
            jax.vmap(alg.accept)(s, p, o, f, q)
            for alg, s, p, o, f, q in zip(
                algs, state.alg, proposals, groups(objectives), groups(failed), params, strict=True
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

    grid = (num_a, num_p, num_t, num_s) if num_p > 1 else (num_a, num_t, num_s)

    def unflatten(x):
        return x.reshape(x.shape[:1] + grid + x.shape[2:])

    @functools.partial(
        jax.jit,
        static_argnums=1,
        donate_argnums=0,
        in_shardings=everywhere,
        out_shardings=everywhere,
    )
    def advance(state: StudyState, num_generations: int, params=None, active=None):
        def step(state, i):
            if active is None:
                return one_generation(state, params)
            run = functools.partial(one_generation, params=params)
            skipped = jax.eval_shape(run, state)[1]

            def skip(state):
                return state, jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), skipped)

            return jax.lax.cond(i < active, run, skip, state)

        steps = jnp.arange(num_generations, dtype=jnp.int32)
        state, hist = jax.lax.scan(step, state, steps)
        fields = {k: unflatten(v) for k, v in hist._asdict().items() if k != "generation"}
        return state, History(generation=hist.generation, **fields)

    return Study(
        init,
        advance,
        names,
        tuple(plan.architectures),
        tuple(int(s) for s in seeds),
        num_p,
        params_of,
    )


def point_state(state: StudyState, p: int, points: int) -> StudyState:
    """Sweep point p's own state (E = A * T * S) out of a state of `points` points side by side,
    as a study of that point alone holds it (a checkpoint of it resumes alone)."""
    if points == 1:
        return state
    lanes = state.arch.shape[0] // len(state.alg)  # P * T * S
    width = lanes // points

    def pick(x):
        return x[p * width : (p + 1) * width]

    alg = tuple(jax.tree.map(pick, s) for s in state.alg)
    own = np.concatenate(
        [
            np.arange(a * lanes, a * lanes + lanes)[p * width : (p + 1) * width]
            for a in range(len(state.alg))
        ]
    )
    return StudyState(alg, state.arch[own], state.seed[own], state.generation)


def join_points(states: Sequence[StudyState]) -> StudyState:
    """The state of the sweep points `states` side by side (point_state's inverse); they must be
    at one generation."""
    if len(states) == 1:
        return states[0]
    generations = {int(np.asarray(s.generation)) for s in states}
    if len(generations) != 1:
        raise ValueError(f"sweep points at generations {sorted(generations)}: not one program")
    alg = tuple(
        jax.tree.map(lambda *x: jnp.concatenate(x), *[s.alg[a] for s in states])
        for a in range(len(states[0].alg))
    )
    width = states[0].arch.shape[0] // len(states[0].alg)  # T * S

    def lanes(x_of):
        return jnp.concatenate(
            [x_of(s)[a * width : (a + 1) * width] for a in range(len(alg)) for s in states]
        )

    return StudyState(alg, lanes(lambda s: s.arch), lanes(lambda s: s.seed), states[0].generation)


def point_history(history: dict[str, np.ndarray], p: int, points: int) -> dict[str, np.ndarray]:
    """Sweep point p's history (fields (G, A, T, S, ...)) out of one of `points` points side by
    side (fields (G, A, P, T, S, ...)); `generation` (G,) is shared."""
    if points == 1:
        return history
    return {k: v if k == "generation" else v[:, :, p] for k, v in history.items()}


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
