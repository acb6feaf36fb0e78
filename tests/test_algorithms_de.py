"""The DE family's selection (SPANN, PDE, SDE, weighted sum): survivors against brute force,
exact elitism, fresh children, PDE's acceptance, SPANN's thinning, and the lowest rate a child
gets."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evoloco import algorithms as al
from tests.algorithm_problems import (
    CHEAP,
    CHEAP_POP,
    KEY,
    brief_jit,
    cheap_state,
    make,
    make_cheap,
    ref_ranks,
    ref_survivors,
    stack,
    stepper,
    unstack,
    zdt1,
    zeros_population,
)

# ---------------------------------------------------------------- elitism, at-least-3, children


@pytest.fixture(scope="module", params=["conflict", "aligned"])
def history(request):
    kind = request.param
    state = cheap_state("spann", kind)
    states, infos = [state], []
    for key in jax.random.split(jax.random.key(7), 40):
        state, info = stepper("spann", kind)(state, key)
        states.append(state)
        infos.append(info)
    return kind, jax.device_get(states), jax.device_get(infos)


def test_selection_matches_brute_force(history):
    kind, states, infos = history
    small_fronts = 0
    for before, info in zip(states, infos, strict=False):
        obj = np.asarray(before.objectives)
        want = ref_survivors(obj)
        assert want.sum() <= CHEAP_POP // 2  # no thinning on this problem
        np.testing.assert_array_equal(info.survivors, want)
        first = (ref_ranks(obj) == 0).sum()
        assert info.num_nondominated == first and info.num_survivors == want.sum() >= 3
        small_fronts += first < 3
        assert not np.isnan(obj[info.survivors]).any()
    if kind == "aligned":
        assert small_fronts > 20  # the at-least-3 rule was exercised
    else:
        assert any(np.isnan(s.objectives).any() for s in states)  # failures were present


def test_elitism_and_children(history):
    kind, states, infos = history
    for before, after, info in zip(states[:-1], states[1:], infos, strict=True):
        kept = info.survivors
        # The elite set, the whole first front included, stays in place, objectives and all.
        front = ref_ranks(np.asarray(before.objectives)) == 0
        assert np.all(kept[front])
        for old, new in zip(before.population, after.population, strict=True):
            np.testing.assert_array_equal(new[kept], old[kept])
        np.testing.assert_array_equal(after.objectives[kept], before.objectives[kept])
        # Every other slot holds a new child, evaluated afresh.
        changed = np.any(after.population.omega != before.population.omega, axis=(1, 2))
        assert np.all(changed[~kept]) and (~kept).sum() >= CHEAP_POP // 2
        fresh, failures = CHEAP[kind](after.population)
        np.testing.assert_allclose(after.objectives, fresh, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(info.failed, failures & ~kept)
        np.testing.assert_array_equal(info.accepted, ~kept)
        for rate in (after.population.delta, after.population.eta):
            assert np.all((rate >= 0.0) & (rate <= 1.0))
        # a mean of n float32 rates, summed by two programs in their own orders: within n ulps
        for mean, rate in (
            (info.mean_delta, after.population.delta),
            (info.mean_eta, after.population.eta),
        ):
            np.testing.assert_allclose(mean, rate.mean(), rtol=rate.size * np.finfo(np.float32).eps)
        assert np.all(np.isin(after.population.rho, [0.0, 1.0]))


def test_same_key_same_result():
    step = stepper("spann", "conflict")
    state = cheap_state("spann", "conflict", seed=3)
    key = jax.random.key(11)
    a, ia = step(state, key)
    b, ib = step(state, key)
    chex.assert_trees_all_equal((a, ia), (b, ib))
    c, _ = step(state, jax.random.key(12))
    assert np.any(np.asarray(c.population.omega) != np.asarray(a.population.omega))


def test_no_recompile_for_same_shapes():
    # A fresh algorithm made with equal options, new states of the same shapes: one trace.
    evaluate = make_cheap("aligned")
    algorithm = make("pde")
    guarded = jax.jit(
        chex.assert_max_traces(lambda s, k: al.generation(algorithm, s, k, evaluate), n=1)
    )
    state = cheap_state("pde", "aligned", seed=1)
    for i in range(3):
        state, _ = guarded(state, jax.random.key(i))
    guarded(cheap_state("pde", "aligned", seed=2), jax.random.key(9))


def ref_scalar_survivors(scalar, at_least=3):
    """Best values first, ties whole, until at least `at_least` (NaN excluded)."""
    values = np.unique(scalar[~np.isnan(scalar)])
    for v in values:
        chosen = scalar <= v
        if chosen.sum() >= at_least:
            return chosen
    return ~np.isnan(scalar)


@pytest.mark.parametrize("name", al.THESIS_ALGORITHMS)  # NSGA-II, GDE3: tests/test_baselines.py
def test_selection_of_each_algorithm(name):
    # Two generations on two seeds, vmapped: each lane equals its own unbatched run, and the
    # second generation's survivors are the brute-force reference's on its objectives.
    evaluate = make_cheap("conflict")
    algorithm = make(name)
    states = [cheap_state(name, "conflict", seed=s) for s in (0, 1)]
    keys = jax.random.split(jax.random.key(5), 2)
    batched = brief_jit(jax.vmap(lambda s, k: al.generation(algorithm, s, k, evaluate)))
    mid, _ = batched(stack(states), keys)
    out, info = batched(mid, keys)
    single = stepper(name, "conflict")
    for i in range(2):
        alone, alone_info = single(single(states[i], keys[i])[0], keys[i])
        chex.assert_trees_all_close(unstack(out, i), alone, rtol=1e-5, atol=1e-6)
        chex.assert_trees_all_equal(unstack(info, i).survivors, alone_info.survivors)
        obj = np.asarray(unstack(mid, i).objectives)
        valid = ~np.isnan(obj).any(axis=1)
        if name in ("spann", "pde"):
            want = ref_survivors(obj)
        elif name == "sde":
            want = ref_scalar_survivors(obj[:, 0])
        else:
            lo, hi = obj[valid].min(0), obj[valid].max(0)
            scalar = np.sum(0.5 * (obj - lo) / np.where(hi > lo, hi - lo, 1.0), axis=1)
            want = ref_scalar_survivors(scalar)
        np.testing.assert_array_equal(np.asarray(info.survivors[i]), want, err_msg=name)
    rates = (out.population.delta, out.population.eta)
    if name == "pde":  # fixed rates, carried by every genome
        for rate, want in zip(rates, (al.PDE_CROSSOVER_RATE, al.PDE_MUTATION_RATE), strict=True):
            assert np.all(np.asarray(rate) == np.float32(want))
    else:  # self-adapted: they spread
        assert all(np.std(np.asarray(rate)) > 0 for rate in rates)


def test_sde_ignores_second_objective():
    # Scramble the stored second objective before every step: SDE must not notice.
    state = scrambled = cheap_state("sde", "aligned")
    for i, key in enumerate(jax.random.split(jax.random.key(2), 6)):
        noise = jax.random.normal(jax.random.key(i), (CHEAP_POP,))
        f2 = -7.0 * scrambled.objectives[:, 1] + noise
        scrambled = scrambled._replace(objectives=scrambled.objectives.at[:, 1].set(f2))
        state, info = stepper("sde", "aligned")(state, key)
        scrambled, scrambled_info = stepper("sde", "aligned")(scrambled, key)
        chex.assert_trees_all_equal(state.population, scrambled.population)
        chex.assert_trees_all_equal(info.survivors, scrambled_info.survivors)


# ---------------------------------------------------------------- SPANN's elitism, PDE's acceptance


def np_neighbour_distance(obj):
    """Mean distance to the two nearest other rows, objectives scaled by their ranges."""
    span = obj.max(0) - obj.min(0)
    z = obj / np.where(span > 0, span, 1.0)
    d = np.sqrt(((z[:, None] - z[None]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    return np.sort(d, axis=1)[:, :2].mean(1)


def test_spann_keeps_a_16_point_front_at_population_30():
    # f2 = 0..15 hidden units, more units walk farther: 16 non-dominated points (H + 1), plus
    # 14 rows each dominated by the front point with its hidden count.
    hidden = np.arange(16.0)
    front = np.stack([-0.01 * (1.0 + hidden), hidden], 1)
    dominated = front[:14] + np.array([0.005, 0.0])
    objectives = np.concatenate([front, dominated]).astype(np.float32)
    order = np.random.default_rng(0).permutation(30)
    objectives, on_front = objectives[order], (order < 16)
    algorithm = make("spann")
    state = algorithm.init(zeros_population(30), jnp.asarray(objectives), KEY)
    proposal = algorithm.propose(state, jax.random.key(0))
    np.testing.assert_array_equal(np.asarray(proposal.survivors), on_front)
    # PDE thins the same front to its threshold, pop_size // 2 = 15
    pde_state = make("pde").init(zeros_population(30), jnp.asarray(objectives), KEY)
    kept = np.asarray(make("pde").propose(pde_state, jax.random.key(0)).survivors)
    assert kept.sum() == 15 and np.all(on_front[kept])


def test_spann_thins_a_front_that_fills_the_population():
    # 30 distinct points on ZDT1's continuous front; point 10 has both neighbours very near, so
    # it is the most crowded (NumPy reference) and the one thinning drops to make room.
    f1 = np.linspace(0.0, 1.0, 30)
    f1[9], f1[11] = f1[10] - 1e-3, f1[10] + 1e-3
    objectives = np.stack([f1, 1.0 - np.sqrt(f1)], 1).astype(np.float32)
    assert np.argmin(np_neighbour_distance(objectives.astype(np.float64))) == 10
    algorithm = make("spann")
    state = algorithm.init(zeros_population(30), jnp.asarray(objectives), KEY)
    survivors = np.asarray(algorithm.propose(state, jax.random.key(0)).survivors)
    np.testing.assert_array_equal(survivors, np.arange(30) != 10)
    # and on the problem itself: the front fills the population, thinning keeps 29
    algorithm = make("spann", 30, bounds=(0.0, 1.0))
    pop = al.vector_population(jax.random.key(3), 30, 30)
    run = jax.jit(lambda s, k: al.run(algorithm, s, k, zdt1, 120))
    final, info = run(algorithm.init(pop, zdt1(pop)[0], KEY), jax.random.key(4))
    counts = np.asarray(info.num_survivors)
    assert counts.max() == 29 and np.all(counts <= 29)


def test_pde_child_enters_only_if_it_dominates_its_main_parent():
    evaluate = CHEAP["conflict"]
    algorithm = make("pde", crossover_rate=0.0, mutation_rate=0.0)
    state = cheap_state("pde", "conflict", crossover_rate=0.0, mutation_rate=0.0)
    accepted_total = rejected_total = 0
    for key in jax.random.split(jax.random.key(8), 6):
        proposal = jax.device_get(algorithm.propose(state, key))
        objectives, failed = evaluate(proposal.population)
        new, info = jax.device_get(algorithm.accept(state, proposal, objectives, failed))
        old = jax.device_get(state)
        survivors, parent = proposal.survivors, proposal.parent
        assert np.all(survivors[parent])  # every main parent is a survivor
        kids = np.flatnonzero(~survivors)
        for i in kids:  # no crossover or mutation beyond the one forced column: the rest is a1's
            same = np.all(proposal.population.omega[i] == old.population.omega[parent[i]], 0)
            assert same.sum() == same.size - 1
        obj, par = np.asarray(objectives), old.objectives[parent]
        wins = np.all(obj <= par, 1) & np.any(obj < par, 1) & ~survivors
        np.testing.assert_array_equal(info.accepted, wins)
        for leaf_new, leaf_kid, leaf_old in zip(
            new.population, proposal.population, old.population, strict=True
        ):
            np.testing.assert_array_equal(leaf_new[wins], leaf_kid[wins])
            np.testing.assert_array_equal(leaf_new[~wins], leaf_old[~wins])
        np.testing.assert_array_equal(new.objectives[wins], obj[wins])
        np.testing.assert_array_equal(new.objectives[~wins], old.objectives[~wins])
        accepted_total += wins.sum()
        rejected_total += (~wins & ~survivors).sum()
        state = new
    assert accepted_total > 0 and rejected_total > 0


def test_the_algorithm_says_its_lowest_rate():
    floor, clip = make("spann"), make("sde", repair="clip")
    assert floor.lowest_rate == al.RATE_FLOOR and clip.lowest_rate == 0.0
    assert make("pde").lowest_rate == 0.0 and make("nsga2").lowest_rate == 0.0
    # the lowest rate a child gets: a population of rates at 0 gives children at the floor (one
    # compiled generation each, SPANN's that of `history`; every child enters, as tested above)
    pop = zeros_population(CHEAP_POP)
    for alg, (name, options) in ((floor, ("spann", {})), (clip, ("sde", {"repair": "clip"}))):
        state = alg.init(pop, CHEAP["aligned"](pop)[0], KEY)
        new, info = stepper(name, "aligned", **options)(state, jax.random.key(3))
        np.testing.assert_array_equal(info.accepted, ~info.survivors)
        kids = np.asarray(new.population.delta)[np.asarray(info.accepted)]
        assert kids.size and (kids == np.float32(alg.lowest_rate)).all()
