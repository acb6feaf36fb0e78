"""benchmarks.reproduction's verdicts against hand computations with scipy.stats.ttest_rel."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from benchmarks import reproduction as rp
from evoloco import rundir

ALGS = ("spann", "pde", "sde", "weighted_sum")
ARCHS = ("NNType0", "NNType1", "NNType2", "NNType3")
SEEDS = tuple(range(10))


def synthetic_run(values, tables=None, path="synthetic"):
    return rp.Run(
        path=path,
        algorithms=ALGS,
        architectures=ARCHS,
        seeds=SEEDS,
        population=30,
        generations=150,
        steps=500,
        num_hidden=15,
        device="cpu x1",
        commit="0",
        values=values,
        tables=tables or {},
        files=dict.fromkeys(values, "synthetic.npz"),
    )


def farther(base, other):
    """The hand verdict on 'no architecture significantly farther than NNType0'."""
    t, p = scipy.stats.ttest_rel(base, other)  # t of D = base - other
    return p < 0.05 and np.mean(other) > np.mean(base), float(t)


@pytest.mark.parametrize("seed", range(4))
def test_architecture_verdicts_match_scipy(seed):
    rng = np.random.default_rng(seed)
    f1 = rng.normal(0.1, 0.03, (4, 4, 10))
    f1[1, 3] += 0.04  # PDE's NNType3 farther by about 1.3 sd: significant in most draws
    f1[3, 2] -= 0.04  # weighted_sum's NNType2 shorter: never "farther"
    rows = rp.architecture_rows([synthetic_run({"best_f1": f1})])
    assert [r.finding.rsplit(", ", 1)[1] for r in rows] == list(ALGS)
    for a, row in enumerate(rows):
        found = []
        for t_index in range(1, 4):
            is_farther, t = farther(f1[a, 0], f1[a, t_index])
            assert f"(t = {t:+.2f}" in row.measured
            if is_farther:
                found.append(ARCHS[t_index])
        expected = f"disagrees: {', '.join(found)} farther" if found else "agrees"
        assert row.verdict == expected


def test_both_verdicts_occur():
    f1 = np.tile(np.linspace(0.05, 0.15, 10), (4, 4, 1))
    f1 += np.random.default_rng(0).normal(0, 0.002, f1.shape)
    f1[0, 2] += 0.02  # SPANN NNType2: 0.02 farther with tiny noise
    verdicts = [r.verdict for r in rp.architecture_rows([synthetic_run({"best_f1": f1})])]
    assert verdicts == ["disagrees: NNType2 farther", "agrees", "agrees", "agrees"]


def numeric_csv_rows(values, base):
    """The rows of a numeric tables/*.csv (SPANN against each algorithm per architecture),
    computed here with scipy, as reproduction._csv_tables returns them."""
    rows = []
    for t_index, arch in enumerate(ARCHS):
        for a, alg in enumerate(ALGS):
            x1, x2 = values[ALGS.index(base), t_index], values[a, t_index]
            t = np.nan if alg == base else float(scipy.stats.ttest_rel(x1, x2).statistic)
            rows.append({"group": arch, "member": alg, "n": 10, "mean": float(np.mean(x2)), "t": t})
    return rows


@pytest.mark.parametrize("seed", range(3))
def test_cost_verdict_from_csv_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    cost = rng.normal(1000, 100, (4, 4, 10))
    cost[0] -= 120  # SPANN cheaper, by about 1 sd: significant in some architectures only
    cost[0, :, :] -= np.array([300, 0, 300, 300])[:, None] * (seed == 0)
    run = synthetic_run({}, {"cost_algorithms": numeric_csv_rows(cost, "spann")})
    rows = rp.cost_rows([run])
    assert [r.finding for r in rows] == [f"evaluations, SPANN vs {a}" for a in ALGS[1:]]
    for a, row in zip(range(1, 4), rows, strict=True):
        misses = []
        for t_index, arch in enumerate(ARCHS):
            t, p = scipy.stats.ttest_rel(cost[0, t_index], cost[a, t_index])
            if not (p < 0.05 and t < 0):
                misses.append(f"{arch} ({'opposite, significant' if p < 0.05 else 'n.s.'})")
        expected = f"disagrees: not significantly cheaper in {', '.join(misses)}"
        assert row.verdict == (expected if misses else "agrees")


def test_text_csv_rows_read_as_numbers(tmp_path):
    (tmp_path / "f1_algorithms.csv").write_text(
        "architecture,algorithm,best f1 (m) (mean ± sd),t vs spann,sig.\n"
        "NNType0,spann,0.0330 ± 0.0023,—,\n"
        "NNType0,pde,0.0312 ± 0.0023,(1.88),\n"
        "NNType0,sde,0.0341 ± 0.0041,0.34,\n"
    )
    rows = rp._csv_tables(tmp_path, 4)["f1_algorithms"]
    assert [(r["member"], r["mean"], r["n"]) for r in rows][1] == ("pde", 0.0312, 4)
    assert np.isnan(rows[0]["t"]) and rows[1]["t"] == 1.88 and rows[2]["t"] == -0.34


def test_load_run_from_best_genomes_and_fronts(tmp_path):
    """A run directory without history: best f1 and rates from best_genomes.npz, the fronts'
    distinct points from fronts.json, and the verdicts on them by hand."""
    (tmp_path / rundir.CONFIG).write_text(
        "evolution: {population: 6, generations: 3, steps: 10, num_hidden: 1}\n"
        "study: {seeds: [0, 1], architectures: [NNType0, NNType1], algorithms: [spann, sde]}\n"
    )
    (tmp_path / rundir.VERSIONS).write_text(json.dumps({"device": {"kind": "cpu", "count": 1}}))
    delta = np.array([[[0.5, 0.0], [0.2, 0.3]], [[0.0, 0.0], [0.4, 0.5]]])
    eta = np.array([[[0.5, 0.5], [0.2, 1e-4]], [[0.1, 0.2], [0.4, 0.5]]])
    rundir.write_npz(
        tmp_path / rundir.BEST_GENOMES,
        distance=np.arange(8.0).reshape(2, 2, 2),
        delta=delta,
        eta=eta,
        axis_algorithms=np.array(["spann", "sde"]),
        axis_architectures=np.array(["NNType0", "NNType1"]),
        axis_seeds=np.array([0, 1]),
    )
    fronts = []
    for alg, arch, seed in np.ndindex(2, 2, 2):
        points = [{"hidden": float(h), "distance": 0.1 * (h + 1)} for h in range(alg + seed + 1)]
        fronts.append(
            {
                "algorithm": ["spann", "sde"][alg],
                "architecture": ["NNType0", "NNType1"][arch],
                "seed": seed,
                "generation": 3,
                "front": points,
            }
        )
    (tmp_path / rundir.FRONTS).write_text(json.dumps(fronts))
    run = rp.load_run(tmp_path)
    assert run.generations == 3 and run.device == "cpu x1"
    np.testing.assert_array_equal(run.values["best_f1"], np.arange(8.0).reshape(2, 2, 2))
    expected_distinct = np.array([[[1, 2], [1, 2]], [[2, 3], [2, 3]]])
    np.testing.assert_array_equal(run.values["distinct_hidden"], expected_distinct)
    np.testing.assert_array_equal(run.values["best_hidden"], expected_distinct - 1)
    # both rates above 1e-3: spann 3 of 4 (seed 1 NNType0 delta 0), sde 2 of 4
    assert rp.rates_alive(run) == pytest.approx(4 / 8)
    bound = [r for r in rp.front_rows([run]) if r.finding == "front size <= H + 1"][0]
    assert bound.verdict == "disagrees: 2 fronts"  # sde seed 1: 3 distinct points, H + 1 = 2


def test_history_json_gives_what_history_npz_gives(tmp_path):
    """docs/quick_run (a finished run) read whole, and again without history.npz: best f1 from
    best_genomes.npz, fronts from fronts.json, evaluations and rates from history.json."""
    quick = Path(__file__).resolve().parent.parent / "docs" / "quick_run"
    whole = rp.load_run(quick)
    copy = tmp_path / "quick_run"
    shutil.copytree(quick, copy, ignore=shutil.ignore_patterns(rundir.HISTORY, "tables"))
    part = rp.load_run(copy)
    assert part.generations == whole.generations and "front_distance" not in part.history
    for name in ("best_f1", "best_hidden", "distinct_hidden", "evaluations", "delta", "eta"):
        np.testing.assert_allclose(part.values[name], whole.values[name], rtol=1e-6)
