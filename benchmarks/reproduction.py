"""The findings of thesis chapter 3 and the related papers set beside a run's numbers (issue 21).

    python -m benchmarks.reproduction RUN_DIR [RUN_DIR ...] [--replay-c JSON ...] [--out FILE]

Each RUN_DIR is a run directory (or a committed report of one). Per-seed values come from what it
holds, read through evoloco.rundir and evoloco.tables: history.npz (a finished run: every metric
of tables.run_metrics and the self-adapted rates over the generations), else best_genomes.npz
(best f1 and the best genomes' rates), fronts.json (the final fronts' distinct points) and
history.json (the per-generation fields without the fronts); where a directory has only its
report, its tables/*.csv (numeric: n, mean, sd, t, df, p; or the older text form). Every finding is
answered by the first RUN_DIR, in the order given, that holds its data, and its row names that
directory and file. Each verdict ("agrees", "disagrees", "not testable") is computed from the
paired t-tests of equation 3.3 (tables.paired, the run's own seeds, two-tailed alpha 0.05) or
from the counts stated in its row. `--replay-c` takes benchmarks/replay_c.py results: the
share of best genomes that replay within 10% in C, the worst cases, and the f1 findings again
on the C values. With `--out FILE`, a FILE holding the BEGIN and END markers gets the text
between them replaced; any other FILE is written whole.
"""

import argparse
import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import scipy.stats

from evoloco import report, rundir, stats, tables

BEGIN = "<!-- reproduction.py: begin -->"
END = "<!-- reproduction.py: end -->"
ALPHA = 0.05
BASE_ARCH, MAIN = tables.BASELINE_ARCH, tables.MAIN_ALGORITHM
SELF_ADAPTIVE = ("spann", "sde", "weighted_sum")  # PDE's rates are fixed (SPEC section 4)
LIVE_RATE = 1e-3  # a rate above this is alive (issue 23)
LIVE_SHARE = 0.95  # issue 23's criterion: rates alive in more than 95% of experiments
SINGLE_SOLUTION = ("weighted_sum", "sde")  # the algorithms that optimise one scalar
REPLAY_TOLERANCE = 0.1

THESIS = "thesis ch. 3"
EC2004 = "Teo & Abbass 2004 (Evol. Comput. 12(3):355-394), abstract (PMID 15355605)"


class Run(NamedTuple):
    """What one directory holds. values: metric -> (A, T, S) per seed; tables: CSV name ->
    numeric rows; files: metric or table -> the file it came from."""

    path: Path
    algorithms: tuple[str, ...]
    architectures: tuple[str, ...]
    seeds: tuple[int, ...]
    population: int
    generations: int
    steps: int
    num_hidden: int
    device: str
    commit: str
    values: dict[str, np.ndarray]
    tables: dict[str, list[dict]]
    files: dict[str, str]
    history: dict[str, np.ndarray] | None = None


class Compared(NamedTuple):
    """One paired test, D = base - other over `n` seeds (equation 3.3)."""

    group: str
    base: str
    other: str
    n: int
    mean_base: float
    mean_other: float
    t: float

    @property
    def p(self) -> float:
        return float(2 * scipy.stats.t.sf(abs(self.t), self.n - 1)) if self.n > 1 else math.nan

    @property
    def significant(self) -> bool:
        return self.n > 1 and abs(self.t) > stats.critical_value(self.n, ALPHA)

    def text(self, digits: int = 3) -> str:
        mark = "*" if self.significant else ""
        return (
            f"{self.other} {self.mean_other:.{digits}g} vs {self.base} {self.mean_base:.{digits}g}"
            f" (t = {self.t:+.2f}{mark}, df {self.n - 1}, p = {self.p:.3f})"
        )


class Row(NamedTuple):
    finding: str
    claim: str
    measured: str
    verdict: str


# ----------------------------------------------------------------------------- loading


def _fronts(records: list[dict], algs, archs, seeds) -> tuple[np.ndarray, np.ndarray]:
    """fronts.json's records as (A, T, S, K) f1 and f2 of the distinct front points, NaN-padded."""
    k = max(len(r["front"]) for r in records)
    f1 = np.full((len(algs), len(archs), len(seeds), k), np.nan)
    f2 = f1.copy()
    for r in records:
        i = (algs.index(r["algorithm"]), archs.index(r["architecture"]), seeds.index(r["seed"]))
        for j, point in enumerate(r["front"]):
            f1[i + (j,)], f2[i + (j,)] = point["distance"], point["hidden"]
    return f1, f2


def _text_row(row: dict, n: int) -> dict:
    """A row of the older text CSV (group, member, "mean ± sd", bracketed |t|, marks) in the
    numeric form: a bracketed |t| is t > 0 (D = X1 - X2), the baseline's "—" no test."""
    group, member, cell, t_text = list(row.values())[:4]
    t = math.nan if t_text in ("—", "-", "") else float(t_text.strip("()"))
    t = t if t_text.startswith("(") else -t
    return {"group": group, "member": member, "n": n, "mean": float(cell.split("±")[0]), "t": t}


def _csv_tables(folder: Path, n: int) -> dict[str, list[dict]]:
    """tables/*.csv with a t column, as rows {group, member, n, mean, t}; n (the number of
    seeds) is used only for the older text form, which does not give it."""
    out = {}
    for path in sorted(folder.glob("*.csv")):
        with path.open() as f:
            rows = list(csv.DictReader(f))
        if not rows:
            continue
        keys = list(rows[0])
        if "t" in keys:  # the numeric form: labels, n, mean, sd, t, df, p
            out[path.stem] = [
                {
                    "group": r[keys[0]],
                    "member": r[keys[1]],
                    "n": int(float(r["n"])),
                    "mean": float(r["mean"]),
                    "t": float(r["t"]),
                }
                for r in rows
            ]
        elif any(k.startswith("t vs") for k in keys):
            out[path.stem] = [_text_row(r, n) for r in rows]
    return out


def load_run(path: str | Path) -> Run:
    """Everything `path` holds that a finding can use (see the module docstring)."""
    path = Path(path)
    config = rundir.load_run_config(path)
    versions = json.loads((path / rundir.VERSIONS).read_text())
    device = versions.get("device", {})
    values, files, history = {}, {}, None
    algs, archs, seeds = config.study.algorithms, config.study.architectures, config.study.seeds
    generations = config.evolution.generations
    if rundir.is_finished(path):
        res = rundir.load_results(path, config)
        algs, archs, seeds, history = res.algorithms, res.architectures, res.seeds, res.history
        generations = int(history["generation"][-1])
        m = tables.run_metrics(history, algs, archs, seeds, config.evolution.population)
        for name in ("best_f1", "best_hidden", "front_size", "distinct_hidden", "evaluations"):
            values[name] = getattr(m, name)
        values["delta"], values["eta"] = history["mean_delta"][-1], history["mean_eta"][-1]
        values["front_f1"], values["front_f2"] = (
            history["front_distance"][-1],
            history["front_hidden"][-1],
        )
        files = dict.fromkeys(values, path / rundir.HISTORY)
    else:
        if (path / rundir.BEST_GENOMES).is_file():
            best = rundir.read_npz(path / rundir.BEST_GENOMES)
            algs = [str(a) for a in best["axis_algorithms"]]
            archs = [str(a) for a in best["axis_architectures"]]
            seeds = [int(s) for s in best["axis_seeds"]]
            for name, key in (("best_f1", "distance"), ("delta", "delta"), ("eta", "eta")):
                values[name] = best[key].astype(np.float64)
                files[name] = path / rundir.BEST_GENOMES
        if (path / rundir.FRONTS).is_file():
            records = json.loads((path / rundir.FRONTS).read_text())
            generations = int(records[0]["generation"])
            f1, f2 = _fronts(records, list(algs), list(archs), list(seeds))
            best_hidden, _, distinct = tables.front_metrics(f1, f2)
            new = {"best_hidden": best_hidden, "distinct_hidden": distinct}
            new.update(front_f1=f1, front_f2=f2)
            values.update(new)
            files.update(dict.fromkeys(new, path / rundir.FRONTS))
        if (path / rundir.HISTORY_JSON).is_file():  # history.npz's per-experiment fields
            data = json.loads((path / rundir.HISTORY_JSON).read_text())
            history = {
                k: np.array(v, dtype=np.float64)
                for k, v in data.items()
                if k not in ("axes", "layout")
            }
            generations = int(history["generation"][-1])
            values["evaluations"] = tables.evaluations_to_fraction(
                history["best_distance"],
                history["num_survivors"],
                config.evolution.population,
                tables.COST_FRACTION,
            )
            values["delta"], values["eta"] = history["mean_delta"][-1], history["mean_eta"][-1]
            files.update(dict.fromkeys(("evaluations", "delta", "eta"), path / rundir.HISTORY_JSON))
    found = _csv_tables(path / "tables", len(seeds))
    files.update({name: path / "tables" / f"{name}.csv" for name in found})
    return Run(
        path=path,
        algorithms=tuple(algs),
        architectures=tuple(archs),
        seeds=tuple(int(s) for s in seeds),
        population=config.evolution.population,
        generations=generations,
        steps=config.evolution.steps,
        num_hidden=config.evolution.num_hidden,
        device=f"{device.get('kind', '?')} x{device.get('count', '?')}",
        commit=str(versions.get("evoloco_commit") or "?")[:12],
        values=values,
        tables=found,
        files=files,
        history=history,
    )


class Replay(NamedTuple):
    """Best genomes simulated again: rows {algorithm, architecture, seed, recorded, replayed}."""

    how: str
    path: Path
    rows: list[dict]


def replays(runs: Sequence[Run], replay_c: Sequence[Path]) -> list[tuple[Run | None, Replay]]:
    """Each run's replayed.json (every best genome alone, on the run's device, by `evoloco
    report`) and each benchmarks/replay_c.py result (plain MuJoCo in C, float64, on the CPU)."""
    out = []
    for run in runs:
        path = run.path / report.REPLAYED
        if path.is_file():
            how = f"alone, by `evoloco report`, on the run's device ({run.device})"
            out.append((run, Replay(how, path, json.loads(path.read_text()))))
    for path in replay_c:
        data = json.loads(Path(path).read_text())
        run = next((r for r in runs if r.path == Path(data["run"])), None)
        rows = [dict(r, recorded=r["recorded_f1"], replayed=r["c_f1"]) for r in data["rows"]]
        how = f"in plain MuJoCo (C, float64), `{data['command']}`, {data['device']}"
        out.append((run, Replay(how, Path(path), rows)))
    return out


def with_replayed_f1(run: Run, replay: Replay) -> Run:
    """`run` with best_f1 replaced by the replayed f1."""
    f1 = np.full((len(run.algorithms), len(run.architectures), len(run.seeds)), np.nan)
    for r in replay.rows:
        i = run.algorithms.index(r["algorithm"]), run.architectures.index(r["architecture"])
        f1[i + (run.seeds.index(r["seed"]),)] = r["replayed"]
    return run._replace(values={"best_f1": f1}, tables={}, files={"best_f1": replay.path})


# ----------------------------------------------------------------------------- comparisons

CSV_OF = {
    ("best_f1", "architecture"): "f1_architectures",
    ("best_f1", "algorithm"): "f1_algorithms",
}
CSV_OF[("evaluations", "algorithm")] = "cost_algorithms"


def has(run: Run, metric: str, axis: str | None = None) -> bool:
    return metric in run.values or CSV_OF.get((metric, axis)) in run.tables


def compare(run: Run, metric: str, axis: str, base: str) -> list[Compared]:
    """Every member of `axis` ("architecture" or "algorithm") against `base` within each group
    of the other axis, on `metric`: from per-seed values, else from the run's numeric CSV."""
    if metric in run.values:
        values = run.values[metric]
        groups, members = run.algorithms, run.architectures
        if axis == "algorithm":
            values, groups, members = np.swapaxes(values, 0, 1), run.architectures, run.algorithms
        if base not in members:
            return []
        b = members.index(base)
        out = []
        for g, group in enumerate(groups):
            for i, member in enumerate(members):
                if i == b:
                    continue
                x1, x2 = values[g, b], values[g, i]
                both = ~np.isnan(x1) & ~np.isnan(x2)
                test = tables.paired(x1, x2)
                m1, m2 = (float(np.mean(x[both])) if both.any() else math.nan for x in (x1, x2))
                out.append(Compared(group, base, member, test.n, m1, m2, test.t))
        return out
    rows = run.tables.get(CSV_OF.get((metric, axis)), [])
    means = {(r["group"], r["member"]): r["mean"] for r in rows}
    return [
        Compared(
            r["group"], base, r["member"], r["n"], means[(r["group"], base)], r["mean"], r["t"]
        )
        for r in rows
        if r["member"] != base
    ]


def source(run: Run, *keys: str) -> str:
    return ", ".join(f"`{f}`" for f in sorted({run.files[k] for k in keys if k in run.files}))


def _first(runs: Sequence[Run], metric: str, axis: str | None = None) -> Run | None:
    return next((r for r in runs if has(r, metric, axis)), None)


# ----------------------------------------------------------------------------- the findings


def every_architecture(tests: Sequence[Compared], lower: bool, what: str) -> str:
    """The verdict on "SPANN's value significantly lower (or higher) than the other's in every
    group": "agrees", or "disagrees" naming the groups where it is not, with why."""
    if not tests:
        return "not testable"
    misses = []
    for c in tests:
        right = c.t < 0 if lower else c.t > 0  # D = SPANN - other
        if not (c.significant and right):
            misses.append(f"{c.group} ({'opposite, significant' if c.significant else 'n.s.'})")
    return f"disagrees: not significantly {what} in {', '.join(misses)}" if misses else "agrees"


def architecture_rows(runs: Sequence[Run]) -> list[Row]:
    """Chapter 3.5.1's test, per algorithm: does any architecture walk significantly farther?"""
    claim = (
        f"{THESIS} §3.5.1 (pp. 52-53) sets the test, not its outcome: every architecture against "
        "NNType0 on f1, 'to test whether more complex types of ANN architectures with additional "
        "connections provided significantly different locomotion capabilities'. Tested: "
        "evoloco's reading (`tables.known_results`), NNType0 competitive: no architecture "
        "significantly farther. Chapter 3 states no such result."
    )
    run = _first(runs, "best_f1", "architecture")
    if run is None:
        return [Row("architectures vs NNType0 on f1", claim, "no data", "not testable")]
    out = []
    for alg in run.algorithms:
        tests = [c for c in compare(run, "best_f1", "architecture", BASE_ARCH) if c.group == alg]
        farther = [c.other for c in tests if c.significant and c.t < 0]
        verdict = f"disagrees: {', '.join(farther)} farther" if farther else "agrees"
        measured = "; ".join(c.text() for c in tests) + f" [{source(run, 'best_f1')}]"
        out.append(Row(f"architectures vs NNType0 on f1, {alg}", claim, measured, verdict))
    return out


def spann_f1_rows(runs: Sequence[Run]) -> list[Row]:
    """SPANN against each comparison algorithm on f1, over the architectures."""
    claim = (
        f"{EC2004}: SPANN's controllers are good enough at a lower cost; it states no f1 test. "
        f"{THESIS}: none. Tested: SPANN's best f1 not significantly below the other's in any "
        "architecture."
    )
    run = _first(runs, "best_f1", "algorithm")
    if run is None:
        return [Row("SPANN vs the others on f1", claim, "no data", "not testable")]
    out = []
    tests = compare(run, "best_f1", "algorithm", MAIN)
    for other in [a for a in run.algorithms if a != MAIN]:
        mine = [c for c in tests if c.other == other]
        below = [c.group for c in mine if c.significant and c.t < 0]
        above = [c.group for c in mine if c.significant and c.t > 0]
        verdict = f"disagrees: SPANN lower in {', '.join(below)}" if below else "agrees"
        if above:
            verdict += f" (SPANN significantly farther in {', '.join(above)})"
        measured = "; ".join(f"{c.group}: {c.text()}" for c in mine)
        out.append(
            Row(f"SPANN vs {other} on f1", claim, f"{measured} [{source(run, 'best_f1')}]", verdict)
        )
    return out


def cost_rows(runs: Sequence[Run]) -> list[Row]:
    """SPANN against each comparison algorithm on evaluations to 90% of its final best f1."""
    claim = (
        f"{EC2004}: SPANN needs significantly less computational cost than the self-adaptive "
        "weighted sum, the self-adaptive single-objective EA (SDE) and the hand-tuned Pareto DE "
        "(PDE). Cost here is evoloco's measure (`tables.evaluations_to_fraction`: evaluations "
        "until 90% of the run's own final best f1), not necessarily the paper's."
    )
    run = _first(runs, "evaluations", "algorithm")
    if run is None:
        return [Row("evaluations to reach the front", claim, "no data", "not testable")]
    out = []
    tests = compare(run, "evaluations", "algorithm", MAIN)
    for other in sorted({c.other for c in tests}, key=run.algorithms.index):
        mine = [c for c in tests if c.other == other]
        verdict = every_architecture(mine, lower=True, what="cheaper")
        measured = "; ".join(f"{c.group}: {c.text(4)}" for c in mine)
        key = "evaluations" if "evaluations" in run.values else "cost_algorithms"
        out.append(
            Row(
                f"evaluations, SPANN vs {other}", claim, f"{measured} [{source(run, key)}]", verdict
            )
        )
    return out


def front_rows(runs: Sequence[Run]) -> list[Row]:
    """The bound of section 3.5 on a front's points, SPANN's several controllers per run, the
    elite's room for children and the hidden units on the fronts."""
    out = []
    claim = (
        f"{THESIS} §3.5 (p. 51): minimising the hidden units 'imposes an upper bound on the "
        "possible number of non-dominated solutions'; 'this upper bound is simply the maximum "
        "number of hidden units allowed + 1'."
    )
    run = _first(runs, "distinct_hidden")
    if run is None:
        out.append(Row("front size <= H + 1", claim, "no data", "not testable"))
    else:
        d = run.values["distinct_hidden"]
        a, t, s = np.unravel_index(np.argmax(d), d.shape)
        bound = run.num_hidden + 1
        per_alg = ", ".join(f"{alg} {np.mean(d[i]):.2f}" for i, alg in enumerate(run.algorithms))
        measured = (
            f"distinct (f1, f2) points on a final front: largest {d.max():.0f} "
            f"({run.algorithms[a]} {run.architectures[t]} seed {run.seeds[s]}), bound {bound}; "
            f"mean per algorithm {per_alg} [{source(run, 'distinct_hidden')}]"
        )
        verdict = "agrees" if d.max() <= bound else f"disagrees: {int((d > bound).sum())} fronts"
        out.append(Row("front size <= H + 1", claim, measured, verdict))

    claim = (
        f"{EC2004}: SPANN's contribution is controllers of different locomotion capabilities in "
        "a single run. Tested against the single-objective algorithms: more distinct controllers "
        "on SPANN's final front, significantly, in every architecture."
    )
    if run is not None:
        tests = compare(run, "distinct_hidden", "algorithm", MAIN)
        for other in [a for a in SINGLE_SOLUTION if a in run.algorithms]:
            mine = [c for c in tests if c.other == other]
            verdict = every_architecture(mine, lower=False, what="more")
            measured = "; ".join(f"{c.group}: {c.text()}" for c in mine)
            measured += f" [{source(run, 'distinct_hidden')}]"
            out.append(Row(f"controllers per run, SPANN vs {other}", claim, measured, verdict))

    claim = (
        f"{THESIS} §3.5 (p. 51): the elitist approach keeps only the non-dominated set, so it "
        "needs no method 'for reducing the number of Pareto solutions when they exceed a certain "
        "threshold'. Tested: the non-dominated set (genomes, clones included) never fills the "
        "population, so every generation has room for children without thinning."
    )
    run_h = next((r for r in runs if r.history is not None and "front_distance" in r.history), None)
    if run_h is None:
        measured = "needs history.npz (genomes on the front every generation); none given"
        out.append(Row("elite leaves room for children", claim, measured, "not testable"))
    else:
        size = np.isfinite(run_h.history["front_distance"]).sum(axis=-1)  # (G, A, T, S)
        full = size >= run_h.population
        measured = (
            f"largest non-dominated set {size.max()} of population {run_h.population}; full in "
            f"{int(full.sum())} of {full.size} (generation, experiment) pairs "
            f"[{source(run_h, 'front_size')}]"
        )
        verdict = "agrees" if not full.any() else "disagrees: the set filled the population"
        out.append(Row("elite leaves room for children", claim, measured, verdict))

    claim = (
        "Thesis abstract (EMOO repository copy), result (2): pure reactive controllers that need "
        "no hidden layer; the copy at hand breaks off there, and chapter 3 states no result."
    )
    run = _first(runs, "front_f2")
    if run is None:
        out.append(Row("hidden units", claim, "no data", "not testable"))
    else:
        f1, f2 = run.values["front_f1"], run.values["front_f2"]
        zero = np.any(f2 == 0, axis=-1)  # (A, T, S): the front holds a 0-hidden controller
        best_f1 = np.where(np.isnan(f1), -np.inf, f1).max(axis=-1)
        zero_f1 = np.where(f2 == 0, f1, -np.inf).max(axis=-1)  # its f1, -inf where none
        ratio = zero_f1[zero] / best_f1[zero]
        archs = "/".join(a.removeprefix("NNType") for a in run.architectures)
        shares = ", ".join(
            f"{alg} "
            + "/".join(f"{100 * zero[i, j].mean():.0f}" for j in range(zero.shape[1]))
            + "%"
            for i, alg in enumerate(run.algorithms)
        )
        by_arch = ", ".join(
            f"{arch} {np.median(zero_f1[:, j][zero[:, j]]):.3f} m"
            for j, arch in enumerate(run.architectures)
            if zero[:, j].any()
        )
        hidden = ", ".join(
            f"{alg} {np.nanmean(run.values['best_hidden'][i]):.1f}"
            for i, alg in enumerate(run.algorithms)
        )
        measured = (
            f"final fronts holding a controller with 0 hidden units (NNType{archs}): {shares}; "
            f"its f1, median over those fronts: {by_arch} ({np.median(ratio):.2f} of the front's "
            f"best f1); hidden units of the "
            f"best-f1 controller, mean: {hidden} [{source(run, 'front_f2')}]"
        )
        out.append(Row("hidden units", claim, measured, "not testable"))
    return out


def rate_rows(runs: Sequence[Run]) -> list[Row]:
    """Self-adaptation of the crossover and mutation rates."""
    out = []
    claim = (
        f"{THESIS} §3.4 (Table 3.3): delta and eta are carried in the genome, 'allowing for the "
        "self-adaptation of crossover and mutation rates during optimization'; the chapter "
        "reports no trajectory."
    )
    claim_all = claim + (
        " Tested (issue 23's criterion): the population's mean delta and eta above 1e-3 at "
        "every generation in more than 95% of the self-adaptive experiments."
    )
    run_h = next((r for r in runs if r.history is not None), None)
    if run_h is None:
        measured = (
            "needs history.npz or history.json (population mean rates every generation) and the "
            "rates plot of "
            "issue 23 (not on main); none given"
        )
        out.append(Row("rates over the generations (plotted)", claim_all, measured, "not testable"))
    else:
        parts = []
        gens = run_h.history["generation"]
        marks = sorted({0, len(gens) // 2, len(gens) - 1})
        for i, alg in enumerate(run_h.algorithms):
            if alg not in SELF_ADAPTIVE:
                continue
            for rate in ("delta", "eta"):
                series = run_h.history[f"mean_{rate}"][:, i].mean(axis=(1, 2))
                at = ", ".join(f"g{gens[g]} {series[g]:.3f}" for g in marks)
                parts.append(f"{alg} {rate}: {at}")
        plot = run_h.path / rundir.PLOTS / "rates.png"
        shown = f"; plotted in `{plot}`" if plot.is_file() else "; no rates plot in the run"
        measured = "; ".join(parts) + f" [{source(run_h, 'delta')}]{shown}"
        idx = [i for i, a in enumerate(run_h.algorithms) if a in SELF_ADAPTIVE]
        delta, eta = (run_h.history[f"mean_{r}"][:, idx] for r in ("delta", "eta"))
        live = float(np.mean(((delta > LIVE_RATE) & (eta > LIVE_RATE)).all(axis=0)))
        measured += f"; both alive at every generation in {live:.0%} of self-adaptive experiments"
        verdict = "agrees" if live > LIVE_SHARE else "disagrees: the rates die"
        out.append(Row("rates over the generations (plotted)", claim_all, measured, verdict))

    claim_live = (
        claim + " Tested (issue 23's criterion): both rates above 1e-3 at the end in more than "
        "95% of the self-adaptive experiments."
    )
    run = _first(runs, "eta")
    if run is None:
        out.append(Row("rates still adapting at the end", claim_live, "no data", "not testable"))
    else:
        best = run.files["eta"].name == rundir.BEST_GENOMES
        which = "the best genome's" if best else "the population's mean"
        parts = []
        for i, alg in enumerate(run.algorithms):
            if alg in SELF_ADAPTIVE:
                d, e = run.values["delta"][i], run.values["eta"][i]
                parts.append(
                    f"{alg}: delta <= 1e-3 in {np.mean(d <= LIVE_RATE):.0%}, eta <= 1e-3 in "
                    f"{np.mean(e <= LIVE_RATE):.0%}"
                )
        live = rates_alive(run)
        measured = (
            f"{which} rates at generation {run.generations}: " + "; ".join(parts) + f"; both "
            f"alive in {live:.0%} of self-adaptive experiments [{source(run, 'delta', 'eta')}]"
        )
        verdict = "agrees" if live > LIVE_SHARE else "disagrees: the rates die at 0"
        out.append(Row("rates still adapting at the end", claim_live, measured, verdict))

    claim = f"{EC2004}: self-adaptation reduced redundancy compared with the other algorithms."
    measured = "evoloco measures no redundancy of the evolved networks"
    out.append(Row("redundancy", claim, measured, "not testable"))
    return out


def rates_alive(run: Run) -> float:
    """Share of self-adaptive experiments whose delta and eta both exceed LIVE_RATE."""
    idx = [i for i, a in enumerate(run.algorithms) if a in SELF_ADAPTIVE]
    d, e = run.values["delta"][idx], run.values["eta"][idx]
    return float(np.mean((d > LIVE_RATE) & (e > LIVE_RATE)))


def generations_row(runs: Sequence[Run]) -> Row:
    claim = (
        f"{THESIS} §3.5 (p. 51): 1000 generations, above the usual range, 'to ensure that the "
        "evolutionary optimization has been given enough time to converge to a reasonably "
        "optimal solution'. The chapter gives no criterion for converged."
    )
    run_h = next((r for r in runs if r.history is not None), None)
    if run_h is None:
        gens = max(r.generations for r in runs)
        return Row(
            "1000 generations to converge", claim, f"runs of <= {gens} generations", "not testable"
        )
    best = run_h.history["best_distance"]
    g = int(0.9 * len(best)) - 1
    gain = (best[-1] - best[g]) / np.maximum(best[-1], 1e-12)
    measured = (
        f"best f1 gained over the last 10% of {run_h.generations} generations: median "
        f"{np.median(gain):.1%}, largest {np.max(gain):.1%} [{source(run_h, 'best_f1')}]"
    )
    return Row("1000 generations to converge", claim, measured, "not testable")


def findings(runs: Sequence[Run]) -> list[Row]:
    return (
        architecture_rows(runs)
        + spann_f1_rows(runs)
        + front_rows(runs)
        + cost_rows(runs)
        + rate_rows(runs)
        + [generations_row(runs)]
    )


# ----------------------------------------------------------------------------- markdown


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def sources_markdown(runs: Sequence[Run]) -> str:
    lines = [
        "| data | device (versions.json) | design | commit |",
        "|---|---|---|---|",
    ]
    for r in runs:
        design = (
            f"{' '.join(r.algorithms)} x {' '.join(r.architectures)} x {len(r.seeds)} seeds, "
            f"population {r.population}, {r.generations} generations, {r.steps} steps"
        )
        lines.append(f"| `{r.path}` | {r.device} | {design} | {r.commit} |")
    return "\n".join(lines) + "\n"


def findings_markdown(rows: Sequence[Row]) -> str:
    lines = [
        "| # | finding | claim (source) | measured (data) | verdict |",
        "|---|---|---|---|---|",
    ]
    first = {}  # claim -> the row that states it
    for i, r in enumerate(rows, 1):
        claim = f"as row {first[r.claim]}" if r.claim in first else r.claim
        first.setdefault(r.claim, i)
        cells = (str(i), r.finding, claim, r.measured, f"**{r.verdict}**")
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def replay_markdown(runs: Sequence[Run], replay_c: Sequence[Path]) -> str:
    """Per replay: the share within 10%, the worst cases, the f1 findings on the replayed
    values; per run with a gait.npz, its best gait replayed alone."""
    parts = []
    for run in runs:
        if (run.path / rundir.GAIT).is_file():
            gait = rundir.load_gait(run.path / rundir.GAIT)
            xy = gait["torso_xy"]
            parts.append(
                f"`{run.path / rundir.GAIT}` ({run.device}): the best gait, {gait['algorithm']} "
                f"{gait['architecture']} seed {int(gait['seed'])}, replayed alone goes "
                f"{float(np.hypot(*(xy[-1] - xy[0]))):.4f} m; evolution recorded "
                f"{float(gait['recorded_distance']):.4f} m.\n"
            )
    for run, replay in replays(runs, replay_c):
        rows = replay.rows
        recorded = np.array([r["recorded"] for r in rows])
        again = np.array([r["replayed"] for r in rows])
        rel = (again - recorded) / np.maximum(np.abs(recorded), 1e-12)
        within = np.abs(rel) <= REPLAY_TOLERANCE
        worst = np.argsort(-np.abs(rel))[:5]
        lines = [
            f"`{replay.path}`: {len(rows)} best genomes replayed {replay.how}.",
            "",
            f"- within {REPLAY_TOLERANCE:.0%} of the recorded f1: {within.mean():.1%} "
            f"({int(within.sum())} of {len(rows)}); median |relative difference| "
            f"{np.median(np.abs(rel)):.2g}; mean f1 recorded {recorded.mean():.4f} m, replayed "
            f"{again.mean():.4f} m.",
            "",
            "| algorithm | architecture | seed | recorded f1 (m) | replayed f1 (m) | difference |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {rows[i]['algorithm']} | {rows[i]['architecture']} | {rows[i]['seed']} | "
            f"{recorded[i]:.4f} | {again[i]:.4f} | {rel[i]:+.0%} |"
            for i in worst
        ]
        if run is not None and "best_f1" in run.values:
            replayed = with_replayed_f1(run, replay)
            lines += [
                "",
                "The f1 findings again on the replayed values (the same seeds, the same tests):",
                "",
                "| finding | verdict, recorded f1 | verdict, replayed f1 | measured, replayed |",
                "|---|---|---|---|",
            ]
            first = architecture_rows([run]) + spann_f1_rows([run])
            second = architecture_rows([replayed]) + spann_f1_rows([replayed])
            for a, b in zip(first, second, strict=True):
                cells = (a.finding, a.verdict, b.verdict, b.measured)
                lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def document(runs: Sequence[Run], replay_paths: Sequence[Path]) -> str:
    command = "python -m benchmarks.reproduction " + " ".join(str(r.path) for r in runs)
    command += "".join(f" --replay-c {p}" for p in replay_paths)
    rows = findings(runs)
    counts = {v: sum(r.verdict.startswith(v) for r in rows) for v in ("agrees", "disagrees")}
    counts["not testable"] = sum(r.verdict.startswith("not testable") for r in rows)
    text = [
        f"Generated by `{command}`; do not edit by hand. Verdicts: "
        + ", ".join(f"{n} {v}" for v, n in counts.items())
        + f". Each test reads 'X2 mean vs X1 mean (t, df, p)': t of equation 3.3 with D = X1 - X2 "
        "over the paired seeds (X1 the baseline, named second; t < 0: X2 has the higher mean), "
        f"df = N - 1, two-tailed p; * marks |t| above the critical value at alpha {ALPHA}.",
        "",
        "### Data",
        "",
        sources_markdown(runs),
        "### Findings table",
        "",
        findings_markdown(rows),
    ]
    replayed = replay_markdown(runs, replay_paths)
    if replayed:
        text += ["### Replays of the best genomes", "", replayed]
    return "\n".join(text)


def write(out: Path, text: str) -> None:
    """Replace the text between BEGIN and END in `out` if it has them, else write it whole."""
    old = out.read_text() if out.is_file() else ""
    if BEGIN in old and END in old:
        head, rest = old.split(BEGIN, 1)
        text = f"{head}{BEGIN}\n{text}\n{END}{rest.split(END, 1)[1]}"
    out.write_text(text)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories, best data first")
    parser.add_argument("--replay-c", action="append", default=[], type=Path)
    parser.add_argument("--out", type=Path, help="the file to write (default: stdout)")
    args = parser.parse_args(argv)
    text = document([load_run(p) for p in args.runs], args.replay_c)
    if args.out is None:
        print(text)
    else:
        write(args.out, text)


if __name__ == "__main__":
    main()
