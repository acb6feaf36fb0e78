"""evoloco.algorithms: ZDT1 against pymoo's NSGA-II, selection against brute force, operators
against their distributions."""

import collections
import dataclasses
import functools
import itertools
import subprocess
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.indicators.hv import HV
from pymoo.optimize import minimize
from pymoo.problems import get_problem

from evoloco import algorithms as al
from evoloco import config, genome
from evoloco.genome import Genome

KEY = jax.random.key(0)  # the init key (the DE family draws nothing at init)
REF = np.array([1.1, 1.1], np.float32)
ZDT_POP, ZDT_STEPS = 100, 199  # 100 + 199 x 100 = 20,000 evaluations, NSGA-II's 100 x 200
# Measured on CPU (keys below), under repair clip: SPANN 0.861 against NSGA-II 0.868 (pymoo
# 0.6.2, defaults, seeds 0 and 1; the default floor: benchmarks/rate_rules.py); the
# Pareto-optimal front gives 0.877. Allowed: 3% below NSGA-II. PDE, whose children
# enter only if they dominate their main parent (one try per slot and generation), reached 0.54
# and 0.43 with its quadruped-tuned rates (0.1, 0.01) (0.56 and 0.64 at (0.3, 0.01)): it is held
# to 0.4 (the random initial population has no point inside the reference).
ZDT_TOLERANCE = 0.03
PDE_ZDT_MINIMUM = 0.4


def stack(trees):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


def unstack(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def zdt1(pop: Genome):
    x = al.vector_of(pop)
    f1 = x[:, 0]
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], axis=1), jnp.zeros(f1.shape, bool)


# A cheap network problem: f1 continuous, f2 = sum(rho) integer. "conflict": more hidden units
# lower f1 (fronts of up to H + 1 = 5 points), and rows with omega[0, 0] > 1.5 fail (NaN).
# "aligned": no trade-off, so the first front is mostly one point and the at-least-3 rule works.
SIZES = dict(num_hidden=4, num_inputs=3, num_outputs=2)
CHEAP_POP = 30


def make_cheap(kind: str):
    sign = -0.3 if kind == "conflict" else 0.3

    def evaluate(pop: Genome):
        f1 = jnp.mean((pop.omega - 1.0) ** 2, axis=(1, 2)) + sign * jnp.sum(pop.rho, axis=1)
        if kind == "conflict":
            f1 = jnp.where(pop.omega[:, 0, 0] > 1.5, jnp.nan, f1)
        f2 = genome.num_active_hidden(pop)
        failed = jnp.any(pop.omega > 2.0, axis=(1, 2))
        return jnp.stack([f1, f2], axis=1), failed

    return evaluate


CHEAP = {kind: jax.jit(make_cheap(kind)) for kind in ("conflict", "aligned")}
cheap_population = jax.jit(lambda key: genome.init_population(key, CHEAP_POP, **SIZES))


def make(name: str, pop_size: int = CHEAP_POP, **options) -> al.Algorithm:
    entry = al.lookup(name)
    return entry.make(pop_size, entry.options(**options))


def cheap_state(name: str, kind: str, seed: int = 0, **options):
    pop = cheap_population(jax.random.key(seed))
    return make(name, **options).init(pop, CHEAP[kind](pop)[0], KEY)


def zeros_population(n: int) -> Genome:
    rows, hidden = 1 + SIZES["num_inputs"] + SIZES["num_hidden"], SIZES["num_hidden"]
    cols = hidden + SIZES["num_outputs"]
    return Genome(jnp.zeros((n, rows, cols)), jnp.zeros((n, hidden)), jnp.zeros(n), jnp.zeros(n))


# ---------------------------------------------------------------- brute-force references


def ref_ranks(obj):
    """Non-dominated sorting by peeling, NaN rows excluded (rank -1)."""
    valid = ~np.isnan(obj).any(axis=1)
    rank = np.full(len(obj), -1)
    r = 0
    while (valid & (rank < 0)).any():
        rest = np.flatnonzero(valid & (rank < 0))
        for i in rest:
            if not any(np.all(obj[j] <= obj[i]) and np.any(obj[j] < obj[i]) for j in rest):
                rank[i] = r
        r += 1
    return rank


def ref_survivors(obj, at_least=3):
    """First front, then whole following fronts until at least `at_least` (no thinning)."""
    rank = ref_ranks(obj)
    for last in range(rank.max() + 1):
        chosen = (rank >= 0) & (rank <= last)
        if chosen.sum() >= at_least:
            return chosen
    return rank >= 0


# ---------------------------------------------------------------- ZDT1 against NSGA-II


@pytest.fixture(scope="module")
def zdt1_runs():
    seeds = (0, 1)
    finals, infos = [], []
    for name in ("spann", "pde"):
        # max_survivors 50: PDE's default; SPANN's (pop_size - 1) would leave one child per
        # generation once ZDT1's continuous front fills the population
        algorithm = make(name, ZDT_POP, bounds=(0.0, 1.0), max_survivors=ZDT_POP // 2)
        states = []
        for seed in seeds:
            pop = al.vector_population(jax.random.key(seed), ZDT_POP, 30)
            states.append(algorithm.init(pop, zdt1(pop)[0], KEY))
        run = jax.jit(jax.vmap(lambda s, k, a=algorithm: al.run(a, s, k, zdt1, ZDT_STEPS)))
        final, info = run(stack(states), jax.random.split(jax.random.key(100), len(states)))
        finals.append(final)
        infos.append(info)
    final, info = (jax.tree.map(lambda *x: jnp.concatenate(x), *t) for t in (finals, infos))
    hv = HV(ref_point=REF.astype(np.float64))
    values = [
        hv(np.asarray(o, np.float64)[np.all(np.asarray(o) < REF, 1)]) for o in final.objectives
    ]
    return {"spann": values[:2], "pde": values[2:]}, final, info


@pytest.fixture(scope="module")
def nsga2_hypervolume():
    hv = HV(ref_point=REF.astype(np.float64))
    values = []
    for seed in (0, 1):
        res = minimize(get_problem("zdt1"), NSGA2(pop_size=100), ("n_eval", 20000), seed=seed)
        assert res.algorithm.evaluator.n_eval == 20000
        values.append(hv(res.F))
    return float(np.mean(values))


@pytest.mark.parametrize("name", ["spann", "pde"])
def test_zdt1_hypervolume_close_to_nsga2(zdt1_runs, nsga2_hypervolume, name):
    ours = float(np.mean(zdt1_runs[0][name]))
    print(
        f"ZDT1 hypervolume, 20,000 evaluations: {name} {ours:.4f}, NSGA-II {nsga2_hypervolume:.4f}"
    )
    assert 0.86 < nsga2_hypervolume < 0.877
    if name == "pde":
        assert min(zdt1_runs[0][name]) >= PDE_ZDT_MINIMUM
    else:
        assert ours >= (1.0 - ZDT_TOLERANCE) * nsga2_hypervolume


def test_zdt1_bounds_rates_and_thinning(zdt1_runs):
    _, final, info = zdt1_runs
    x = np.asarray(al.vector_of(final.population))
    assert x.min() >= 0.0 and x.max() <= 1.0
    for rate in (final.population.delta, final.population.eta):
        assert np.all((np.asarray(rate) >= 0.0) & (np.asarray(rate) <= 1.0))
    n = np.asarray(info.num_survivors)  # (runs, generations)
    assert n.min() >= 3 and n.max() == ZDT_POP // 2  # thinned to pop // 2, so >= 50 children
    assert np.all(n[:2, -20:] == ZDT_POP // 2)  # SPANN's front fills its 50 survivor slots
    np.testing.assert_array_equal(np.asarray(info.survivors).sum(-1), n)
    assert np.all(np.asarray(final.population.delta[2:]) == np.float32(al.PDE_CROSSOVER_RATE))
    assert np.all(np.asarray(final.generation) == ZDT_STEPS)


# ---------------------------------------------------------------- elitism, at-least-3, children


TRACES = collections.Counter()


@functools.cache
def stepper(name: str, kind: str):
    """One compiled generation of `name` (default options) on a cheap problem; counts traces."""
    algorithm, evaluate = make(name), make_cheap(kind)

    def one_step(state, key):
        TRACES[name, kind] += 1
        return al.generation(algorithm, state, key, evaluate)

    return jax.jit(one_step)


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
    batched = jax.jit(jax.vmap(lambda s, k: al.generation(algorithm, s, k, evaluate)))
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


def test_factory_validation():
    with pytest.raises(ValueError, match="min_survivors"):
        make("spann", 10, min_survivors=2)
    with pytest.raises(ValueError, match="max_survivors"):
        make("spann", 10, max_survivors=10)
    with pytest.raises(ValueError, match="repair"):
        make("spann", 10, repair="wrap")
    with pytest.raises(ValueError, match="crossover_rate"):
        make("pde", 10, crossover_rate=1.5)
    with pytest.raises(ValueError, match="made for"):
        make("spann", 10).init(zeros_population(12), jnp.zeros((12, 2)), KEY)
    with pytest.raises(ValueError, match="weights"):
        make("weighted_sum", 10, weights=(1.0, 2.0, 3.0)).init(
            zeros_population(10), jnp.zeros((10, 2)), KEY
        )
    with pytest.raises(ValueError, match="SpannOptions"):
        al.spann(10, al.PdeOptions())


def test_options_are_only_those_used():
    fields = {n: {f.name for f in dataclasses.fields(e.options)} for n, e in al.ALGORITHMS.items()}
    common = {"min_survivors", "max_survivors", "mutation", "bounds"}
    assert fields["spann"] == fields["sde"] == common | {"repair"}
    assert fields["pde"] == common | {"crossover_rate", "mutation_rate"}
    assert fields["weighted_sum"] == common | {"repair", "weights"}
    for entry in al.ALGORITHMS.values():
        assert dataclasses.is_dataclass(entry.options)
        assert all(al.option_docs(entry.options).values())  # every field described
        with pytest.raises(dataclasses.FrozenInstanceError):
            entry.options().min_survivors = 4
    with pytest.raises(TypeError):
        al.SpannOptions(crossover_rate=0.5)
    for ignored in ("spann.crossover_rate=0.5", "sde.weights=[1,0]", "pde.repair=clip"):
        with pytest.raises(config.ConfigError, match="unknown option"):
            config.load_config("quick", [f"algorithms.{ignored}"])


def test_lookup():
    assert al.lookup("pde") is al.ALGORITHMS["pde"]
    assert al.lookup("nsga2") is al.ALGORITHMS["nsga2"]
    with pytest.raises(ValueError, match="Allowed: spann, pde, sde, weighted_sum, nsga2, gde3"):
        al.lookup("nsga3")


def test_import_under_optimisation():
    # python -OO strips docstrings: the module must not build any from them.
    out = subprocess.run(
        [sys.executable, "-OO", "-c", "import evoloco.algorithms as a; print(len(a.ALGORITHMS))"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0 and out.stdout.strip() == "6", out.stderr


# ---------------------------------------------------------------- operators by distribution

OP_ROWS, OP_COLS, OP_HIDDEN, OP_CHILDREN = 3, 6, 2, 20000


def operator_population(omega_values, rho_values, delta_values, eta_values):
    """3 survivors with constant omega / rho / delta / eta values, then OP_CHILDREN free slots."""
    n = 3 + OP_CHILDREN
    pad = [0.0] * OP_CHILDREN
    omega = jnp.asarray(list(omega_values) + pad, jnp.float32)[:, None, None]
    pop = Genome(
        omega=jnp.broadcast_to(omega, (n, OP_ROWS, OP_COLS)),
        rho=jnp.broadcast_to(jnp.asarray(list(rho_values) + pad)[:, None], (n, OP_HIDDEN)),
        delta=jnp.asarray(list(delta_values) + pad, jnp.float32),
        eta=jnp.asarray(list(eta_values) + pad, jnp.float32),
    )
    return pop, jnp.arange(n) < 3


children = jax.jit(
    lambda key, pop, survivors, variation: al.children(key, pop, survivors, variation)[0],
    static_argnums=3,
)


def test_three_distinct_parents_uniform():
    a, b, c = jax.jit(al.parent_triples, static_argnums=1)(jax.random.key(0), 60000, 5)
    triples = np.stack([a, b, c], axis=1)
    assert np.all((triples >= 0) & (triples < 5))
    assert np.all((a != b) & (a != c) & (b != c))
    codes = triples @ np.array([25, 5, 1])
    possible = [25 * i + 5 * j + k for i, j, k in itertools.permutations(range(5), 3)]
    counts = np.array([(codes == p).sum() for p in possible])
    assert counts.sum() == 60000
    assert scipy.stats.chisquare(counts).pvalue > 1e-3


# The operators at exactly the survivors' (equal) rates, 0 included: children keep a1's rates.
# (How a child's rates are made is tested below, rule by rule.)
AT_PARENTS_RATES = al.Variation(self_adaptive=False)


@pytest.mark.parametrize("delta", [0.0, 0.4, 1.0])
def test_crossover_per_unit(delta):
    values = (0.0, 10.0, 30.0)
    pop, survivors = operator_population(values, (0, 0, 0), (delta,) * 3, (0.0,) * 3)
    kids = jax.device_get(children(jax.random.key(1), pop, survivors, AT_PARENTS_RATES))
    omega = kids.omega[3:]
    crossed = ~np.any(np.isin(omega, values), axis=1)  # (children, cols)
    uncrossed = np.all(np.isin(omega, values), axis=1)
    assert np.all(crossed | uncrossed)  # a column crosses whole, or not at all
    counts = crossed.sum(axis=1)
    assert counts.min() >= 1
    expected = 1 + (OP_COLS - 1) * delta
    assert abs(counts.mean() - expected) < 0.05
    assert np.all(kids.delta[3:] == np.float32(delta)) and np.all(kids.eta[3:] == 0)
    if delta == 0.0:
        # One crossed column: w = w_a1 + N(0,1) (w_a2 - w_a3), one draw per weight.
        assert np.all(counts == 1)
        base = omega[np.arange(OP_CHILDREN), 0, np.argmin(crossed, axis=1)]
        others = [[v for v in values if v != b] for b in base]
        spread = np.array([o[0] - o[1] for o in others])
        z = (omega[crossed.nonzero()[0], :, crossed.nonzero()[1]] - base[:, None]) / spread[:, None]
        assert scipy.stats.kstest(np.abs(z).ravel(), "halfnorm").pvalue > 1e-3


def test_rho_crosses_with_its_column():
    # Switches (0, 1, 1): over the 6 orders of three distinct parents, P(rho_c = 1) =
    # 4/6 * P(N(0,1) <= 0.5) (for a1 = 1, the difference is +-1; for a1 = 0, it is 0).
    pop, survivors = operator_population((0.0, 1.0, 2.0), (0, 1, 1), (1.0,) * 3, (0.0,) * 3)
    kids = children(jax.random.key(2), pop, survivors, AT_PARENTS_RATES)
    rho = np.asarray(kids.rho[3:])
    assert np.all(np.isin(rho, [0.0, 1.0]))
    assert abs(rho.mean() - 4 / 6 * scipy.stats.norm.cdf(0.5)) < 0.01


@pytest.mark.parametrize("mutation", ["gene", "unit"])
def test_mutation(mutation):
    eta = 0.2
    pop, survivors = operator_population((0.0,) * 3, (0, 0, 0), (0.0,) * 3, (eta,) * 3)
    variation = AT_PARENTS_RATES._replace(per_unit_mutation=mutation == "unit")
    kids = jax.device_get(children(jax.random.key(3), pop, survivors, variation))
    omega, rho = kids.omega[3:], kids.rho[3:]
    mutated = omega != 0.0
    assert abs(mutated.mean() - eta) < 0.01 and abs(rho.mean() - eta) < 0.01
    assert scipy.stats.kstest(omega[mutated] / eta, "norm").pvalue > 1e-3
    if mutation == "unit":
        columns = mutated.any(axis=1)
        np.testing.assert_array_equal(mutated, np.broadcast_to(columns[:, None], mutated.shape))
        np.testing.assert_array_equal(rho == 1.0, columns[:, :OP_HIDDEN])
    else:
        assert not np.all(mutated == mutated[:, :1])


def test_fixed_rates():
    # PDE's init gives every genome the fixed rates; its children keep them.
    state = make("pde", crossover_rate=0.5, mutation_rate=0.3).init(
        zeros_population(30)._replace(delta=jnp.full(30, 0.9), eta=jnp.full(30, 0.9)),
        jnp.zeros((30, 2)),
        KEY,
    )
    assert np.all(np.asarray(state.population.delta) == np.float32(0.5))
    assert np.all(np.asarray(state.population.eta) == np.float32(0.3))
    pop, survivors = operator_population((0.0,) * 3, (0, 0, 0), (0.5,) * 3, (0.3,) * 3)
    kids = children(jax.random.key(4), pop, survivors, al.Variation(self_adaptive=False))
    assert np.all(np.asarray(kids.delta) == np.float32(0.5))
    assert np.all(np.asarray(kids.eta) == np.float32(0.3))
    assert abs(float(jnp.mean(kids.omega[3:] != 0.0)) - 0.3) < 0.01


def reflect(x):
    x = np.abs(x) % 2.0
    return np.where(x > 1.0, 2.0 - x, x)


REPAIR_EXPECTATIONS = {
    "clip": lambda x: np.clip(x, 0.0, 1.0),
    "reflect": reflect,
    "resample": lambda x: np.where((x >= 0) & (x <= 1), x, 0.5),  # mean of U(0, 1)
    "floor": lambda x: np.clip(x, 0.01, 1.0),
}
OP_GENES = OP_ROWS * OP_COLS + OP_HIDDEN  # the lognormal rule's tau = 1 / sqrt(genes)


def expected_child_rate(repair, a, b, c):
    """E_z of a child's rate from parents' rates (a1, a2, a3) = (a, b, c), z ~ N(0, 1)."""
    if repair == "lognormal":
        tau = 1.0 / np.sqrt(OP_GENES)
        return scipy.stats.norm.expect(lambda z: np.clip(a * np.exp(tau * z), 0.01, 1.0))
    f = REPAIR_EXPECTATIONS[repair]
    return scipy.stats.norm.expect(lambda z: f(a + z * (b - c)))


@pytest.mark.parametrize("repair", al.REPAIRS)
def test_self_adapted_rates(repair):
    deltas = (0.2, 0.5, 0.9)
    pop, survivors = operator_population((0.0,) * 3, (0, 0, 0), deltas, deltas)
    kids = jax.device_get(children(jax.random.key(5), pop, survivors, al.Variation(repair=repair)))
    # E over the 6 orders of three distinct parents
    want = np.mean([expected_child_rate(repair, *p) for p in itertools.permutations(deltas)])
    lowest = 0.01 if repair in ("floor", "lognormal") else 0.0
    for rate in (kids.delta[3:], kids.eta[3:]):
        assert rate.min() >= lowest and rate.max() <= 1.0
        assert abs(rate.mean() - want) < 0.01
    assert (kids.delta[3:] == 0.0).any() == (repair == "clip")


def test_repair_values():
    x = jnp.array([-0.3, 1.2, 2.5, -1.7, 0.4])
    key = jax.random.key(0)
    np.testing.assert_allclose(al.repair_rates(x, key, "clip"), [0.0, 1.0, 1.0, 0.0, 0.4])
    reflected = al.repair_rates(x, key, "reflect")
    np.testing.assert_allclose(reflected, [0.3, 0.8, 0.5, 0.3, 0.4], atol=1e-6)
    resampled = np.asarray(al.repair_rates(x, key, "resample"))
    assert resampled[4] == np.float32(0.4) and np.all((resampled >= 0) & (resampled <= 1))
    assert np.all(resampled[:4] != np.asarray(x)[:4])
    for rule in ("floor", "lognormal"):
        floored = al.repair_rates(x, key, rule)
        np.testing.assert_allclose(floored, [0.01, 1.0, 1.0, 0.01, 0.4], rtol=1e-6)


@functools.cache
def run_from_dead_rates(repair: str | None, generations: int = 3):
    """SPANN (options default but `repair`) on the cheap conflict problem, 3 generations from a
    population whose delta and eta are all 0: the final population's (delta, eta)."""
    options = {} if repair is None else {"repair": repair}
    algorithm, evaluate = make("spann", **options), make_cheap("conflict")
    pop = cheap_population(jax.random.key(3))
    pop = pop._replace(delta=jnp.zeros(CHEAP_POP), eta=jnp.zeros(CHEAP_POP))
    run = jax.jit(lambda s, k: al.run(algorithm, s, k, evaluate, generations)[0])
    final = run(algorithm.init(pop, evaluate(pop)[0], KEY), jax.random.key(4))
    return np.asarray(final.population.delta), np.asarray(final.population.eta)


def test_default_rule_brings_rates_back_from_zero():
    # issue 23: with "clip" a rate of 0 in every survivor is 0 in every child, for ever
    for rate in run_from_dead_rates(None):
        assert np.mean(rate >= 1e-3) > 0.5, rate
        assert rate.max() <= 1.0


def test_clip_absorbs_rates_at_zero():
    # the test above can fail: under the old default the rates never come back
    for rate in run_from_dead_rates("clip"):
        assert np.all(rate == 0.0)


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


# ---------------------------------------------------------------- runtime hyperparameters

# (algorithm, option, two values): numeric options of every family in the registry
RUNTIME_OPTIONS = [
    ("spann", "min_survivors", 3, 6),
    ("spann", "max_survivors", 3, 29),
    ("pde", "crossover_rate", 0.1, 0.7),
    ("pde", "mutation_rate", 0.01, 0.3),
    ("weighted_sum", "weights", (0.5, 0.5), (0.9, 0.1)),
    ("sde", "min_survivors", 3, 5),
    ("nsga2", "crossover_eta", 20.0, 5.0),
    ("nsga2", "mutation_eta", 20.0, 7.0),
    ("nsga2", "mutation_rate", 0.05, 0.4),
    ("gde3", "scale_factor", 0.5, 0.9),
    ("gde3", "crossover_rate", 0.5, 0.2),
]
RUNTIME_GENERATIONS = 5


def _evolve(algorithm, pop, objectives, key, params=None):
    """init and RUNTIME_GENERATIONS generations on the conflicting cheap problem."""
    state = algorithm.init(pop, objectives, KEY, params)
    return al.run(algorithm, state, key, make_cheap("conflict"), RUNTIME_GENERATIONS, params)


def assert_same_bits(got, want):
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize(("name", "option", "first", "second"), RUNTIME_OPTIONS)
def test_two_values_of_a_numeric_option_run_through_one_program(name, option, first, second):
    """Both values through ONE compiled program (params traced) give the bits of each value
    compiled alone (params closed over as constants, the study's way), and differ."""
    algs = [make(name, **{option: v}) for v in (first, second)]
    assert type(algs[0].params) is type(algs[1].params)
    pop = cheap_population(jax.random.key(1))
    objectives = CHEAP["conflict"](pop)[0]
    key = jax.random.key(2)
    chex.clear_trace_counter()

    def evolve(pop, objectives, key, params):
        return _evolve(algs[0], pop, objectives, key, params)

    shared = jax.jit(chex.assert_max_traces(evolve, n=1))
    for alg in algs:
        alone = jax.jit(functools.partial(_evolve, alg))(pop, objectives, key)
        assert_same_bits(shared(pop, objectives, key, alg.params), alone)
    runs = [shared(pop, objectives, key, alg.params) for alg in algs]
    assert any(
        not np.array_equal(a, b, equal_nan=True)
        for a, b in zip(jax.tree.leaves(runs[0]), jax.tree.leaves(runs[1]), strict=True)
    ), "the option changed nothing"


def fixed_order(pop: Genome):
    """A cheap problem whose float sums have one order, vmapped or not (two conflicting
    objectives; sum(rho) of 0 / 1 values is exact in any order)."""
    w = pop.omega
    f1 = (w[:, 0, 0] - 1.0) ** 2 + (w[:, 1, 1] - 1.0) ** 2 - 0.3 * jnp.sum(pop.rho, axis=1)
    return jnp.stack([f1, genome.num_active_hidden(pop)], axis=1), w[:, 0, 0] > 2.0


def test_params_vmap_like_seeds():
    """A batch of PDE crossover rates, vmapped in one program: each lane is its value alone, bit
    for bit but for the means of Info (a float32 mean of N rates sums in another order under
    vmap: within N ulps)."""
    rates = (0.1, 0.4, 0.9)
    algs = [make("pde", crossover_rate=r) for r in rates]
    pop = cheap_population(jax.random.key(1))
    objectives = fixed_order(pop)[0]
    key = jax.random.key(2)

    def evolve(params, alg=algs[0]):
        state = alg.init(pop, objectives, KEY, params)
        return al.run(alg, state, key, fixed_order, RUNTIME_GENERATIONS, params)

    batch = jax.tree.map(lambda *x: np.stack(x), *[a.params for a in algs])
    lanes = jax.jit(jax.vmap(evolve))(batch)
    for i, alg in enumerate(algs):
        state, info = jax.jit(functools.partial(evolve, None, alg))()
        lane_state, lane_info = jax.tree.map(lambda x, i=i: x[i], lanes)
        assert_same_bits(lane_state, state)
        means = ("mean_delta", "mean_eta")
        assert_same_bits(
            lane_info._replace(mean_delta=0, mean_eta=0), info._replace(mean_delta=0, mean_eta=0)
        )
        for field in means:
            np.testing.assert_allclose(
                getattr(lane_info, field), getattr(info, field), rtol=CHEAP_POP * 2**-23
            )
    np.testing.assert_array_equal(lanes[0].population.delta[:, 0], np.float32(rates))


def test_the_algorithm_says_its_lowest_rate():
    floor, clip = make("spann"), make("sde", repair="clip")
    assert floor.lowest_rate == al.RATE_FLOOR and clip.lowest_rate == 0.0
    assert make("pde").lowest_rate == 0.0 and make("nsga2").lowest_rate == 0.0
    # the lowest rate a child gets: a population of rates at 0 gives children at the floor
    pop = zeros_population(CHEAP_POP)
    for alg in (floor, clip):
        state = alg.init(pop, CHEAP["aligned"](pop)[0], KEY)
        proposal = alg.propose(state, jax.random.key(3))
        kids = np.asarray(proposal.population.delta)[~np.asarray(proposal.survivors)]
        assert kids.size and (kids == np.float32(alg.lowest_rate)).all()


# ---------------------------------------------------------------- the example of the package


def test_the_package_example_runs_and_asks_and_tells_like_generation(capsys):
    """The loop of evoloco/algorithms/__init__.py: it runs as printed; ask and tell are propose
    and accept (the same bits as `generation`); the stored objectives are those a fresh
    evaluation of the final population gives; the best f1 never drops (SPANN keeps its
    non-dominated set)."""
    code = al.__doc__.split("```python\n")[1].split("```")[0]
    scope = {}
    exec(compile(code, "evoloco/algorithms/__init__.py", "exec"), scope)
    lines = capsys.readouterr().out.splitlines()
    assert [int(line.split()[0]) for line in lines] == [0, 1, 2]
    best = [float(line.split()[1]) for line in lines]
    assert best == sorted(best)
    spann, state, evaluate = scope["spann"], scope["state"], scope["evaluate"]
    assert spann.ask == spann.propose and spann.tell == spann.accept
    objectives, _ = jax.jit(scope["evaluate"])(state.population)
    np.testing.assert_array_equal(objectives, state.objectives)
    pop = genome.init_population(jax.random.key(0), 8)
    again = spann.init(pop, jax.jit(evaluate)(pop)[0], jax.random.key(1))
    step = jax.jit(lambda s, k: al.generation(spann, s, k, evaluate))
    for g in range(3):
        again, _ = step(again, jax.random.fold_in(jax.random.key(2), g))
    assert_same_bits(again, state)
