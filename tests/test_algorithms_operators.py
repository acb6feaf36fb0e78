"""The DE family's variation operators against their distributions: three distinct parents,
crossover per unit, mutation, fixed and self-adapted rates under every repair rule, and rates
that die at 0 or come back."""

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from evoloco import algorithms as al
from evoloco.genome import Genome
from tests.algorithm_problems import (
    CHEAP_POP,
    KEY,
    brief_jit,
    cheap_population,
    make,
    make_cheap,
    zeros_population,
)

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


children = brief_jit(
    lambda key, pop, survivors, variation: al.children(key, pop, survivors, variation)[0],
    static_argnums=3,
)


def test_three_distinct_parents_uniform():
    a, b, c = brief_jit(al.parent_triples, static_argnums=1)(jax.random.key(0), 60000, 5)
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


SELF_ADAPTED = (0.2, 0.5, 0.9)  # the survivors' delta and eta


@pytest.fixture(scope="module")
def self_adapted_children():
    """{repair: the children (a host Genome)} of survivors whose rates are SELF_ADAPTED, under
    each rule of al.REPAIRS from one key, made by one compiled program: the rules share the
    parents and genes, so it compiles in about a third of the time of one program per rule."""
    pop, survivors = operator_population((0.0,) * 3, (0, 0, 0), SELF_ADAPTED, SELF_ADAPTED)

    def every_rule(key, pop, survivors):
        return {r: al.children(key, pop, survivors, al.Variation(repair=r))[0] for r in al.REPAIRS}

    return jax.device_get(brief_jit(every_rule)(jax.random.key(5), pop, survivors))


@pytest.mark.parametrize("repair", al.REPAIRS)
def test_self_adapted_rates(self_adapted_children, repair):
    deltas = SELF_ADAPTED
    kids = self_adapted_children[repair]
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
