"""evoloco.findings: every verdict made to come out each way on constructed data, against scipy
(and a closed-testing Holm), and the chapter's tables as scipy's tests give them; the versions,
the run directories read and the committed page are tests/test_reproduction_provenance.py's."""

import itertools

import numpy as np
import pytest
import scipy.stats

from evoloco import stats
from evoloco.findings import claims as cl
from evoloco.findings import metrics as fm
from evoloco.findings import page, runs
from evoloco.findings import statistics as st
from tests.reproduction_helpers import ALGS, ARCHS, SEEDS, SHAPE, make_run


def word(results):
    """The verdict word of a judge's only result."""
    (result,) = results
    return result.verdict.word


# ----------------------------------------------------------------------------- stats


@pytest.mark.parametrize("level", [0.95, 0.99])
def test_difference_ci_is_scipys_interval(level):
    rng = np.random.default_rng(1)
    x1 = rng.normal(1.0, 0.2, 12)
    x2 = x1 + rng.normal(0.1, 0.3, 12)
    x2[3] = np.nan  # a pair left out
    got = stats.difference_ci(x1, x2, level)
    keep = ~np.isnan(x2)
    ref = scipy.stats.ttest_rel(x2[keep], x1[keep]).confidence_interval(level)
    assert got.n == 11 and got.mean == pytest.approx(np.mean(x2[keep] - x1[keep]))
    assert (got.low, got.high) == (pytest.approx(ref.low), pytest.approx(ref.high))
    assert np.isnan(stats.difference_ci([1.0], [2.0]).low)


def test_minimum_detectable_effect_has_the_power_it_says():
    """At the returned difference, the paired test rejects in 80% of simulated experiments
    (scipy.stats.ttest_rel), at 0.7 of it clearly less often."""
    rng = np.random.default_rng(0)
    n, sd = 10, 0.03
    mde = stats.minimum_detectable_effect(sd, n, 0.05, 0.8)
    for scale, low, high in ((1.0, 0.785, 0.815), (0.7, 0.45, 0.55)):
        d = rng.normal(scale * mde, sd, (40000, n))
        power = np.mean(scipy.stats.ttest_1samp(d, 0.0, axis=1).pvalue < 0.05)
        assert low < power < high, (scale, power)
    # large n: the normal approximation (z_{0.975} + z_{0.8}) sd / sqrt(n)
    z = scipy.stats.norm.ppf(0.975) + scipy.stats.norm.ppf(0.8)
    assert stats.minimum_detectable_effect(1.0, 4000) == pytest.approx(z / np.sqrt(4000), rel=1e-3)
    # two pairs (df 1): the lower tail underflows far from 0, the root still exists
    nc = stats.minimum_detectable_effect(1.0, 2) * np.sqrt(2)
    crit = scipy.stats.t.ppf(0.975, 1)
    power = scipy.stats.nct.sf(crit, 1, nc) + np.nan_to_num(scipy.stats.nct.cdf(-crit, 1, nc))
    assert power == pytest.approx(0.8, abs=1e-6)
    assert stats.minimum_detectable_effect(0.0, 10) == 0.0
    assert np.isnan(stats.minimum_detectable_effect(1.0, 1))


def tost(d, low, high):
    """scipy's one-sided tests at 2.5% each: the 95% interval lies above `low`, below `high`."""
    above = np.isinf(low) or scipy.stats.ttest_1samp(d, low, alternative="greater").pvalue < 0.025
    below = np.isinf(high) or scipy.stats.ttest_1samp(d, high, alternative="less").pvalue < 0.025
    return above and below


@pytest.mark.parametrize(
    ("shift", "spread", "expected"),
    [
        (0.0, 0.05, "inside"),
        (0.5, 0.05, "outside"),
        (-0.5, 0.05, "outside"),
        (0.0, 1.0, "inconclusive"),
        (0.09, 0.05, "inconclusive"),
    ],
)
def test_within_margin_is_tost(shift, spread, expected):
    d = shift + spread * np.random.default_rng(2).standard_normal(10)
    diff = stats.difference_ci(np.zeros(10), d)
    assert stats.within_margin(diff, -0.1, 0.1) == expected
    assert (expected == "inside") == tost(d, -0.1, 0.1)
    outside = (
        scipy.stats.ttest_1samp(d, 0.1, alternative="greater").pvalue < 0.025
        or scipy.stats.ttest_1samp(d, -0.1, alternative="less").pvalue < 0.025
    )
    assert (expected == "outside") == outside
    # one-sided band: "not more than 0.1 above"
    one_sided = stats.within_margin(diff, -np.inf, 0.1)
    assert (one_sided == "inside") == tost(d, -np.inf, 0.1)


# ----------------------------------------------------------------------------- verdicts


def spann_against(others_minus_spann, noise=0.02, seed=0):
    """best-f1-like values (A, T, S): SPANN 1.0, each other algorithm 1.0 + the given shift per
    architecture, plus paired noise."""
    rng = np.random.default_rng(seed)
    values = np.ones(SHAPE) + rng.normal(0, noise, SHAPE)
    for a, shift in enumerate(others_minus_spann, start=1):
        values[a] = values[0] + np.asarray(shift)[:, None] + rng.normal(0, noise, SHAPE[1:])
    return values


def scipy_direction(x_base, x_other, sign):
    """+1 shown, -1 significant the other way, 0 not significant (scipy's two-tailed p)."""
    res = scipy.stats.ttest_rel(x_other, x_base)
    if res.pvalue >= 0.05:
        return 0
    return 1 if np.sign(res.statistic) == sign else -1


def against(values, other="pde"):
    return st.compared(np.swapaxes(values, 0, 1), ARCHS, ALGS, "spann", other)


@pytest.mark.parametrize(
    ("shift", "expected"),
    [(0.3, "agrees"), (-0.3, "disagrees"), (0.0, "inconclusive")],
)
def test_direction_verdict_three_ways(shift, expected):
    values = spann_against([[shift, shift, shift, 0.3]] * 3)
    tests = against(values)
    got = st.direction(tests, +1, "higher", "lower")
    assert got.word == expected
    by_scipy = [scipy_direction(c.x1, c.x2, +1) for c in tests]
    if expected == "agrees":
        assert by_scipy == [1, 1, 1, 1]
    elif expected == "disagrees":
        assert got.text == "disagrees: significantly lower in NNType0, NNType1, NNType2"
        assert by_scipy.count(-1) == 3
    else:
        assert 0 in by_scipy and -1 not in by_scipy
        assert "detectable" in got.reason


def closed_holm(p, alpha):
    """Holm as the closed test of Bonferroni tests: H_i is rejected iff every intersection of
    hypotheses that holds i has its smallest p at most alpha / its size."""
    m = len(p)
    return np.array(
        [
            all(
                min(p[j] for j in subset) <= alpha / len(subset)
                for k in range(1, m + 1)
                for subset in itertools.combinations(range(m), k)
                if i in subset
            )
            for i in range(m)
        ]
    )


@pytest.mark.parametrize("seed", range(6))
def test_holm_is_the_closed_bonferroni_test(seed):
    rng = np.random.default_rng(seed)
    p = np.concatenate([rng.uniform(0, 0.03, 3), rng.uniform(0, 1, 4)])
    rng.shuffle(p)
    np.testing.assert_array_equal(st.holm(p, 0.05), closed_holm(list(p), 0.05))
    with_nan = np.append(p, np.nan)
    np.testing.assert_array_equal(st.holm(with_nan, 0.05)[:-1], closed_holm(list(p), 0.05))
    line = st.chance_line(p, "tests")
    assert line.startswith(f"{int(np.sum(p < 0.05))} of 7 tests significant")
    assert "about 0.4 would be by chance" in line  # 7 x 0.05
    assert f"; {int(closed_holm(list(p), 0.05).sum())} after Holm" in line


def test_holm_turns_a_direction_claim_both_ways():
    """Four architectures significant at 0.05 each, but not after Holm over 40 such tests; and
    clearly significant ones that survive it."""
    weak = spann_against([[0.012] * 4] * 3, noise=0.01, seed=2)
    strong = spann_against([[0.3] * 4] * 3, noise=0.01)
    for values, after in ((weak, "inconclusive"), (strong, "agrees")):
        tests = against(values)
        ps = [c.test.p for c in tests] * 10  # the family: these 4 among 40
        flags = st.holm(ps)[:4]
        assert st.direction(tests, +1, "higher", "lower", significant=list(flags)).word == after
    assert st.direction(against(weak), +1, "higher", "lower").word == "agrees"


@pytest.mark.parametrize(
    ("other_minus_spann", "noise", "expected"),
    [(0.0, 0.002, "agrees"), (0.5, 0.002, "disagrees"), (0.0, 0.2, "inconclusive")],
)
def test_good_enough_rows_three_ways(other_minus_spann, noise, expected):
    """SPANN's f1 not more than 10% below the other's: the margin, not significance, decides."""
    values = spann_against([[other_minus_spann] * 4] * 3, noise=noise)
    rows = cl.judge_good_enough(make_run(best_f1=values), ())
    assert [r.finding for r in rows] == [f"best f1, SPANN vs {a}" for a in ALGS[1:]]
    for a, row in enumerate(rows, start=1):
        assert row.verdict.word == expected, row.verdict
        where = []  # scipy's one-sided tests per architecture
        for t in range(4):
            d = values[a, t] - values[0, t]
            margin = 0.1 * np.mean(values[a, t])
            above = scipy.stats.ttest_1samp(d, margin, alternative="greater").pvalue < 0.025
            where.append("inside" if tost(d, -np.inf, margin) else "outside" if above else "?")
        by_scipy = (
            "disagrees" if "outside" in where else "inconclusive" if "?" in where else "agrees"
        )
        assert by_scipy == expected


def test_good_enough_rests_on_the_replayed_f1_where_the_device_is_not_batch_invariant():
    """Recorded f1 equal (agrees); replayed alone, SPANN's is half: the row disagrees."""
    values = spann_against([[0.0] * 4] * 3, noise=0.002)
    replayed = [
        {"algorithm": a, "architecture": t, "seed": s, "recorded": 0.0,
         "replayed": float(values[i, j, k] * (0.5 if a == "spann" else 1.0))}
        for i, a in enumerate(ALGS) for j, t in enumerate(ARCHS) for k, s in enumerate(SEEDS)
    ]  # fmt: skip
    assert word(cl.judge_good_enough(make_run(best_f1=values), ())[:1]) == "agrees"
    run = make_run(best_f1=values, replayed=replayed)
    rows = cl.judge_good_enough(run, ())
    assert rows[0].verdict.word == "disagrees" and rows[0].measured.startswith("replayed f1")
    same = [dict(r, replayed=float(values[ALGS.index(r["algorithm"])][0][0])) for r in replayed]
    assert make_run(best_f1=values, replayed=replayed[:0] or None).claim_f1()[1] == "recorded"
    assert make_run(best_f1=values, replayed=same).claim_f1()[1] == "replayed"


def test_a_run_not_of_the_thesis_design_is_marked():
    values = spann_against([[0.0] * 4] * 3, noise=0.002)
    short = make_run(best_f1=values, generations=15, population=20)
    rows = [r for r in cl.evaluate(short) if r.claim.key == "good_enough"]
    assert rows and all(r.scale == "small run" for r in rows)
    assert all(page.WAITS in page.verdict_text(r) for r in rows)
    assert all(r.result.verdict.word == "agrees" for r in rows)
    full = [r for r in cl.evaluate(make_run(best_f1=values)) if r.claim.key == "good_enough"]
    assert all(r.scale == "" and page.verdict_text(r) == "**agrees**" for r in full)
    partial = make_run(best_f1=values, generations=40, planned=1000, partial=True)
    assert {r.scale for r in cl.evaluate(partial) if r.claim.key == "good_enough"} == {
        "partial run"
    }


def hand_history(generations=10, population=30, num_front=5):
    """A history of G generations for the 4 algorithms: survivors, fronts, rates, best f1."""
    g = generations
    n = population
    h = {"generation": np.arange(1, g + 1)}
    h["num_survivors"] = np.full((g,) + SHAPE, 10.0)
    front = np.full((g,) + SHAPE + (n,), np.nan)
    front[..., :num_front] = np.arange(num_front)  # f2 = 0, 1, 2, ... on the front
    h["front_hidden"] = front
    h["front_distance"] = np.where(np.isnan(front), np.nan, 0.1)
    h["best_distance"] = np.broadcast_to(
        np.linspace(0.5, 1.0, g)[:, None, None, None], (g,) + SHAPE
    ).copy()
    ramp = np.linspace(0.5, 0.1, g)[:, None, None, None]
    for rate in ("delta", "eta"):
        h[f"mean_{rate}"] = np.broadcast_to(ramp, (g,) + SHAPE).copy()
        h[f"bound_{rate}"] = np.zeros((g,) + SHAPE)
    return h


def test_a_runs_metrics_come_from_its_history():
    """findings.metrics on a constructed Run: the final fronts counted by hand (weighted_sum's
    front cut to one point at 15 hidden units, an f2 it never varies), the 90% cost by hand, and
    a run that kept no history refused in one line."""
    h = hand_history(generations=4, population=10)
    h["front_hidden"][:, 3] = np.nan
    h["front_hidden"][:, 3, ..., 0] = 15.0
    h["front_distance"] = np.where(np.isnan(h["front_hidden"]), np.nan, 0.1)
    h["num_survivors"][:] = 6.0
    m = fm.run_metrics(make_run(history=h, population=10, generations=4))
    assert (m.algorithms, m.architectures, m.seeds) == (ALGS, ARCHS, SEEDS)
    np.testing.assert_array_equal(m.front_size[:3], 5.0)  # f2 = 0..4, all at f1 = 0.1
    np.testing.assert_array_equal(m.distinct_hidden[:3], 5.0)
    np.testing.assert_array_equal(m.best_hidden[:3], 0.0)  # the fewest hidden units among ties
    np.testing.assert_array_equal(m.front_size[3], 1.0)
    np.testing.assert_array_equal(m.best_hidden[3], 15.0)
    assert m.fixed_f2 == ("weighted_sum",)
    # best f1 0.5, 0.667, 0.833, 1.0: 90% first reached in generation 4, after 10 + 4 x (10 - 6)
    np.testing.assert_array_equal(m.evaluations, 26.0)
    np.testing.assert_array_equal(m.best_f1, 1.0)
    with pytest.raises(runs.FindingsError, match="kept no history"):
        fm.run_metrics(make_run())


def test_evaluations_per_controller_by_hand():
    """3 generations of population 10, survivors 3, 4, 5: 10 + 7 + 6 + 5 = 28 evaluations;
    a front with hidden counts {0, 2, 2, 5} delivers 3 controllers, whatever the algorithm."""
    h = hand_history(generations=3, population=10)
    h["num_survivors"] = np.broadcast_to(np.array([3.0, 4, 5])[:, None, None, None], (3,) + SHAPE)
    f2 = np.full(SHAPE + (10,), np.nan)
    f2[..., :4] = [0, 2, 2, 5]
    h["front_hidden"] = np.broadcast_to(f2, (3,) + f2.shape)
    np.testing.assert_array_equal(fm.evaluations_spent(h["num_survivors"], 10), 28.0)
    np.testing.assert_array_equal(fm.distinct_counts(f2), 3.0)
    rows = cl.judge_cost(make_run(history=h, population=10, generations=3), ())
    assert [r.finding for r in rows] == [
        f"evaluations per controller, SPANN vs {a}" for a in ALGS[1:]
    ]
    assert all("9.333 vs spann 9.333" in r.measured for r in rows)  # 28 / 3 for every one


def test_cost_rows_three_ways():
    """SPANN's front delivers 5, 1 or a seed-dependent number of controllers: against PDE's 3
    (and SDE's 3: the definition is the same for a single-objective algorithm)."""
    for spann_front, expected in ((5, "agrees"), (1, "disagrees"), (None, "inconclusive")):
        h = hand_history()
        f2 = np.array(h["front_hidden"])
        f2[:, 0] = np.nan
        sizes = [spann_front] * 10 if spann_front else [1, 6, 2, 5, 3, 4, 1, 6, 2, 5]
        for s, k in enumerate(sizes):
            f2[:, 0, :, s, :k] = np.arange(k)
        f2[:, 1:, :, :, 3:] = np.nan  # the others: 3 controllers
        h["front_hidden"] = f2
        rows = cl.judge_cost(make_run(history=h), ())
        assert {r.verdict.word for r in rows} == {expected}, [r.verdict for r in rows]


def test_a_strategy_that_cannot_vary_f2_gives_n_a():
    h = hand_history()
    f2 = np.array(h["front_hidden"])
    f2[:, 3] = np.nan
    f2[:, 3, ..., 0] = 15.0  # the weighted sum's fronts: one point at 15 hidden units, always
    h["front_hidden"] = f2
    run = make_run(history=h, front_f2=f2[-1])
    assert fm.run_fixed_f2(run) == ("weighted_sum",)
    for judge in (cl.judge_cost, cl.judge_controllers):
        verdicts = {r.finding.split(" vs ")[1]: r.verdict for r in judge(run, ())}
        assert verdicts["weighted_sum"].word == "n/a"
        assert "cannot vary f2" in verdicts["weighted_sum"].reason
        assert verdicts["pde"].word != "n/a"


def test_cost90_is_no_claim():
    """Evaluations to 90% of a run's own final best is evoloco's metric: listed as untested."""
    keys = {c.key for c in cl.CLAIMS}
    assert "cost" in keys and not any("90" in c.finding for c in cl.CLAIMS)
    assert any("90% of its own final best" in line for line in cl.untested(make_run()))


def test_bound_check_both_ways_and_outside_the_tally():
    h = hand_history(num_front=16)
    assert word(cl.judge_bound(make_run(history=h), ())) == "passes"
    h["front_distance"][4, 0, 2, 3, :20] = 0.1  # 20 genomes (clones) on one SPANN front
    (row,) = cl.judge_bound(make_run(history=h), ())
    assert row.verdict.word == "fails"
    assert "largest 20" in row.measured and "in 1 of 400" in row.measured
    assert "bound" not in {c.key for c in cl.CLAIMS}
    rows = cl.evaluate(make_run(history=h))
    assert not any(r.result.finding.startswith("non-dominated set") for r in rows)


@pytest.mark.parametrize("generations", [4, 10, 15, 40])
def test_a_window_under_five_generations_gives_n_a(generations):
    """The reviewer's tiny run (4 generations) and the small run (15): no verdict from the last
    10%, which is 0-1 generations; 60 generations give a window of 6."""
    h = hand_history(generations=generations)
    for judge in (cl.judge_rates, cl.judge_convergence):
        (row,) = judge(make_run(history=h, generations=generations), ())
        assert row.verdict.word == "n/a" and "fewer than 5" in row.verdict.reason
    g, short = cl.window(np.arange(1, 61))
    assert short is None and 60 - (g + 1) == 6


def test_rates_row_both_ways():
    h = hand_history(generations=60)
    run = make_run(history=h)
    assert word(cl.judge_rates(run, ())) == "agrees"
    g, _ = cl.window(h["generation"])
    # SPANN's delta stops moving over the window, SDE's eta sits at the bound in its whole
    # population
    h["mean_delta"][g:, 0] = 0.2
    h["bound_eta"][-1, 2] = 1.0
    (row,) = cl.judge_rates(make_run(history=h), ())
    assert row.verdict.text == "disagrees: both adapting in 33% (< 95%)"  # weighted_sum alone
    assert (
        "spann delta: mean 0.200 -> 0.200, whole population at the bound in 0%, adapting in 0%"
        in row.measured
    )


def test_convergence_row_three_ways():
    h = hand_history(generations=60)
    assert word(cl.judge_convergence(make_run(history=h), ())) == "disagrees"
    h["best_distance"] = np.ones_like(h["best_distance"])
    h["best_distance"][-1, 0, 0, 0] = 2.0  # 1 of 160 experiments still improving
    assert word(cl.judge_convergence(make_run(history=h), ())) == "agrees"
    partial = make_run(history=h, generations=60, planned=1000, partial=True)
    assert word(cl.judge_convergence(partial, ())) == "n/a"


def test_controllers_and_diversity_rows():
    h = hand_history()
    f2 = np.array(h["front_hidden"])
    f2[:, 2, :, :, 2:] = np.nan  # SDE: 2 distinct counts per generation, SPANN 5
    h["front_hidden"] = f2
    run = make_run(history=h, front_f2=f2[-1])
    controllers = cl.judge_controllers(run, ())
    assert [r.finding for r in controllers] == [
        f"controllers per run, SPANN vs {a}" for a in ALGS[1:]
    ]
    # D is exactly 3 (SDE) or 0 (PDE, the weighted sum: the same 5) on every seed
    assert [r.verdict.word for r in controllers] == ["inconclusive", "agrees", "inconclusive"]
    np.testing.assert_array_equal(fm.distinct_counts(f2).mean(axis=0)[2], 2.0)
    assert word(cl.judge_diversity(run, ())) == "agrees"
    # the weighted sum's front twice as diverse as SPANN's: SPANN significantly fewer
    wide = np.full(f2.shape[:-1] + (10,), np.nan)
    wide[..., :5] = f2[..., :5]
    wide[:, 3] = np.arange(10)
    run = make_run(history=dict(h, front_hidden=wide), front_f2=wide[-1])
    expected = "disagrees: significantly fewer in NNType0, NNType1, NNType2, NNType3"
    assert cl.judge_controllers(run, ())[2].verdict.text == expected
    # SDE's diversity as SPANN's, give or take one count from seed to seed: not significant
    noisy = np.array(h["front_hidden"])
    for s in range(10):
        noisy[:, 2, :, s] = np.nan
        noisy[:, 2, :, s, : 4 + s % 3] = np.arange(4 + s % 3)  # SDE: 4, 5 or 6 counts
    (row,) = cl.judge_diversity(make_run(history=dict(h, front_hidden=noisy)), ())
    assert row.verdict.text.startswith("inconclusive: SPANN more diverse not shown in NNType0")
    assert row.measured.startswith("over 10 kept generations")


def test_chapter_table_is_scipys_test():
    """Each row's interval, t, both levels and Holm's column as scipy and the closed test give
    them (two-tailed, paired), and the chance count."""
    rng = np.random.default_rng(4)
    f1 = 0.1 + rng.normal(0, 0.01, SHAPE)
    f1[0, 1] += 0.03  # SPANN NNType1: different at 0.01
    f1[2, 3] -= 0.008  # SDE NNType3: near the 0.05 line
    table = page.chapter_table(make_run(best_f1=f1))
    rows = [
        line.split(" | ") for line in table.splitlines() if line.startswith("| ") and "±" in line
    ]
    assert len(rows) == 12
    at = [(ALGS.index(c[0].strip("| ")), ARCHS.index(c[1])) for c in rows]
    ps = [scipy.stats.ttest_rel(f1[a, 0], f1[a, t]).pvalue for a, t in at]
    held = closed_holm(ps, 0.05)
    for cells, p, h in zip(rows, ps, held, strict=True):
        a, t = ALGS.index(cells[0].strip("| ")), ARCHS.index(cells[1])
        res = scipy.stats.ttest_rel(f1[a, 0], f1[a, t])  # t of D = NNType0 - architecture
        ci = scipy.stats.ttest_rel(f1[a, t], f1[a, 0]).confidence_interval()
        diff = np.mean(f1[a, t] - f1[a, 0])
        assert cells[4] == f"{diff:+.4f} [{ci.low:+.4f}, {ci.high:+.4f}]"
        assert cells[5] == (
            f"({res.statistic:.2f})" if res.statistic > 0 else f"{-res.statistic:.2f}"
        )
        assert cells[6] == ("yes" if p < 0.05 else "no")
        assert cells[7] == ("yes" if p < 0.01 else "no")
        assert cells[8] == ("yes" if h else "no")
    assert "- spann: NNType1 different at alpha 0.01" in table
    assert f"{sum(p < 0.05 for p in ps)} of 12 tests significant" in table
    assert "about 0.6 would be by chance" in table


def test_a_one_seed_run_says_why_there_is_no_test():
    one = make_run(best_f1=np.full((4, 4, 1), 0.1), seeds=(0,))
    table = page.chapter_table(one)
    assert "nan" not in table
    assert "N = 1: no paired t-test (it needs at least 2 seeds)" in table
    assert "not tested (fewer than 2 paired seeds)" in table
    two = page.chapter_table(
        make_run(best_f1=np.random.default_rng(0).random((4, 4, 2)), seeds=(0, 1))
    )
    assert "Caveat: N = 2, df = 1: significant only where |t| > 12.706" in two


def sweep_runs(gain_at_60, noise):
    rng = np.random.default_rng(3)
    out = []
    for pop in (10, 20, 30, 60):
        f1 = np.full((1, 4, 10), 0.05) + rng.normal(0, noise, (1, 4, 10))
        if pop == 60:
            f1 += gain_at_60
        out.append(make_run(best_f1=f1, population=pop, generations=15, algorithms=("spann",)))
    return out


@pytest.mark.parametrize(
    ("gain", "noise", "expected"),
    [(0.0, 0.0005, "agrees"), (0.02, 0.0005, "disagrees"), (0.0, 0.03, "inconclusive")],
)
def test_population_row_three_ways(gain, noise, expected):
    sweep = sweep_runs(gain, noise)
    (row,) = cl.judge_population(make_run(), sweep)
    assert row.verdict.word == expected
    d = sweep[3].best_f1.ravel() - sweep[2].best_f1.ravel()
    margin = 0.1 * sweep[2].best_f1.mean()
    assert (expected == "agrees") == tost(d, -np.inf, margin)
    assert "population 60 " in row.measured and "population 10 " in row.measured
    (marked,) = [r for r in cl.evaluate(make_run(), sweep) if r.claim.key == "population"]
    assert marked.scale == "small sweep: 15 generations of 500 steps"
    assert word(cl.judge_population(make_run(), ())) == "n/a"
