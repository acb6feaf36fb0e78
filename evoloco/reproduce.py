"""`evoloco reproduce RUN`: the thesis's setup and the related paper's claims, tested on a run.

    evoloco reproduce RUN [--population-sweep SWEEP] [--also OLD_RUN ...] [--mix-versions]
                          [--replay-c JSON ...] [--out FILE]

RUN is a finished run directory of the thesis design (`evoloco study thesis`; any study with
SPANN, its comparison algorithms and NNType0 is read the same way; a directory with only
best_genomes.npz and fronts.json gives the chapter's test alone). The page it writes leads with
the chapter's own test (section 3.5.1: every architecture against NNType0 on f1, paired,
two-tailed, alpha 0.05 and 0.01, bracketed t), then tests the claims of the thesis and of Teo &
Abbass 2004, each quoted with its source, one row each. Every verdict is computed:

- a claim that one algorithm is significantly cheaper, or delivers more, "agrees" only where the
  difference is significant (alpha 0.05, two-tailed) in the claimed direction in every
  architecture, "disagrees" where one is significant the other way, and is "inconclusive"
  otherwise, naming the smallest difference the seeds could have detected
  (`stats.minimum_detectable_effect`);
- a claim of equality or "good enough" agrees only where the difference's 95% confidence interval
  lies inside a stated margin (`stats.within_margin`), disagrees where it lies wholly outside;
- a row about the thesis design, on a run that is not it (population 30, 1000 generations, 500
  steps, 10 seeds), says "waits for the 1000-generation run" and what this run gives.

A run's algorithm version is the last of ALGORITHM_CHANGES its commit (versions.json) contains,
asked of git in the checkout evoloco runs from. The sweep must be of the run's version; an --also
run of another version (a -dirty commit is its own version) is refused unless --mix-versions is
given, and then gets a section of its own that names what it lacks. --population-sweep takes a
sweep's parent directory whose points differ only in evolution.population. --replay-c takes
benchmarks/replay_c.py results.
With --out FILE, a FILE holding the BEGIN and END markers gets the text between them replaced;
any other FILE is written whole.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from evoloco import report, rundir, stats, tables
from evoloco.config import Config

BEGIN = "<!-- evoloco reproduce: begin -->"
END = "<!-- evoloco reproduce: end -->"
ALPHA, ALPHA_STRICT = stats.ALPHAS
POWER = 0.8  # the power at which the smallest detectable difference is given
BASE_ARCH, MAIN = tables.BASELINE_ARCH, tables.MAIN_ALGORITHM
PARETO = ("spann", "pde")  # deliver a front of controllers in one run; the others deliver one
SELF_ADAPTIVE = ("spann", "sde", "weighted_sum")  # PDE's rates are fixed (SPEC section 4)
MARGIN = 0.1  # ours: "as good" means within 10% of the other's mean
LAST_SHARE = 0.1  # "the last generations": the last 10%
RATE_MOVES = 0.01  # ours: a rate still adapts if its population mean moves this much at the end
ADAPTING_SHARE = 0.95  # ours: rates adapt if they still do in 95% of the experiments
CONVERGED_GAIN = 0.01  # ours: converged if best f1 grew < 1% over the last 10% of generations
CONVERGED_SHARE = 0.9  # ours: the run converged if 90% of its experiments did
REPLAY_TOLERANCE = 0.1
THESIS_DESIGN = {"population": 30, "generations": 1000, "steps": 500, "seeds": 10}
WAITS = "waits for the 1000-generation run"
SOURCE = Path(__file__).resolve().parent.parent  # the checkout whose git history is asked

THESIS = "thesis ch. 3"
EC2004 = "Teo & Abbass 2004 (Evol. Comput. 12(3):355-394), abstract"


class Change(NamedTuple):
    """A change to evoloco's algorithms that changes a study's results."""

    commit: str
    what: str


ALGORITHM_CHANGES = (
    Change(
        "c8439be",
        "SPANN keeps its whole non-dominated set (before: thinned to population // 2 by PDE's "
        "neighbourhood rule) and PDE's children enter only if they dominate their main parent "
        "(before: every child entered)",
    ),
    Change(
        "8f12d25",
        "PDE's fixed rates hand-tuned on the quadruped, crossover 0.1 and mutation 0.01 "
        "(before: 0.3 and 0.01, tuned on ZDT1)",
    ),
    Change(
        "cdb0f5e",
        "self-adapted rates repaired into [0.01, 1] (`repair: floor`; before: clipped into "
        "[0, 1], where they die at 0)",
    ),
)


class ReproduceError(rundir.RunDirError):
    """Data the page cannot be made from, or runs of different algorithm versions."""


class Version(NamedTuple):
    """A run's algorithm version: its commit ("-dirty" kept) and how many ALGORITHM_CHANGES it
    holds (None: git cannot tell)."""

    commit: str
    changes: int | None

    def same(self, other: Version) -> bool:
        if self.changes is None or self.changes != other.changes:
            return False
        dirty = self.commit.endswith("-dirty") or other.commit.endswith("-dirty")
        return not dirty or self.commit == other.commit

    def missing(self) -> tuple[Change, ...]:
        return ALGORITHM_CHANGES[self.changes :] if self.changes is not None else ()

    def label(self) -> str:
        if self.changes is None:
            return f"unknown (git cannot place {self.commit})"
        dirty = ", with uncommitted changes" if self.commit.endswith("-dirty") else ""
        if self.changes == len(ALGORITHM_CHANGES):
            return f"current (since {ALGORITHM_CHANGES[-1].commit}{dirty})"
        return f"older (before {ALGORITHM_CHANGES[self.changes].commit}{dirty})"


def algorithm_version(commit: str | None) -> Version:
    """The Version of `commit`, from `git merge-base --is-ancestor` in SOURCE."""
    commit = str(commit or "?")
    base = commit.removesuffix("-dirty")
    held = []
    for change in ALGORITHM_CHANGES:
        try:
            done = subprocess.run(
                ["git", "-C", str(SOURCE), "merge-base", "--is-ancestor", change.commit, base],
                capture_output=True,
                timeout=10,
            )
        except (OSError, subprocess.SubprocessError):
            return Version(commit, None)
        if done.returncode not in (0, 1):
            return Version(commit, None)
        held.append(done.returncode == 0)
    count = sum(held)
    return Version(
        commit, count if held == [True] * count + [False] * (len(held) - count) else None
    )


class Run(NamedTuple):
    """What a run directory holds. best_f1: (A, T, S); front_f1, front_f2: the final fronts
    (A, T, S, K), NaN-padded; history: a finished run's fields (G, A, T, S[, N]), else None."""

    path: Path
    algorithms: tuple[str, ...]
    architectures: tuple[str, ...]
    seeds: tuple[int, ...]
    population: int
    generations: int
    steps: int
    num_hidden: int
    device: str
    version: Version
    best_f1: np.ndarray
    front_f1: np.ndarray | None
    front_f2: np.ndarray | None
    history: dict[str, np.ndarray] | None
    replayed: list[dict] | None
    config: Config | None = None

    def index(self, algorithm: str | None = None, architecture: str | None = None) -> tuple:
        a = self.algorithms.index(algorithm) if algorithm else slice(None)
        t = self.architectures.index(architecture) if architecture else slice(None)
        return a, t

    def design(self) -> str:
        return (
            f"{' '.join(self.algorithms)} x {' '.join(self.architectures)} x {len(self.seeds)} "
            f"seeds, population {self.population}, {self.generations} generations, "
            f"{self.steps} steps"
        )

    def is_thesis_design(self) -> bool:
        return (
            self.population == THESIS_DESIGN["population"]
            and self.generations >= THESIS_DESIGN["generations"]
            and self.steps == THESIS_DESIGN["steps"]
            and len(self.seeds) >= THESIS_DESIGN["seeds"]
        )


# ----------------------------------------------------------------------------- loading


def _fronts(records: list[dict], algs, archs, seeds) -> tuple[np.ndarray, np.ndarray]:
    """fronts.json's records as (A, T, S, K) f1 and f2, NaN-padded."""
    k = max(len(r["front"]) for r in records)
    f1 = np.full((len(algs), len(archs), len(seeds), k), np.nan)
    f2 = f1.copy()
    for r in records:
        i = (algs.index(r["algorithm"]), archs.index(r["architecture"]), seeds.index(r["seed"]))
        for j, point in enumerate(r["front"]):
            f1[i + (j,)], f2[i + (j,)] = point["distance"], point["hidden"]
    return f1, f2


def load_run(path: str | Path) -> Run:
    """A finished run (history.npz), or one that kept only best_genomes.npz and fronts.json."""
    path = Path(path)
    if not (path / rundir.VERSIONS).is_file():
        raise ReproduceError(f"{path} is not a run directory (no {rundir.VERSIONS})")
    config = rundir.load_run_config(path)
    versions = json.loads((path / rundir.VERSIONS).read_text())
    device = versions.get("device", {})
    front_f1 = front_f2 = history = None
    if rundir.is_finished(path):
        res = rundir.load_results(path, config)
        algs, archs, seeds, history = res.algorithms, res.architectures, res.seeds, res.history
        best_f1 = np.asarray(history["best_distance"][-1], np.float64)
        front_f1, front_f2 = history["front_distance"][-1], history["front_hidden"][-1]
        generations = int(history["generation"][-1])
    elif (path / rundir.BEST_GENOMES).is_file():
        best = rundir.read_npz(path / rundir.BEST_GENOMES)
        algs = [str(a) for a in best["axis_algorithms"]]
        archs = [str(a) for a in best["axis_architectures"]]
        seeds = [int(s) for s in best["axis_seeds"]]
        best_f1 = best["distance"].astype(np.float64)
        generations = config.evolution.generations
        if (path / rundir.FRONTS).is_file():
            records = json.loads((path / rundir.FRONTS).read_text())
            generations = int(records[0]["generation"])
            front_f1, front_f2 = _fronts(records, algs, archs, seeds)
    else:
        raise ReproduceError(f"{path} has neither {rundir.HISTORY} nor {rundir.BEST_GENOMES}")
    replayed = path / report.REPLAYED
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
        version=algorithm_version(versions.get("evoloco_commit")),
        best_f1=best_f1,
        front_f1=None if front_f1 is None else np.asarray(front_f1, np.float64),
        front_f2=None if front_f2 is None else np.asarray(front_f2, np.float64),
        history=history,
        replayed=json.loads(replayed.read_text()) if replayed.is_file() else None,
        config=config,
    )


def load_sweep(parent: str | Path) -> list[Run]:
    """The points of a population sweep, by population; ReproduceError unless they differ in
    evolution.population alone."""
    parent = Path(parent)
    if not rundir.is_sweep(parent):
        raise ReproduceError(f"{parent} is not a sweep (no {rundir.SWEEP})")
    runs = sorted((load_run(parent / p) for p in rundir.sweep_points(parent)), key=_population)
    for r in runs[1:]:
        if _design_but_population(r) != _design_but_population(runs[0]):
            raise ReproduceError(
                f"{r.path} differs from {runs[0].path} in more than the population"
            )
    return runs


def _design_but_population(run: Run) -> tuple:
    """What must agree between the points of a population sweep."""
    return run.algorithms, run.architectures, run.seeds, run.generations, run.steps, run.num_hidden


def _population(run: Run) -> int:
    return run.population


def check_versions(runs: Sequence[Run], mix: bool, hint: str) -> None:
    """ReproduceError naming the versions if `runs` are not all of runs[0]'s, unless `mix`."""
    other = [r for r in runs[1:] if not r.version.same(runs[0].version)]
    if other and not mix:
        names = "; ".join(f"{r.path} of {r.version.commit}, {r.version.label()}" for r in other)
        raise ReproduceError(
            f"different algorithm versions: {runs[0].path} of {runs[0].version.commit}, "
            f"{runs[0].version.label()}; {names}. {hint}"
        )


# ----------------------------------------------------------------------------- the measures


def evaluations_spent(num_survivors: np.ndarray, population: int) -> np.ndarray:
    """Evaluations of a whole run: N + sum over the generations of (N - survivors).

    num_survivors: (G, ...) -> (...)."""
    return population + np.sum(population - np.asarray(num_survivors, np.float64), axis=0)


def controllers_delivered(front_f2: np.ndarray, algorithms: Sequence[str]) -> np.ndarray:
    """Controllers of different capabilities one run delivers: the distinct hidden-unit counts
    on its final non-dominated set for a Pareto algorithm (PARETO), one (its best) for the
    others. front_f2: (A, T, S, N), NaN off the set -> (A, T, S)."""
    single = np.array([a not in PARETO for a in algorithms])
    return np.where(single[:, None, None], 1.0, distinct_counts(front_f2))


def distinct_counts(front_f2: np.ndarray) -> np.ndarray:
    """Distinct hidden-unit counts on non-dominated sets: (..., N), NaN off the set -> (...)."""
    f2 = np.asarray(front_f2, np.float64)
    counts = np.zeros(f2.shape[:-1])
    for index in np.ndindex(f2.shape[:-1]):
        counts[index] = len(np.unique(f2[index][~np.isnan(f2[index])]))
    return counts


def evaluations_per_controller(run: Run) -> np.ndarray:
    """The paper's cost (abstract: controllers of different capabilities "in a single run,
    thereby reducing the evolutionary computational cost"): a run's evaluations divided by the
    controllers it delivers, i.e. what each controller costs when a single-objective algorithm
    needs a run per controller. (A, T, S)."""
    h = run.history
    spent = evaluations_spent(h["num_survivors"], run.population)
    return spent / controllers_delivered(h["front_hidden"][-1], run.algorithms)


def front_genomes(front_f1: np.ndarray) -> np.ndarray:
    """Genomes on a non-dominated set, clones included: (..., N) NaN off the set -> (...)."""
    return np.isfinite(np.asarray(front_f1, np.float64)).sum(axis=-1)


def front_diversity(front_f2: np.ndarray) -> np.ndarray:
    """Distinct hidden-unit counts on the non-dominated set of every generation, averaged over
    the generations: (G, A, T, S, N) -> (A, T, S)."""
    return distinct_counts(front_f2).mean(axis=0)


def last_generations(generations: int) -> int:
    """Index of the generation LAST_SHARE of the run before its end (0 for very short runs)."""
    return max(0, int(round((1 - LAST_SHARE) * generations)) - 1)


def rates_adapting(history: dict[str, np.ndarray], algorithms: Sequence[str]) -> np.ndarray:
    """Whether each self-adaptive (experiment, rate) still adapts at the end: less than the whole
    population at the repair's bound in the last generation, and the population mean moved at
    least RATE_MOVES over the last LAST_SHARE of the generations. -> (A', T, S, 2) bool, A' the
    SELF_ADAPTIVE algorithms of the run."""
    idx = [i for i, a in enumerate(algorithms) if a in SELF_ADAPTIVE]
    g = last_generations(len(history["generation"]))
    out = []
    for rate in ("delta", "eta"):
        mean = np.asarray(history[f"mean_{rate}"], np.float64)[:, idx]
        at_bound = np.asarray(history[f"bound_{rate}"], np.float64)[-1, idx]
        out.append((at_bound < 1.0) & (np.abs(mean[-1] - mean[g]) >= RATE_MOVES))
    return np.stack(out, axis=-1)


def convergence_gain(best_distance: np.ndarray) -> np.ndarray:
    """Best f1's gain over the last LAST_SHARE of the generations, relative to the final best:
    (G, ...) -> (...)."""
    best = np.asarray(best_distance, np.float64)
    g = last_generations(len(best))
    return (best[-1] - best[g]) / np.maximum(best[-1], 1e-12)


# ----------------------------------------------------------------------------- verdicts


class Compared(NamedTuple):
    """One paired comparison within a group: the baseline x1 and the other x2 over the seeds."""

    group: str
    base: str
    other: str
    x1: np.ndarray
    x2: np.ndarray

    @property
    def diff(self) -> stats.Difference:
        return stats.difference_ci(self.x1, self.x2)

    @property
    def test(self) -> tables.Test:
        return tables.paired(self.x1, self.x2)

    @property
    def detectable(self) -> float:
        d = self.diff
        return stats.minimum_detectable_effect(d.sd, d.n, ALPHA, POWER)

    def text(self, digits: int = 3) -> str:
        """'other 0.12 vs base 0.10: +0.02 [-0.01, +0.05], t = 1.20 (df 9)' (t of equation 3.3,
        D = base - other, bracketed where the other's mean is lower; * alpha 0.05, ** 0.01)."""
        d, test = self.diff, self.test
        means = [np.nanmean(x) if np.isfinite(x).any() else np.nan for x in (self.x2, self.x1)]
        return (
            f"{self.other} {means[0]:.{digits}g} vs {self.base} {means[1]:.{digits}g}: "
            f"{d.mean:+.{digits}g} [{d.low:+.{digits}g}, {d.high:+.{digits}g}], "
            f"t = {test.text}{test.mark} (df {d.n - 1})"
        )


def compared(values: np.ndarray, groups, members, base: str, within: str | None = None):
    """Each member against `base` within each group: values (groups, members, S)."""
    b = members.index(base)
    return [
        Compared(group, base, member, values[g, b], values[g, i])
        for g, group in enumerate(groups)
        for i, member in enumerate(members)
        if i != b and (within is None or member == within)
    ]


def by_architecture(run: Run, values: np.ndarray, other: str) -> list[Compared]:
    """SPANN (the baseline x1) against `other` in each architecture: values (A, T, S)."""
    return compared(np.swapaxes(values, 0, 1), run.architectures, run.algorithms, MAIN, other)


def direction_verdict(tests: Sequence[Compared], sign: int, what: str, opposite: str) -> str:
    """The claim: other - base has sign `sign`, significantly (alpha 0.05, two-tailed: the 95%
    interval excludes 0), in every group. "agrees" if so; "disagrees" if it is significant the
    other way in a group; else "inconclusive", naming the groups not significant and the
    smallest difference their seeds could have detected (power POWER)."""
    if not tests:
        return "inconclusive: no data"
    wrong, unclear = [], []
    for c in tests:
        d = c.diff
        if d.n < 2 or not (d.low > 0 or d.high < 0):
            unclear.append(f"{c.group} (n.s., detectable {c.detectable:.3g})")
        elif np.sign(d.mean) != sign:
            wrong.append(c.group)
    if wrong:
        return f"disagrees: significantly {opposite} in {', '.join(wrong)}"
    if unclear:
        return f"inconclusive: {what} not shown in {', '.join(unclear)}"
    return "agrees"


def band_verdict(tests: Sequence[Compared], low: Sequence[float], high: Sequence[float]) -> str:
    """The claim: other - base lies within (low, high) in every group, judged by the 95%
    interval: "agrees" if inside in every group, "disagrees" if wholly outside in one, else
    "inconclusive" naming the groups."""
    if not tests:
        return "inconclusive: no data"
    where = [
        stats.within_margin(c.diff, lo, hi) for c, lo, hi in zip(tests, low, high, strict=True)
    ]
    outside = [c.group for c, w in zip(tests, where, strict=True) if w == "outside"]
    unclear = [c.group for c, w in zip(tests, where, strict=True) if w == "inconclusive"]
    if outside:
        return f"disagrees: outside the margin in {', '.join(outside)}"
    if unclear:
        return f"inconclusive: the interval crosses the margin in {', '.join(unclear)}"
    return "agrees"


def share_verdict(share: float, needed: float, what: str) -> str:
    return "agrees" if share >= needed else f"disagrees: {what} in {share:.0%} (< {needed:.0%})"


# ----------------------------------------------------------------------------- the chapter's test


def _mean_sd(x: np.ndarray) -> str:
    return f"{np.mean(x):.4f} ± {np.std(x, ddof=1):.4f}"


def chapter_table(run: Run) -> str:
    """Section 3.5.1's test: every architecture against NNType0 on f1, per algorithm."""
    if BASE_ARCH not in run.architectures:
        return f"No {BASE_ARCH} in `{run.path}`: the chapter's test cannot be made.\n"
    n = len(run.seeds)
    lines = [
        f"| algorithm | architecture | {BASE_ARCH} f1 (m) | f1 (m) | difference, 95% CI (m) | "
        f"t vs {BASE_ARCH} | alpha 0.05 | alpha 0.01 | detectable (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    tests = compared(run.best_f1, run.algorithms, run.architectures, BASE_ARCH)
    for c in tests:
        d, test = c.diff, c.test
        cells = (
            c.group,
            c.other,
            _mean_sd(c.x1),
            _mean_sd(c.x2),
            f"{d.mean:+.4f} [{d.low:+.4f}, {d.high:+.4f}]",
            test.text,
            "yes" if test.mark else "no",
            "yes" if test.mark == "**" else "no",
            f"{c.detectable:.4f}",
        )
        lines.append("| " + " | ".join(cells) + " |")
    outcomes = []
    for alg in run.algorithms:
        mine = [c for c in tests if c.group == alg]
        parts = [f"{c.other} {tables.chapter_outcome(c.test)}" for c in mine]
        outcomes.append(f"- {alg}: " + "; ".join(parts) + ".")
    legend = (
        f"N = {n}, df = {n - 1}: different at alpha 0.05 where |t| > "
        f"{stats.critical_value(n, ALPHA):.3f}, at 0.01 where |t| > "
        f"{stats.critical_value(n, ALPHA_STRICT):.3f} (two-tailed). t of equation 3.3 with D = "
        f"{BASE_ARCH} - architecture, bracketed where the architecture's mean is lower; the "
        "difference is architecture - NNType0 with its 95% confidence interval; detectable: the "
        f"smallest true difference the test at alpha 0.05 finds with power {POWER} "
        "(`stats.minimum_detectable_effect`)."
    )
    return "\n".join(lines + ["", legend, "", *outcomes]) + "\n"


# ----------------------------------------------------------------------------- the claims


class Row(NamedTuple):
    finding: str
    claim: str
    measured: str
    verdict: str


def _waiting(run: Run, verdict: str) -> str:
    return verdict if run.is_thesis_design() else f"{WAITS} (this run: {verdict})"


def _groups(tests: Sequence[Compared], digits: int = 3) -> str:
    return "; ".join(f"{c.group}: {c.text(digits)}" for c in tests)


def bound_row(run: Run) -> Row:
    claim = (
        f"{THESIS} §3.5 (p. 51): minimising the hidden units 'imposes an upper bound on the "
        "possible number of non-dominated solutions that can exist in the population'; 'this "
        "upper bound is simply the maximum number of hidden units allowed + 1'; 'we only preserve "
        "the non-dominated set'. Tested on SPANN, which keeps the whole set: genomes on it, "
        "clones included, every generation, never above H + 1."
    )
    bound = run.num_hidden + 1
    if run.history is None or MAIN not in run.algorithms:
        return Row("non-dominated set <= H + 1", claim, "needs history.npz and SPANN", "n/a")
    size = front_genomes(run.history["front_distance"][:, run.algorithms.index(MAIN)])
    over = size > bound
    measured = (
        f"SPANN's non-dominated set, genomes: largest {int(size.max())} (bound {bound}, "
        f"population {run.population}); above the bound in {int(over.sum())} of {over.size} "
        f"(generation, experiment) pairs; mean at the end {size[-1].mean():.1f}"
    )
    verdict = "agrees" if not over.any() else f"disagrees: above H + 1 in {over.mean():.1%}"
    return Row("non-dominated set <= H + 1", claim, measured, verdict)


def population_row(sweep: Sequence[Run]) -> Row:
    claim = (
        f"{THESIS} §3.5 (p. 51): 'preliminary experiments have shown that a large population "
        "size was not essential for evolving successful locomotion controllers'. Tested (ours): "
        "SPANN's best f1 at the sweep's largest population not more than "
        f"{MARGIN:.0%} of population 30's mean above it (95% interval), at equal generations, "
        "paired over (architecture, seed)."
    )
    thirty = THESIS_DESIGN["population"]
    pops = [r.population for r in sweep]
    if thirty not in pops or max(pops) <= thirty:
        return Row("population size", claim, "needs a sweep with 30 and more", "n/a")
    base = sweep[pops.index(thirty)]
    a = base.algorithms.index(MAIN)
    x1 = base.best_f1[a].ravel()
    tests = {
        r.population: Compared(
            "pooled", f"population {thirty}", f"population {r.population}", x1, r.best_f1[a].ravel()
        )
        for r in sweep
        if r is not base
    }
    verdict = band_verdict([tests[max(pops)]], [-np.inf], [MARGIN * float(np.nanmean(x1))])
    measured = "; ".join(c.text() for c in tests.values()) + (
        f" [`{Path(base.path).parent}`: populations {', '.join(map(str, pops))}, "
        f"{len(base.architectures)} architectures x {len(base.seeds)} seeds, "
        f"{base.generations} generations, {base.steps} steps]"
    )
    return Row("population size", claim, measured, verdict)


def cost_rows(run: Run) -> list[Row]:
    claim = (
        f"{EC2004}: 'evolving controllers using the proposed algorithm incurs significantly less "
        "computational cost when compared to a self-adaptive weighted sum EMO algorithm, a "
        "self-adaptive single-objective evolutionary algorithm (EA) and a hand-tuned Pareto EMO "
        "algorithm'; its contribution: 'sufficiently good controllers with different locomotion "
        "capabilities in a single run, thereby reducing the evolutionary computational cost'. "
        "Cost, as that argues it: a run's evaluations per controller it delivers (distinct "
        "hidden-unit counts on the final non-dominated set for SPANN and PDE; one for SDE and "
        "the weighted sum, which need a run per controller). Tested: SPANN's significantly "
        "lower in every architecture."
    )
    if run.history is None:
        return [Row("evaluations per controller", claim, "needs history.npz", "n/a")]
    return _cheaper_rows(run, evaluations_per_controller(run), "evaluations per controller", claim)


def _cheaper_rows(run: Run, cost: np.ndarray, what: str, claim: str) -> list[Row]:
    """A row per comparison algorithm: is SPANN's `cost` (A, T, S) significantly lower in every
    architecture (paired over seeds)?"""
    out = []
    for other in [a for a in run.algorithms if a != MAIN]:
        tests = by_architecture(run, cost, other)
        verdict = direction_verdict(tests, +1, "SPANN cheaper", "dearer")
        row = Row(f"{what}, SPANN vs {other}", claim, _groups(tests, 4), _waiting(run, verdict))
        out.append(row)
    return out


def cost90_rows(run: Run) -> list[Row]:
    claim = (
        f"{EC2004}, the cost claim as above. A second metric, evoloco's: evaluations until a "
        "run's best f1 first reached 90% of its own final best f1 "
        "(`tables.evaluations_to_fraction`). It rewards a run that stops improving early. "
        "Tested: SPANN's significantly lower in every architecture."
    )
    if run.history is None:
        return [Row("evaluations to 90% of final best", claim, "needs history.npz", "n/a")]
    h = run.history
    cost = tables.evaluations_to_fraction(
        h["best_distance"], h["num_survivors"], run.population, tables.COST_FRACTION
    )
    return _cheaper_rows(run, cost, "evaluations to 90% of own final best", claim)


def good_enough_rows(run: Run) -> list[Row]:
    claim = (
        f"{EC2004}: 'sufficiently good controllers'. Tested (ours): SPANN's best f1 not more "
        f"than {MARGIN:.0%} of the other's mean below it (95% interval), in every architecture."
    )
    out = []
    for other in [a for a in run.algorithms if a != MAIN]:
        tests = by_architecture(run, run.best_f1, other)
        # D = other - SPANN: SPANN good enough where D < MARGIN x the other's mean
        high = [MARGIN * float(np.nanmean(c.x2)) for c in tests]
        verdict = band_verdict(tests, [-np.inf] * len(tests), high)
        out.append(Row(f"best f1, SPANN vs {other}", claim, _groups(tests), _waiting(run, verdict)))
    return out


def controllers_rows(run: Run) -> list[Row]:
    claim = (
        f"{EC2004}: 'controllers with different locomotion capabilities in a single run'. "
        "Tested: significantly more distinct hidden-unit counts on SPANN's final non-dominated "
        "set than on the single-objective algorithms' (genomes on the set with distinct f2; the "
        "set of a single-objective run is that of its population on (f1, f2)), in every "
        "architecture."
    )
    if run.front_f2 is None:
        return [Row("controllers per run", claim, "needs the final fronts", "n/a")]
    distinct = distinct_counts(run.front_f2)
    out = []
    for other in [a for a in run.algorithms if a not in PARETO]:
        tests = by_architecture(run, distinct, other)
        verdict = direction_verdict(tests, -1, "SPANN more", "fewer")
        out.append(
            Row(
                f"controllers per run, SPANN vs {other}",
                claim,
                _groups(tests),
                _waiting(run, verdict),
            )  # fmt: skip
        )
    return out


def diversity_rows(run: Run) -> list[Row]:
    claim = (
        f"{EC2004}: 'genetic diversity was being maintained naturally by virtue of the "
        "system's inherent multi-objectivity'. Measured on the genes evoloco's history records "
        "per genome, the hidden-unit switches: distinct hidden-unit counts on the non-dominated "
        "set, averaged over every generation. Tested: significantly more for SPANN than for the "
        "same self-adaptive DE on f1 alone (SDE), in every architecture."
    )
    if run.history is None or "sde" not in run.algorithms:
        return [Row("diversity on the front", claim, "needs history.npz and SDE", "n/a")]
    diversity = front_diversity(run.history["front_hidden"])
    tests = by_architecture(run, diversity, "sde")
    verdict = direction_verdict(tests, -1, "SPANN more diverse", "less diverse")
    return [
        Row("diversity on the front, SPANN vs sde", claim, _groups(tests), _waiting(run, verdict))
    ]


def rates_row(run: Run) -> Row:
    claim = (
        f"{THESIS} §3.4 (Table 3.3): delta and eta in the genome allow 'for the self-adaptation "
        "of crossover and mutation rates during optimization'. Tested (ours): a rate still "
        "adapts in an experiment if, at the end, less than its whole population sits at the "
        f"repair's bound and its population mean moved at least {RATE_MOVES} over the last "
        f"{LAST_SHARE:.0%} of the generations; agrees if both rates do in "
        f"{ADAPTING_SHARE:.0%} of the self-adaptive experiments."
    )
    if run.history is None or "bound_delta" not in run.history:
        return Row("rates still adapting", claim, "needs history.npz (bound_delta)", "n/a")
    adapting = rates_adapting(run.history, run.algorithms)
    algs = [a for a in run.algorithms if a in SELF_ADAPTIVE]
    h = run.history
    g = last_generations(len(h["generation"]))
    parts = []
    for i, alg in enumerate(algs):
        a = run.algorithms.index(alg)
        for r, rate in enumerate(("delta", "eta")):
            mean = h[f"mean_{rate}"][:, a].astype(np.float64)
            parts.append(
                f"{alg} {rate}: mean {mean[g].mean():.3f} -> {mean[-1].mean():.3f}, whole "
                f"population at the bound in {np.mean(h[f'bound_{rate}'][-1, a] >= 1):.0%}, "
                f"adapting in {adapting[i, ..., r].mean():.0%}"
            )
    both = adapting.all(axis=-1)
    measured = "; ".join(parts) + f"; both adapting in {both.mean():.0%} of experiments"
    verdict = share_verdict(float(both.mean()), ADAPTING_SHARE, "both adapting")
    return Row("rates still adapting", claim, measured, _waiting(run, verdict))


def convergence_row(run: Run) -> Row:
    claim = (
        f"{THESIS} §3.5 (p. 51): 1000 generations, 'to ensure that the evolutionary "
        "optimization has been given enough time to converge to a reasonably optimal solution'. "
        f"Tested (ours): best f1 grew by less than {CONVERGED_GAIN:.0%} over the last "
        f"{LAST_SHARE:.0%} of the generations in {CONVERGED_SHARE:.0%} of the experiments."
    )
    if run.history is None:
        return Row("1000 generations converge", claim, "needs history.npz", "n/a")
    gain = convergence_gain(run.history["best_distance"])
    converged = gain < CONVERGED_GAIN
    per_alg = ", ".join(f"{alg} {converged[a].mean():.0%}" for a, alg in enumerate(run.algorithms))
    gens = run.history["generation"]
    g = last_generations(len(gens))
    measured = (
        f"best f1's gain from generation {gens[g]} to {gens[-1]}: median {np.median(gain):.1%}, "
        f"largest {np.max(gain):.1%}; converged: {per_alg}"
    )
    verdict = share_verdict(float(converged.mean()), CONVERGED_SHARE, "converged")
    return Row("1000 generations converge", claim, measured, _waiting(run, verdict))


def findings(run: Run, sweep: Sequence[Run]) -> list[Row]:
    rows = [bound_row(run)]
    if sweep:
        rows.append(population_row(sweep))
    rows += cost_rows(run) + cost90_rows(run) + good_enough_rows(run)
    rows += controllers_rows(run) + diversity_rows(run) + [rates_row(run), convergence_row(run)]
    return rows


def untested(run: Run) -> list[str]:
    """Claims with no test here, and why (with what the run shows where it bears on them)."""
    out = [
        f"{EC2004}: 'self-adaptation was found to be highly beneficial in reducing redundancy'. "
        "The abstract does not define redundancy, and evoloco measures none."
    ]
    text = (
        "The thesis abstract (EMOO repository copy): '(2) pure reactive controllers not "
        "requiring any hidden laye[r]'; the copy breaks off there, so what it claims of them is "
        "unknown. Only NNType1 and NNType3 link sensors to motors directly (§3.3.3), so only they "
        "can be reactive with no hidden unit."
    )
    if run.front_f2 is not None:
        zero = np.any(run.front_f2 == 0, axis=-1)  # (A, T, S)
        shares = ", ".join(
            f"{arch} {zero[:, t].mean():.0%}"
            for t, arch in enumerate(run.architectures)
            if arch in ("NNType1", "NNType3")
        )
        text += f" Final fronts holding a controller with 0 hidden units here: {shares}."
    return out + [text]


# ----------------------------------------------------------------------------- by design


def _options(config: Config, name: str) -> str:
    given = (config.algorithms or {}).get(name)
    return f"this run: {given}" if given else "this run: the defaults"


def _seconds(config: Config) -> str:
    c = config.creature
    return f"{config.evolution.steps * c.timestep * c.substeps:g} s"


BY_DESIGN = (
    (
        "physics engine",
        "Vortex (CM Labs 2002), one creature at a time (§3.1)",
        lambda c: (
            f"MuJoCo, implementation {c.physics.impl} (c: plain C on the CPU; jax, "
            "warp: MJX), every creature of a study at once"
        ),
        "`physics.impl`; evoloco/creature.py builds the model",
    ),
    (
        "evaluation period",
        "'500 timesteps' (§3.4.1, Table 3.4); the length of a timestep is not given",
        lambda c: (
            f"{c.evolution.steps} control steps of {c.creature.substeps} physics steps of "
            f"{c.creature.timestep:g} s: {_seconds(c)} of simulated time"
        ),
        "`evolution.steps`, `creature.timestep`, `creature.substeps`",
    ),
    (
        "population, generations, repeats",
        "30, 1000, 10 (Table 3.4)",
        lambda c: f"{c.evolution.population}, {c.evolution.generations}, {len(c.study.seeds)}",
        "`evolution.population`, `evolution.generations`, `study.seeds`",
    ),
    (
        "maximum hidden units H",
        "not stated in chapter 3; 'a population size of 30 is approximately double the bound' "
        "H + 1 (§3.5) fits H = 15 (2 x 16 = 32)",
        lambda c: f"H = {c.evolution.num_hidden}",
        "`evolution.num_hidden`",
    ),
    (
        "genome",
        "Ω of (I + H) x (H + O) (§3.4), and 'a bias term' for the hidden and output units (§3.3.3)",
        lambda c: (
            f"Ω of (1 + I + H) x (H + O) = {1 + 12 + c.evolution.num_hidden} x "
            f"{c.evolution.num_hidden + 8}: row 0 is the bias"
        ),
        "evoloco/genome.py, evoloco/controllers.py",
    ),
    (
        "motors",
        "set 'the desired velocity', in [-5, +5] (Table 3.2); no torque limit given",
        lambda c: (
            f"velocity servos, gain {c.creature.servo_gain:g}, torque limit "
            f"{c.creature.torque_limit:g} N m, joint damping {c.creature.joint_damping:g}"
        ),
        "`creature.servo_gain`, `creature.torque_limit`, `creature.joint_damping`",
    ),
    (
        "contacts and solver",
        "not given",
        lambda c: (
            f"friction {c.creature.friction:g}, contact time constant "
            f"{c.creature.contact_timeconst:g} s, {c.creature.integrator} integrator, "
            f"{c.creature.solver} solver, {c.creature.iterations} iterations, "
            f"{c.creature.cone} friction cone"
        ),
        "`creature.friction`, `creature.contact_timeconst`, `creature.integrator`, "
        "`creature.solver`, `creature.iterations`, `creature.cone`",
    ),
    (
        "self-collision of the limbs",
        "not stated",
        lambda c: "on" if c.creature.self_collision else "off",
        "`creature.self_collision`",
    ),
    (
        "the algorithms' operators",
        "not spelt out in chapter 3 (the related papers: Abbass 2002, Teo & Abbass 2004)",
        lambda c: (
            "a child from three distinct survivors by the DE step; crossover per unit (a "
            "column of Ω with its switch); mutation N(0, eta) per gene"
        ),
        "SPEC section 4, evoloco/algorithms.py; `algorithms.<name>.mutation`",
    ),
    (
        "initial population",
        "not given",
        lambda c: "Ω ~ N(0, 1); each switch on with probability 0.5; delta, eta ~ U(0, 1)",
        "evoloco/algorithms.py",
    ),
    (
        "SPANN's survivors",
        "'we only preserve the non-dominated set' (§3.5)",
        lambda c: (
            "the whole non-dominated set, filled up to 3 from the following fronts, "
            f"thinned only if it would fill the population ({_options(c, 'spann')})"
        ),
        "`algorithms.spann.min_survivors`, `algorithms.spann.max_survivors`",
    ),
    (
        "range of the self-adapted rates",
        "delta, eta in [0, 1] (Table 3.3)",
        lambda c: (
            "the DE step, then clipped into [0.01, 1] by default (`repair: floor`: at 0 a "
            "rate could never move again; docs/self_adaptation.md; "
            f"{_options(c, 'spann')} for SPANN)"
        ),
        "`algorithms.<name>.repair`",
    ),
    (
        "PDE's fixed rates",
        "'hand-tuned' (Teo & Abbass 2004)",
        lambda c: f"crossover 0.1, mutation 0.01, tuned on the quadruped ({_options(c, 'pde')})",
        "`algorithms.pde.crossover_rate`, `algorithms.pde.mutation_rate`; benchmarks/tune_pde.py",
    ),
    (
        "weighted sum's weights",
        "not given",
        lambda c: f"equal weights on the normalised objectives ({_options(c, 'weighted_sum')})",
        "`algorithms.weighted_sum.weights`",
    ),
    (
        "seeds",
        "'the same set of 10 seeds' in every experiment (§3.5.1), values not given",
        lambda c: f"seeds {', '.join(map(str, c.study.seeds))}",
        "`study.seeds`",
    ),
    (
        "evaluations of a genome",
        "one fitness per genotype (§3.4.1)",
        lambda c: f"{c.evolution.evaluations} a generation",
        "`evolution.evaluations`, `evolution.aggregate`",
    ),
    (
        "a simulation that fails",
        "not discussed",
        lambda c: "the worst f1, counted in the history (`failed`)",
        "evoloco/rollout.py",
    ),
)


def by_design_table(run: Run) -> str:
    """Every way the run's setup departs from the thesis's, or fills in what it leaves open."""
    lines = [
        f"| what | the thesis | `{run.path}` | where it is chosen |",
        "|---|---|---|---|",
    ]
    for what, thesis, ours, where in BY_DESIGN:
        cells = (what, thesis, ours(run.config), where)
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- markdown


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def data_table(run: Run, sweep: Sequence[Run], older: Sequence[Run]) -> str:
    lines = [
        "| data | role | device | design | commit | algorithm version |",
        "|---|---|---|---|---|---|",
    ]
    entries = [(run, "the run")] + [(r, "population sweep") for r in sweep]
    entries += [(r, "older version") for r in older]
    for r, role in entries:
        cells = (f"`{r.path}`", role, r.device, r.design(), r.version.commit, r.version.label())
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def findings_table(rows: Sequence[Row]) -> str:
    lines = [
        "| # | finding | claim (source) and test | measured | verdict |",
        "|---|---|---|---|---|",
    ]
    first = {}
    for i, r in enumerate(rows, 1):
        claim = f"as row {first[r.claim]}" if r.claim in first else r.claim
        first.setdefault(r.claim, i)
        cells = (str(i), r.finding, claim, r.measured, f"**{r.verdict}**")
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def tally(rows: Sequence[Row]) -> str:
    kinds = ("agrees", "disagrees", "inconclusive", WAITS, "n/a")
    counts = {k: sum(r.verdict.startswith(k) for r in rows) for k in kinds}
    return ", ".join(f"{n} {k}" for k, n in counts.items() if n)


class Replay(NamedTuple):
    """Best genomes of `run` simulated again: rows {algorithm, architecture, seed, recorded,
    replayed}."""

    how: str
    path: Path
    rows: list[dict]
    run: Path


def load_replay_c(path: str | Path) -> Replay:
    """A benchmarks/replay_c.py result (plain MuJoCo in C, float64); its `run` names the run."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        rows = [dict(r, recorded=r["recorded_f1"], replayed=r["c_f1"]) for r in data["rows"]]
        how = f"in plain MuJoCo (C, float64), `{data['command']}`, {data['device']}"
        return Replay(how, path, rows, Path(data["run"]))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ReproduceError(f"{path} is not a benchmarks/replay_c.py result: {err}") from None


def replays(run: Run, replay_c: Sequence[Replay]) -> list[Replay]:
    """The run's replayed.json (`evoloco report`: each best genome alone, on the run's device)
    and the replay_c results that name the run."""
    out = []
    if run.replayed is not None:
        how = f"alone, by `evoloco report`, on the run's device ({run.device})"
        out.append(Replay(how, run.path / report.REPLAYED, run.replayed, run.path))
    return out + [r for r in replay_c if r.run == run.path]


def replay_markdown(run: Run, replay: Replay) -> str:
    """The share within REPLAY_TOLERANCE, the worst cases, and the chapter's test again on the
    replayed f1."""
    rows = replay.rows
    recorded = np.array([r["recorded"] for r in rows])
    again = np.array([r["replayed"] for r in rows])
    rel = (again - recorded) / np.maximum(np.abs(recorded), 1e-12)
    within = np.abs(rel) <= REPLAY_TOLERANCE
    worst = np.argsort(-np.abs(rel), kind="stable")[:5]
    lines = [
        f"`{replay.path}`: {len(rows)} best genomes replayed {replay.how}: within "
        f"{REPLAY_TOLERANCE:.0%} of the recorded f1 {within.mean():.1%} ({int(within.sum())} of "
        f"{len(rows)}); median |relative difference| {np.median(np.abs(rel)):.2g}; mean f1 "
        f"recorded {recorded.mean():.4f} m, replayed {again.mean():.4f} m.",
        "",
        "| algorithm | architecture | seed | recorded f1 (m) | replayed f1 (m) | difference |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {rows[i]['algorithm']} | {rows[i]['architecture']} | {rows[i]['seed']} | "
        f"{recorded[i]:.4f} | {again[i]:.4f} | {rel[i]:+.0%} |"
        for i in worst
    ]
    f1 = np.full(run.best_f1.shape, np.nan)
    for r in rows:
        a, t = run.index(r["algorithm"], r["architecture"])
        f1[a, t, run.seeds.index(r["seed"])] = r["replayed"]
    before = compared(run.best_f1, run.algorithms, run.architectures, BASE_ARCH)
    after = compared(f1, run.algorithms, run.architectures, BASE_ARCH)
    outcomes = [
        (a, tables.chapter_outcome(a.test), tables.chapter_outcome(b.test))
        for a, b in zip(before, after, strict=True)
    ]
    changed = [f"{a.group} {a.other}: {x} recorded, {y} replayed" for a, x, y in outcomes if x != y]
    lines += [
        "",
        "The chapter's test on the replayed f1: "
        + ("; ".join(changed) if changed else "every outcome as on the recorded f1")
        + f" ({len(before)} tests).",
    ]
    return "\n".join(lines) + "\n"


def document(
    run: Run,
    sweep: Sequence[Run] = (),
    older: Sequence[Run] = (),
    replay_c: Sequence[Replay] = (),
    command: str = "",
) -> str:
    """The generated block of the page."""
    rows = findings(run, sweep)
    design = (
        "the thesis design"
        if run.is_thesis_design()
        else f"not the thesis design ({run.design()}): rows about the thesis design say "
        f"'{WAITS}' and what this run gives"
    )
    text = [
        f"Generated by `{command}`; do not edit by hand. The run is {design}.",
        "",
        "### Data",
        "",
        data_table(run, sweep, older),
        f"### The chapter's test (§3.5.1): each architecture against {BASE_ARCH} on f1",
        "",
        f"`{run.path}`:",
        "",
        chapter_table(run),
        "### By design: where this setup departs from the thesis's",
        "",
        by_design_table(run),
        "### The claims, tested",
        "",
        f"Verdicts: {tally(rows)}.",
        "",
        findings_table(rows),
        "Claims not tested here:",
        "",
        *[f"- {line}" for line in untested(run)],
        "",
    ]
    for replay in replays(run, replay_c):
        text += ["### Replays of the best genomes", "", replay_markdown(run, replay)]
    for old in older:
        lacks = "; ".join(f"{c.commit}: {c.what}" for c in old.version.missing()) or "unknown"
        text += [
            f"### An older algorithm version: `{old.path}`",
            "",
            f"Commit {old.version.commit}, {old.version.label()}; it lacks {lacks}. Nothing "
            "above comes from it. The chapter's test on it:",
            "",
            chapter_table(old),
        ]
        for replay in replays(old, replay_c):
            text += [replay_markdown(old, replay)]
    return "\n".join(text)


def write(out: Path, text: str) -> None:
    """Replace the text between BEGIN and END in `out` if it has them, else write it whole."""
    old = out.read_text() if out.is_file() else ""
    if BEGIN in old and END in old:
        head, rest = old.split(BEGIN, 1)
        text = f"{head}{BEGIN}\n{text}\n{END}{rest.split(END, 1)[1]}"
    rundir.write_text(out, text)


def command_line(args: argparse.Namespace) -> str:
    """The command that makes the page, as the page names it."""
    words = ["evoloco reproduce", str(args.run)]
    if args.population_sweep:
        words.append(f"--population-sweep {args.population_sweep}")
    words += [f"--also {p}" for p in args.also] + (["--mix-versions"] if args.mix_versions else [])
    words += [f"--replay-c {p}" for p in args.replay_c]
    return " ".join(words + ([f"--out {args.out}"] if args.out else []))


def page(args: argparse.Namespace) -> str:
    """The generated block for `evoloco reproduce`'s parsed command line."""
    run = load_run(args.run)
    sweep = load_sweep(args.population_sweep) if args.population_sweep else []
    older = [load_run(p) for p in args.also]
    check_versions([run, *sweep], False, "A population sweep must be of the run's version")
    hint = "Pass --mix-versions to report them together, each older run in its own section"
    check_versions([run, *older], args.mix_versions, hint)
    replay_c = [load_replay_c(p) for p in args.replay_c]
    for replay in replay_c:
        if replay.run not in [r.path for r in (run, *older)]:
            raise ReproduceError(f"{replay.path} replays {replay.run}, which is not given")
    return document(run, sweep, older, replay_c, command_line(args))


def cmd_reproduce(args: argparse.Namespace) -> int:
    """`evoloco reproduce`: the page on stdout, or into --out."""
    text = page(args)
    if args.out is None:
        print(text)
    else:
        write(Path(args.out), text)
    return 0
