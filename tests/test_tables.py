"""evoloco.tables on synthetic results with known answers, against brute force and scipy."""

import csv
import io

import numpy as np
import pytest
import scipy.stats

from evoloco import config as cfg
from evoloco import report, runner, tables

ALGS = ("spann", "pde", "sde", "weighted_sum")
ARCHS = ("NNType0", "NNType1", "NNType2", "NNType3")
SEEDS = (0, 1, 2, 3, 4)


def metrics(best_f1=None, evaluations=None, seed=0):
    rng = np.random.default_rng(seed)
    shape = (len(ALGS), len(ARCHS), len(SEEDS))
    noise = lambda scale: rng.normal(0, scale, shape)  # noqa: E731
    return tables.RunMetrics(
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
    got = tables.evaluations_to_fraction(best, survivors, n, 0.9)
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
    hidden, size, distinct = tables.front_metrics(f1, f2)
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
    assert rows[0] == list(found["f1_algorithms"].columns) and len(rows) == 1 + 16
    assert found["f2"].markdown().count("\n| ") == 1 + 16
    # without an NNType0 or a SPANN, those tables are left out
    no_base = m._replace(architectures=("NNType1", "NNType2", "NNType3", "NNType4"))
    no_spann = m._replace(algorithms=("pde", "sde", "weighted_sum", "x"))
    assert "f1_architectures" not in {t.name for t in tables.comparison_tables(no_base)}
    assert {t.name for t in tables.comparison_tables(no_spann)} == {"f1_architectures", "f2"}


@pytest.mark.parametrize("gap", [-0.2, 0.0, 0.5])
def test_nntype0_competitive_both_ways(gap):
    # Every other architecture = NNType0 + gap + zero-mean differences over the seeds.
    m = metrics()
    best = m.best_f1.copy()
    wobble = np.array([0.1, -0.1, 0.2, -0.2, 0.0])
    best[:, 1:] = best[:, :1] + gap + wobble
    text = tables.known_results(m._replace(best_f1=best))
    lines = [line for line in text.splitlines() if "NNType0 competitive" in line]
    assert len(lines) == len(ALGS)
    for line in lines:
        if gap > 0:
            assert "does not hold: NNType1, NNType2, NNType3 walked" in line
        else:
            assert "holds: no architecture" in line
        assert line.count("t = ") == 3
        if gap:
            assert ("t = (" in line) == (gap < 0)


@pytest.mark.parametrize("spann_cost", [600.0, 1000.0, 1400.0])
def test_spann_cheaper_both_ways(spann_cost):
    m = metrics()
    cost = m.evaluations.copy()
    cost[0] += spann_cost - 1000.0
    sentences = tables.spann_cheaper(m._replace(evaluations=cost))
    assert len(sentences) == 2 * len(ARCHS)  # weighted_sum and sde, every architecture
    for s in sentences:
        if spann_cost < 1000:
            assert " holds (" in s
        elif spann_cost > 1000:
            assert "does not hold" in s
        else:
            assert "not shown" in s or " holds (" in s or "does not hold" in s
        t = float(s.split("t = ")[1].split(",")[0].split("*")[0].strip("()"))
        assert t > 0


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
    assert names == ["cost_algorithms", "f1_algorithms", "f1_architectures", "f2"]
    for title in (
        "each architecture against NNType0",
        "best f1 (m): SPANN against each comparison algorithm",
        "f2: hidden units of the best controller",
        "evaluations to 90% of final best f1: SPANN against",
        "Known results, checked on this run",
    ):
        assert title in text, title
    assert text.count("NNType0 competitive") == 4
    assert text.count("SPANN cheaper than") == 8
    f2 = list(csv.reader(io.StringIO((tiny_run / "tables" / "f2.csv").read_text())))
    assert len(f2) == 1 + 16
