"""evoloco.tables on synthetic results with known answers, against brute force and scipy."""

import csv
import io

import numpy as np
import pytest
import scipy.stats

from evoloco import config as cfg
from evoloco import report, runner, tables
from evoloco.findings import metrics as fm
from evoloco.findings import statistics as st

ALGS = ("spann", "pde", "sde", "weighted_sum")
ARCHS = ("NNType0", "NNType1", "NNType2", "NNType3")
SEEDS = (0, 1, 2, 3, 4)


def metrics(best_f1=None, evaluations=None, seed=0):
    rng = np.random.default_rng(seed)
    shape = (len(ALGS), len(ARCHS), len(SEEDS))
    noise = lambda scale: rng.normal(0, scale, shape)  # noqa: E731
    return fm.RunMetrics(
        algorithms=ALGS,
        architectures=ARCHS,
        seeds=SEEDS,
        best_f1=1.0 + noise(0.1) if best_f1 is None else best_f1,
        best_hidden=rng.integers(0, 16, shape).astype(float),
        front_size=rng.integers(1, 10, shape).astype(float),
        distinct_hidden=rng.integers(1, 5, shape).astype(float),
        evaluations=1000.0 + noise(50.0) if evaluations is None else evaluations,
    )


def test_evaluations_to_fraction_brute_force():
    rng = np.random.default_rng(0)
    g, runs, n = 12, 7, 20
    best = np.maximum.accumulate(rng.random((g, runs)), axis=0)
    best[:, 3] = -np.abs(best[:, 3])  # a run that never walks forward
    survivors = rng.integers(3, 17, (g, runs))
    got = fm.evaluations_to_fraction(best, survivors, n, 0.9)
    for r in range(runs):
        if best[-1, r] <= 0:
            assert np.isnan(got[r])
            continue
        spent = n
        for k in range(g):
            spent += n - survivors[k, r]
            if best[k, r] >= 0.9 * best[-1, r]:
                break
        assert got[r] == spent


def test_front_metrics_brute_force():
    f1 = np.array([[0.3, 0.3, 0.2, 0.1, np.nan], [np.nan] * 5, [0.5, 0.4, 0.4, np.nan, 0.1]])
    f2 = np.array([[4.0, 4.0, 2.0, 0.0, np.nan], [np.nan] * 5, [9.0, 3.0, 3.0, np.nan, 1.0]])
    hidden, size, distinct = fm.front_metrics(f1, f2)
    np.testing.assert_array_equal(hidden, [4.0, np.nan, 9.0])
    np.testing.assert_array_equal(size, [4, 0, 4])  # every genome on the front, clones too
    np.testing.assert_array_equal(distinct, [3, 0, 3])


def test_paired_matches_scipy_and_marks():
    rng = np.random.default_rng(1)
    x1, x2 = rng.normal(1, 1, 10), rng.normal(1, 1, 10)
    for shift in (0.0, 0.8, 3.0, -3.0):
        test = tables.paired(x1, x2 + shift)
        ref = scipy.stats.ttest_rel(x1, x2 + shift)
        np.testing.assert_allclose(test.t, ref.statistic, rtol=1e-10)
        mark = "**" if ref.pvalue < 0.01 else "*" if ref.pvalue < 0.05 else ""
        assert test.mark == mark
        assert test.text.startswith("(") == (np.mean(x2 + shift) < np.mean(x1))
    x2_nan = x2.copy()
    x2_nan[[0, 3]] = np.nan
    assert tables.paired(x1, x2_nan).n == 8


def test_tables_layout_and_csv():
    m = metrics()
    found = {t.name: t for t in tables.comparison_tables(m)}
    assert set(found) == {"f1_architectures", "f1_algorithms", "f2", "cost_algorithms"}
    arch = found["f1_architectures"]
    assert len(arch.rows) == len(ALGS) * len(ARCHS)
    spann_t3 = next(r for r in arch.rows if r[0] == "spann" and r[1] == "NNType3")
    want = scipy.stats.ttest_rel(m.best_f1[0, 0], m.best_f1[0, 3]).statistic
    assert spann_t3[3] == (f"({abs(want):.2f})" if want > 0 else f"{abs(want):.2f}")
    assert "2.776" in arch.markdown() and "4.604" in arch.markdown()  # df = 4 critical values
    rows = list(csv.reader(io.StringIO(found["f1_algorithms"].csv())))
    assert rows[0] == ["architecture", "algorithm", "n", "mean", "sd", "t", "df", "p"]
    assert len(rows) == 1 + 16
    assert found["f2"].markdown().count("\n| ") == 1 + 16
    # without an NNType0 or a SPANN, those tables are left out
    no_base = m._replace(architectures=("NNType1", "NNType2", "NNType3", "NNType4"))
    no_spann = m._replace(algorithms=("pde", "sde", "weighted_sum", "x"))
    assert "f1_architectures" not in {t.name for t in tables.comparison_tables(no_base)}
    assert {t.name for t in tables.comparison_tables(no_spann)} == {"f1_architectures", "f2"}


def _csv_numbers(table, labels=2):
    """The CSV of a table: its header, and each row as (labels, floats); a cell that is not a
    number fails here."""
    header, *rows = list(csv.reader(io.StringIO(table.csv())))
    return header, [(tuple(r[:labels]), np.array([float(x) for x in r[labels:]])) for r in rows]


def test_csv_holds_numbers_that_scipy_reproduces():
    m = metrics(seed=3)
    best = m.best_f1.copy()
    best[2, 1, 0] = np.nan  # one sde NNType1 run without a value: 4 pairs, df 3
    m = m._replace(best_f1=best)
    found = {t.name: t for t in tables.comparison_tables(m)}
    header, rows = _csv_numbers(found["f1_architectures"])
    assert header == ["algorithm", "architecture", "n", "mean", "sd", "t", "df", "p"]
    assert [labels for labels, _ in rows] == [(a, t) for a in ALGS for t in ARCHS]
    for (alg, arch), (n, mean, sd, t, df, p) in rows:
        x1, x2 = best[ALGS.index(alg), 0], best[ALGS.index(alg), ARCHS.index(arch)]
        have = ~np.isnan(x2)
        assert n == have.sum()
        np.testing.assert_allclose([mean, sd], [x2[have].mean(), x2[have].std(ddof=1)], rtol=1e-12)
        if arch == "NNType0":
            assert np.isnan([t, df, p]).all()
            continue
        both = have & ~np.isnan(x1)
        ref = scipy.stats.ttest_rel(x1[both], x2[both])
        np.testing.assert_allclose([t, p], [ref.statistic, ref.pvalue], rtol=1e-9)
        assert df == both.sum() - 1 == ref.df
    # the cost table (SPANN against each algorithm) and the f2 table are numbers too
    header, rows = _csv_numbers(found["cost_algorithms"])
    (arch, alg), values = rows[len(ALGS) * 2 + 3]  # NNType2, weighted_sum
    assert (arch, alg) == ("NNType2", "weighted_sum")
    ref = scipy.stats.ttest_rel(m.evaluations[0, 2], m.evaluations[3, 2])
    np.testing.assert_allclose(values[3:], [ref.statistic, ref.df, ref.pvalue], rtol=1e-9)
    header, rows = _csv_numbers(found["f2"])
    assert header[2:] == [
        f"{field}_{s}" for field in ("best_hidden", "front_size", "distinct_hidden")
        for s in ("mean", "sd")
    ]  # fmt: skip
    (alg, arch), values = rows[len(ARCHS) + 1]
    assert (alg, arch) == ("pde", "NNType1")
    want = [f(getattr(m, name)[1, 1]) for name in ("best_hidden", "front_size", "distinct_hidden")
            for f in (np.mean, lambda x: np.std(x, ddof=1))]  # fmt: skip
    np.testing.assert_allclose(values, want, rtol=1e-12)


@pytest.mark.parametrize("gap", [-0.2, 0.0, 0.5])
def test_architecture_table_outcomes_and_chance_line(gap):
    """The chapter's two-tailed outcome at both levels against scipy's p-value, and the legend's
    count of significant tests beside the count expected by chance."""
    m = metrics()
    best = m.best_f1.copy()
    wobble = np.array([0.1, -0.1, 0.2, -0.2, 0.0])
    best[:, 1:] = best[:, :1] + gap + wobble
    ps = []
    for a in range(len(ALGS)):
        for t in range(1, 4):
            p = scipy.stats.ttest_rel(best[a, 0], best[a, t]).pvalue
            ps.append(p)
            test = tables.paired(best[a, 0], best[a, t])
            expected = (
                "different at alpha 0.01" if p < 0.01
                else "different at alpha 0.05, not at 0.01" if p < 0.05
                else "not significantly different"
            )  # fmt: skip
            assert st.chapter_outcome(test) == expected
    table = tables.architecture_table(m._replace(best_f1=best))
    k, m_tests = sum(p < 0.05 for p in ps), len(ps)
    line = f"{k} of {m_tests} tests of this table significant at alpha 0.05, where about"
    assert any(note.startswith(line) for note in table.notes), table.notes
    assert f"about {m_tests * 0.05:.1f} would be by chance" in " ".join(table.notes)


# ---------------------------------------------------------------- a tiny thesis_small, end to end

TINY = [
    "evolution.population=6",
    "evolution.generations=2",
    "evolution.steps=5",
    "study.seeds=[0,1]",
    "run.chunk=2",
    "run.video=false",
    "run.plots=false",
    "run.progress=false",
]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    config = cfg.load_config("thesis_small", TINY)
    assert len(config.study.algorithms) == 4 and len(config.study.architectures) == 4
    run_dir = runner.run(config, tmp_path_factory.mktemp("thesis_small") / "run")
    report.write_report(run_dir, plots=False, replay=False)  # what `evoloco report` writes
    return run_dir


def test_tiny_thesis_small_report_has_every_table(tiny_run):
    text = (tiny_run / "comparisons.md").read_text()
    names = sorted(p.stem for p in (tiny_run / "tables").glob("*.csv"))
    assert names == [
        "cost_algorithms",
        "f1_algorithms",
        "f1_architectures",
        "f2",
        "hypervolume_algorithms",
        "hypervolume_generations",
        "rates",
    ]
    for title in (
        "each architecture against NNType0",
        "best f1 (m): SPANN against each comparison algorithm",
        "f2: hidden units of the best controller",
        "evaluations to 90% of final best f1: SPANN against",
        "The claims of the sources, checked on this run",
    ):
        assert title in text, title
    # the claims' rows, one line each, against pde, sde and weighted_sum
    assert text.count("- evaluations per controller, SPANN vs ") == 3
    assert text.count("- controllers per run, SPANN vs ") == 3
    assert "- 1000 generations converge: **n/a**" in text  # 2 generations: no window
    f2 = list(csv.reader(io.StringIO((tiny_run / "tables" / "f2.csv").read_text())))
    assert len(f2) == 1 + 16


def test_collapse_generation_by_hand():
    # (G = 5, 4 runs): collapses at 3 and stays; never; collapses at 2 and recovers; unrecorded
    share = np.array(
        [
            [0.5, 0.0, 0.9, np.nan],
            [0.9, 0.0, 1.0, np.nan],
            [1.0, 0.95, 0.5, np.nan],
            [1.0, 0.0, 0.0, np.nan],
            [1.0, 0.0, 0.0, np.nan],
        ]
    )
    got = fm.collapse_generation(share, np.arange(1, 6))
    np.testing.assert_array_equal(got, [3.0, 0.0, 2.0, np.nan])


def test_rates_table_names_the_collapsed_seeds():
    shape = (len(ALGS), len(ARCHS), len(SEEDS))
    delta, eta = np.zeros(shape), np.zeros(shape)
    delta[0, 1, 2], eta[0, 1, 2], eta[0, 1, 4] = 7, 5, 12  # spann NNType1: seeds 2 and 4
    delta[3] = eta[3] = np.nan  # an algorithm without self-adapted rates: no rows
    m = metrics()._replace(delta_collapse=delta, eta_collapse=eta)
    found = {t.name: t for t in tables.comparison_tables(m)}
    rows = {(r[0], r[1]): r[2:] for r in found["rates"].rows}
    assert rows["spann", "NNType1"] == (
        "1 of 5 (seed 2 at 7)",
        "2 of 5 (seed 2 at 5, seed 4 at 12)",
    )
    assert rows["spann", "NNType0"] == ("0 of 5", "0 of 5")
    assert len(rows) == 3 * len(ARCHS) and ("weighted_sum", "NNType0") not in rows
    # runs made before the rates were recorded have no such table
    assert "rates" not in {t.name for t in tables.comparison_tables(metrics())}
