"""NSGA-II and GDE3 (evoloco.algorithms.nsga2, gde3) against pymoo: its sorting and crowding
functions on random fronts, its SBX and polynomial mutation by distribution, its NSGA-II and GDE3
on ZDT1 (5,000 evaluations; the full 20,000 in benchmarks/baselines_zdt.py), the selection
rules against brute force, and a tiny study with its hypervolume history and report."""

import csv
import functools
import io
import itertools
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import matplotlib.image as mpimg
import numpy as np
import pytest
import scipy.stats
from pymoo.algorithms.moo.gde3 import GDE3
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.indicators.hv import HV
from pymoo.operators.crossover.sbx import SBX, cross_sbx
from pymoo.operators.mutation.pm import PM, mut_pm
from pymoo.operators.survival.rank_and_crowding.metrics import calc_crowding_distance
from pymoo.optimize import minimize
from pymoo.problems import get_problem
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

from benchmarks.baselines_zdt import TOLERANCE, evoloco_runs, hypervolume
from evoloco import algorithms as al
from evoloco import config as cfg
from evoloco import genome, pareto, report, runner, study
from evoloco.genome import Genome
from tests.algorithm_problems import brief_jit

BASELINES = ("nsga2", "gde3")
ranks = brief_jit(pareto.ranks)
ranks_enough = brief_jit(pareto.ranks, static_argnums=2)
crowding = brief_jit(pareto.crowding_distance)


def pymoo_fronts(obj: np.ndarray) -> list[np.ndarray]:
    return NonDominatedSorting().do(np.asarray(obj, np.float64))


def random_objectives(rng, n: int, k: int, integer_last: bool) -> np.ndarray:
    obj = rng.random((n, k)).astype(np.float32)
    if integer_last:  # like f2, hidden units: ties in one objective
        obj[:, -1] = rng.integers(0, 6, n)
    return obj


# ---------------------------------------------------------------- sorting and crowding vs pymoo


@pytest.mark.parametrize("k", [2, 3])
def test_ranks_and_crowding_match_pymoo(k):
    rng = np.random.default_rng(k)
    for n, integer_last in itertools.product((7, 23, 60), (False, True)):
        for _ in range(3):
            obj = random_objectives(rng, n, k, integer_last)
            fronts = pymoo_fronts(obj)
            want = np.empty(n, int)
            for r, front in enumerate(fronts):
                want[front] = r
            rank = np.asarray(ranks(jnp.asarray(obj)))
            np.testing.assert_array_equal(rank, want)
            partial = np.asarray(ranks_enough(jnp.asarray(obj), None, n // 2))
            last = partial[partial < n].max()  # fronts up to the one that reached n // 2
            assert (want < last).sum() < n // 2 <= (partial < n).sum()
            np.testing.assert_array_equal(partial, np.where(want <= last, want, n))
            got = np.asarray(crowding(jnp.asarray(obj), jnp.asarray(rank)))
            for front in fronts:
                # pymoo's crowding distance is the mean over the objectives, evoloco's the sum
                ref = calc_crowding_distance(obj[front].astype(np.float64)) * k
                ref = ref if len(front) > 2 else np.full(len(front), np.inf)
                np.testing.assert_allclose(got[front], ref, rtol=1e-5, atol=1e-6)


def ref_crowded_best(obj: np.ndarray, count: int, valid: np.ndarray) -> np.ndarray:
    """Deb's environmental selection from pymoo's sorting and crowding: whole fronts, then the
    most spread rows of the front that does not fit (sorted by crowding, stable); invalid last."""
    rows = np.flatnonzero(valid)
    chosen = []
    for front in pymoo_fronts(obj[rows]):
        front = rows[front]
        if len(chosen) + len(front) <= count:
            chosen += list(front)
            continue
        cd = calc_crowding_distance(obj[front].astype(np.float64)) if len(front) > 2 else None
        order = np.argsort(-cd, kind="stable") if cd is not None else np.arange(len(front))
        chosen += list(front[order][: count - len(chosen)])
        break
    rest = [i for i in range(len(obj)) if i not in chosen]
    return np.array((chosen + rest)[:count])


def test_crowded_best_matches_reference():
    rng = np.random.default_rng(5)
    best = brief_jit(al.crowded_best, static_argnums=1)
    for integer_last in (False, True):
        for _ in range(6):
            obj = random_objectives(rng, 40, 2, integer_last)
            valid = rng.random(40) < 0.9
            chosen, rank, spread = best(jnp.asarray(obj), 20, jnp.asarray(valid))
            want = ref_crowded_best(obj, 20, valid)
            assert set(np.asarray(chosen)) == set(want)
            np.testing.assert_array_equal(np.asarray(ranks(jnp.asarray(obj), valid))[chosen], rank)
            assert np.all(np.diff(np.asarray(rank)) >= 0)  # best fronts first
            assert np.isfinite(np.asarray(spread)).any()


# ---------------------------------------------------------------- operators vs pymoo's

DRAWS = 20000


def test_sbx_matches_pymoo_bounded_and_the_plain_formula_unbounded():
    x1, x2 = jnp.full((DRAWS, 1), 0.2), jnp.full((DRAWS, 1), 0.6)
    c1, c2 = brief_jit(al.sbx, static_argnums=(3, 4, 5, 6))(
        jax.random.key(0), x1, x2, 1.0, 15.0, 0.0, 1.0
    )
    c1, c2 = np.asarray(c1[:, 0]), np.asarray(c2[:, 0])
    X = np.stack([np.asarray(x1), np.asarray(x2)]).astype(np.float64)  # (2, matings, 1)
    half = np.full((DRAWS, 1), 0.5)
    theirs = cross_sbx(
        X,
        np.zeros(1),
        np.ones(1),
        np.full((DRAWS, 1), 15.0),
        half,
        half,
        random_state=np.random.default_rng(0),
    )
    theirs = theirs.astype(np.float32)
    for ours, ref in ((c1, theirs[0, :, 0]), (c2, theirs[1, :, 0])):
        crossed, ref_crossed = ours[ours != np.float32(0.2)], ref[ref != np.float32(0.2)]
        crossed, ref_crossed = (
            crossed[crossed != np.float32(0.6)],
            ref_crossed[ref_crossed != np.float32(0.6)],
        )
        assert abs(len(crossed) / DRAWS - 0.5) < 0.02 and abs(len(ref_crossed) / DRAWS - 0.5) < 0.02
        assert scipy.stats.ks_2samp(crossed, ref_crossed).pvalue > 1e-3
        assert crossed.min() >= 0.0 and crossed.max() <= 1.0
    # unbounded, parents 0 and 1: beta = |c2 - c1| has P(beta <= b) = 0.5 b^(eta + 1) for
    # b <= 1 and 1 - 0.5 b^-(eta + 1) above (Deb & Agrawal 1995)
    eta = 20.0
    c1, c2 = al.sbx(jax.random.key(1), jnp.zeros((DRAWS, 1)), jnp.ones((DRAWS, 1)), 1.0, eta)
    c1, c2 = np.asarray(c1[:, 0]), np.asarray(c2[:, 0])
    crossed = ~((c1 == 0.0) & (c2 == 1.0))
    assert abs(crossed.mean() - al.SBX_VARIABLE_RATE) < 0.02
    np.testing.assert_allclose(c1 + c2, 1.0, atol=1e-5)

    def cdf(b):
        return np.where(b <= 1, 0.5 * b ** (eta + 1), 1 - 0.5 * b ** -(eta + 1))

    assert scipy.stats.kstest(np.abs(c2 - c1)[crossed], cdf).pvalue > 1e-3


@pytest.mark.parametrize("x", [0.05, 0.5])
def test_polynomial_mutation_matches_pymoo(x):
    ours = al.polynomial_mutation(jax.random.key(2), jnp.full((DRAWS, 1), x), 1.0, 20.0, 0.0, 1.0)
    theirs = mut_pm(
        np.full((DRAWS, 1), x),
        np.zeros(1),
        np.ones(1),
        np.full(DRAWS, 20.0),
        np.ones(DRAWS),
        at_least_once=False,
        random_state=np.random.default_rng(2),
    )
    ours = np.asarray(ours[:, 0])
    assert ours.min() >= 0.0 and ours.max() <= 1.0
    assert scipy.stats.ks_2samp(ours, theirs[:, 0]).pvalue > 1e-3


def test_polynomial_mutation_unbounded_and_bitflip():
    # x_u - x_l = span: delta = (y - x) / span has P(delta <= d) = 0.5 (1 + d)^(eta + 1) for
    # d <= 0, 1 - 0.5 (1 - d)^(eta + 1) above (Deb & Goyal 1996)
    eta, span = 20.0, 4.0
    y = al.polynomial_mutation(jax.random.key(3), jnp.zeros((DRAWS, 1)), 1.0, eta, span=span)
    d = np.asarray(y[:, 0]) / span

    def cdf(d):
        return np.where(d <= 0, 0.5 * (1 + d) ** (eta + 1), 1 - 0.5 * (1 - d) ** (eta + 1))

    assert scipy.stats.kstest(d, cdf).pvalue > 1e-3
    some = al.polynomial_mutation(jax.random.key(4), jnp.zeros((DRAWS, 5)), 0.2, eta, span=span)
    assert abs(float(jnp.mean(some != 0.0)) - 0.2) < 0.01
    bits = al.bitflip(jax.random.key(5), jnp.zeros((DRAWS, 4)), None)
    assert abs(float(jnp.mean(bits)) - 0.25) < 0.01 and set(np.unique(bits)) == {0.0, 1.0}


# ---------------------------------------------------------------- ZDT1 against pymoo

ZDT_POP, ZDT_GENERATIONS, ZDT_SEEDS = 40, 124, (0, 1, 2, 3)  # 40 + 124 x 40 = 5,000 evaluations
# pymoo's NSGA-II here with Deb's parameters, evoloco's (SBX eta_c 20; polynomial mutation eta_m
# 20, each variable w.p. 1 / D): pymoo's defaults (eta_c 15, 90% of genomes mutated) converge
# faster early on, though not at 20,000 evaluations (benchmarks/results/baselines_zdt_cpu.json).
# Measured on CPU: nsga2 0.787 against 0.789, gde3 0.8435 against 0.844.
PYMOO_AT_DEBS = {
    "nsga2": lambda: NSGA2(
        pop_size=ZDT_POP, crossover=SBX(eta=20, prob=0.9), mutation=PM(eta=20, prob=1.0)
    ),
    "gde3": lambda: GDE3(pop_size=ZDT_POP, CR=0.5, F=0.5),
}


@pytest.mark.parametrize("name", BASELINES)
def test_zdt1_hypervolume_close_to_pymoo(name):
    ours = evoloco_runs(name, "zdt1", ZDT_SEEDS, ZDT_POP, ZDT_GENERATIONS)
    evaluations = ZDT_POP * (ZDT_GENERATIONS + 1)
    theirs = [
        hypervolume(
            minimize(get_problem("zdt1"), PYMOO_AT_DEBS[name](), ("n_eval", evaluations), seed=s).F
        )
        for s in ZDT_SEEDS
    ]
    print(
        f"ZDT1, {evaluations} evaluations: evoloco {name} {np.mean(ours):.4f}, "
        f"pymoo {np.mean(theirs):.4f}"
    )
    assert np.mean(theirs) > 0.7  # pymoo got somewhere: the comparison means something
    assert np.mean(ours) >= (1.0 - TOLERANCE) * np.mean(theirs)


# ---------------------------------------------------------------- selection against brute force

SIZES = dict(num_hidden=3, num_inputs=2, num_outputs=2)
POP = 8


def cheap(pop: Genome):
    """(N, 2): a continuous f1 of the weights against f2 = active hidden units."""
    f1 = jnp.mean((pop.omega - 0.5) ** 2, axis=(1, 2)) - 0.2 * jnp.sum(pop.rho, axis=1)
    return jnp.stack([f1, genome.num_active_hidden(pop)], axis=1), jnp.zeros(f1.shape, bool)


class Compiled(NamedTuple):
    algorithm: al.Algorithm
    init: Any  # jitted (population, objectives) -> state
    propose: Any  # jitted
    accept: Any  # jitted


@functools.cache
def compiled(name: str, **options) -> Compiled:
    entry = al.lookup(name)
    alg = entry.make(POP, entry.options(**options))
    return Compiled(alg, brief_jit(alg.init), brief_jit(alg.propose), brief_jit(alg.accept))


def first_state(name: str, seed: int = 0, **options):
    pop = genome.init_population(jax.random.key(seed), POP, **SIZES)
    return compiled(name, **options).init(pop, cheap(pop)[0], jax.random.key(0))


def one_generation(name: str, state, key):
    c = compiled(name)
    proposal = c.propose(state, key)
    return c.accept(state, proposal, *cheap(proposal.population))


@pytest.mark.parametrize("name", BASELINES)
def test_next_population_is_the_reference_selection(name):
    propose, accept = compiled(name).propose, compiled(name).accept
    state = first_state(name)
    assert np.all(np.isnan(np.asarray(state.population.delta)))  # no rates, as evosax's
    for key in jax.random.split(jax.random.key(1), 5):
        proposal = propose(state, key)
        obj, failed = cheap(proposal.population)
        new, info = accept(state, proposal, obj, failed)
        parents, kids = np.asarray(state.objectives), np.asarray(obj)
        pool = np.concatenate([parents, kids])
        if name == "nsga2":
            valid = np.ones(2 * POP, bool)
        else:  # GDE3: a trial weakly dominating its target replaces it, a dominated one goes
            trial_wins = np.all(kids <= parents, axis=1)
            parent_wins = np.all(parents <= kids, axis=1) & np.any(parents < kids, axis=1)
            valid = np.concatenate([~trial_wins, ~parent_wins])
            assert valid.sum() >= POP
        want = ref_crowded_best(pool, POP, valid)
        got = np.asarray(new.objectives)
        assert sorted(map(tuple, got)) == sorted(map(tuple, pool[want]))
        np.testing.assert_array_equal(np.asarray(info.accepted).sum(), (want >= POP).sum())
        pool_omega = np.concatenate([state.population.omega, proposal.population.omega])
        new_omega = np.asarray(new.population.omega)
        for i in range(POP):  # each genome keeps its own objectives
            j = np.flatnonzero(np.all(pool == got[i], axis=1))
            assert any(np.array_equal(pool_omega[k], new_omega[i]) for k in j)
        assert int(info.num_survivors) == 0 and not np.asarray(info.survivors).any()
        assert np.all(np.isin(np.asarray(new.population.rho), [0.0, 1.0]))
        state = new


def test_gde3_trial_is_de_rand_1_from_three_other_rows():
    # CR = 0: one gene crosses; it is x_r1 + F (x_r2 - x_r3), r1, r2, r3 distinct and not the
    # target; every other gene is the target's (bit flips off)
    f = 0.7
    options = dict(crossover_rate=0.0, scale_factor=f, bitflip_rate=0.0)
    state = first_state("gde3", **options)
    x = np.asarray(state.population.omega).reshape(POP, -1)
    proposal = compiled("gde3", **options).propose(state, jax.random.key(3))
    trial = np.asarray(proposal.population.omega).reshape(POP, -1)
    changed_rows = 0
    for i in range(POP):
        diff = np.flatnonzero(trial[i] != x[i])
        assert len(diff) <= 1
        if not len(diff):
            continue  # the crossing gene was a switch
        g = diff[0]
        others = [r for r in range(POP) if r != i]
        assert any(
            np.isclose(trial[i, g], x[a, g] + f * (x[b, g] - x[c, g]), rtol=1e-5, atol=1e-6)
            for a, b, c in itertools.permutations(others, 3)
        )
        changed_rows += 1
    assert changed_rows >= POP // 2


@pytest.mark.parametrize("name", BASELINES)
def test_vmapped_lanes_equal_single_runs(name):
    alg = compiled(name).algorithm
    states = [first_state(name, seed=s) for s in (0, 1)]
    keys = jax.random.split(jax.random.key(6), 2)
    batched = brief_jit(jax.vmap(lambda s, k: al.generation(alg, s, k, cheap)))
    both, _ = batched(jax.tree.map(lambda *x: jnp.stack(x), *states), keys)
    for i in range(2):
        alone, _ = one_generation(name, states[i], keys[i])
        chex.assert_trees_all_close(
            jax.tree.map(lambda x, i=i: x[i], both), alone, rtol=1e-5, atol=1e-6
        )


def test_options_are_checked():
    with pytest.raises(ValueError, match="crossover_rate"):
        al.nsga2(10, al.Nsga2Options(crossover_rate=1.5))
    with pytest.raises(ValueError, match="mutation_eta"):
        al.nsga2(10, al.Nsga2Options(mutation_eta=float("nan")))
    with pytest.raises(ValueError, match="scale_factor"):
        al.gde3(10, al.Gde3Options(scale_factor=0.0))
    with pytest.raises(ValueError, match="bounds"):
        al.gde3(10, al.Gde3Options(bounds=(1.0, 0.0)))
    with pytest.raises(ValueError, match="at least 4"):
        al.gde3(3)
    with pytest.raises(ValueError, match="Gde3Options"):
        al.gde3(10, al.Nsga2Options())
    with pytest.raises(cfg.ConfigError, match="bitflip_rate"):
        cfg.load_config("quick", ["algorithms.nsga2.bitflip_rate=2"])
    assert cfg.load_config("quick").study.algorithms == ("spann",)
    assert cfg.StudyConfig().algorithms == al.THESIS_ALGORITHMS  # the default stays the thesis's


# ---------------------------------------------------------------- a tiny study, end to end


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    config = cfg.load_config(
        "quick",
        [
            "study.algorithms=[spann,nsga2,gde3]",
            "study.architectures=[NNType0]",
            "evolution.population=6",
            "evolution.generations=3",
            "evolution.steps=5",
            "evolution.num_hidden=3",
            "run.chunk=3",
            "run.video=false",
            "run.progress=false",
        ],
    )
    run_dir = runner.run(config, tmp_path_factory.mktemp("baselines") / "run")
    report.write_report(run_dir, replay=False)
    return config, run_dir


def test_study_history_hypervolume_is_pymoos(tiny_study):
    config, run_dir = tiny_study
    h = np.load(run_dir / "history.npz")
    assert h["hypervolume"].shape == (3, 3, 1, 2)
    f1_ref, f2_ref = study.hypervolume_reference(config.evolution.num_hidden)
    assert (f1_ref, f2_ref) == (0.0, 4.0)
    hv = HV(ref_point=np.array([-f1_ref, f2_ref]))
    for index in np.ndindex(h["hypervolume"].shape[1:]):
        d, n = h["front_distance"][(-1, *index)], h["front_hidden"][(-1, *index)]
        points = np.stack([-d, n], 1)[np.isfinite(d) & (d > 0)].astype(np.float64)
        want = hv(points) if len(points) else 0.0
        np.testing.assert_allclose(h["hypervolume"][(-1, *index)], want, rtol=1e-5, atol=1e-7)
    assert np.all(h["hypervolume"] >= 0.0) and h["hypervolume"][-1].max() > 0.0


def test_study_report_has_hypervolume_curves_and_tests(tiny_study):
    _, run_dir = tiny_study
    text = (run_dir / "comparisons.md").read_text()
    assert "final hypervolume: SPANN against each comparison algorithm" in text
    assert "f1 = 0 m, f2 = 4 hidden units" in text
    for name in BASELINES:
        assert f"| NNType0 | {name} |" in text
    rows = list(
        csv.DictReader(io.StringIO((run_dir / "tables/hypervolume_generations.csv").read_text()))
    )
    assert len(rows) == 3 * 1 * 3 and {r["reference_f2"] for r in rows} == {"4.0"}
    h = np.load(run_dir / "history.npz")
    row = next(r for r in rows if r["algorithm"] == "gde3" and r["generation"] == "3")
    np.testing.assert_allclose(float(row["mean"]), h["hypervolume"][-1, 2, 0].mean(), rtol=1e-6)
    img = mpimg.imread(run_dir / "plots" / "hypervolume.png")
    assert img.shape[:2] == report.figure_pixels("hypervolume", 1)  # one panel per architecture
    assert img[..., :3].std() > 0.05
