"""Every claim of the sources that a run can test, once, as data: where it is said, how it is
tested here, and the function that judges it on a run. `evaluate` gives the rows that
`evoloco reproduce`'s page and a report's comparisons.md both render (evoloco.findings.page).

One definition serves every algorithm: the controllers a run delivers are the distinct
hidden-unit counts on its final non-dominated set of (f1, f2), whatever the algorithm optimises;
a run's cost is the evaluations it spent (N + sum over generations of N - survivors). A row on
f2 against an algorithm whose f2 never varies in the run (an evosax strategy holding every
hidden unit) is n/a: it would hold by construction. A row on "the last generations" needs a
window of at least statistics.MIN_WINDOW generations, else n/a. A claim about the thesis design
judged on a smaller run or sweep says so beside its verdict (Row.scale).

SANITY holds checks that follow from the definitions (the non-dominated set's bound): shown, never
counted among the verdicts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from evoloco.findings import statistics as st
from evoloco.findings.metrics import distinct_counts, evaluations_spent, front_genomes, run_fixed_f2
from evoloco.findings.runs import MAIN, THESIS_DESIGN, Run

MARGIN = 0.1  # ours: "as good" means within 10% of the other's mean
LAST_SHARE = 0.1  # "the last generations": the last 10%
RATE_MOVES = 0.01  # ours: a rate still adapts if its population mean moves this much at the end
ADAPTING_SHARE = 0.95  # ours: rates adapt if they still do in 95% of the experiments
CONVERGED_GAIN = 0.01  # ours: converged if best f1 grew < 1% over the last 10% of generations
CONVERGED_SHARE = 0.9  # ours: the run converged if 90% of its experiments did
SELF_ADAPTIVE = ("spann", "sde", "weighted_sum")  # PDE's rates are fixed (SPEC section 4)

THESIS = "thesis ch. 3"
EC2004 = "Teo & Abbass 2004 (Evol. Comput. 12(3):355-394), abstract"


class Result(NamedTuple):
    """One verdict of a claim on a run. tests and direction (sign, what, opposite) let the page
    judge a direction claim again under Holm's correction."""

    finding: str
    measured: str
    verdict: st.Verdict
    tests: tuple[st.Compared, ...] = ()
    direction: tuple[int, str, str] | None = None


class Claim(NamedTuple):
    """A claim: its short name, the source's words, the test, whether it is about the thesis
    design (judged on a smaller run, its verdict is marked), and its judge."""

    key: str
    finding: str
    source: str
    test: str
    about_design: bool
    judge: Callable[[Run, Sequence[Run]], list[Result]]


class Row(NamedTuple):
    """A claim's result on a run, with the scale mark ("" on the thesis design)."""

    claim: Claim
    result: Result
    scale: str


# ----------------------------------------------------------------------------- measures


def window(generation: np.ndarray) -> tuple[int, st.Verdict | None]:
    """Index of the generation LAST_SHARE of the run before its end, and an n/a verdict where
    that window spans fewer than MIN_WINDOW generations."""
    gens = np.asarray(generation)
    g = max(0, int(round((1 - LAST_SHARE) * len(gens))) - 1)
    span = int(gens[-1] - gens[g])
    if span < st.MIN_WINDOW:
        why = (
            f"the last {LAST_SHARE:.0%} of the generations is {span} generation(s) "
            f"({gens[g]} to {gens[-1]}), fewer than {st.MIN_WINDOW}"
        )
        return g, st.Verdict(st.NA, why)
    return g, None


def rates_adapting(history: dict[str, np.ndarray], algorithms: Sequence[str], g: int):
    """Whether each self-adaptive (experiment, rate) still adapts at the end: less than the whole
    population at the repair's bound in the last generation, and the population mean moved at
    least RATE_MOVES since generation index g. -> (A', T, S, 2) bool, A' the SELF_ADAPTIVE
    algorithms of the run."""
    idx = [i for i, a in enumerate(algorithms) if a in SELF_ADAPTIVE]
    out = []
    for rate in ("delta", "eta"):
        mean = np.asarray(history[f"mean_{rate}"], np.float64)[:, idx]
        at_bound = np.asarray(history[f"bound_{rate}"], np.float64)[-1, idx]
        out.append((at_bound < 1.0) & (np.abs(mean[-1] - mean[g]) >= RATE_MOVES))
    return np.stack(out, axis=-1)


def convergence_gain(best_distance: np.ndarray, g: int) -> np.ndarray:
    """Best f1's gain since generation index g, relative to the final best: (G, ...) -> (...)."""
    best = np.asarray(best_distance, np.float64)
    return (best[-1] - best[g]) / np.maximum(best[-1], 1e-12)


# ----------------------------------------------------------------------------- judges


def _by_architecture(run: Run, values: np.ndarray, other: str) -> list[st.Compared]:
    """SPANN (the baseline x1) against `other` in each architecture: values (A, T, S)."""
    swapped = np.swapaxes(values, 0, 1)
    return st.compared(swapped, run.architectures, run.algorithms, MAIN, other)


def _groups(tests: Sequence[st.Compared], digits: int = 3) -> str:
    return "; ".join(f"{c.group}: {c.text(digits)}" for c in tests)


def _others(run: Run) -> list[str]:
    return [a for a in run.algorithms if a != MAIN] if MAIN in run.algorithms else []


def _na(finding: str, why: str) -> list[Result]:
    return [Result(finding, why, st.Verdict(st.NA, why))]


def _more_than(run, values, finding, what, opposite, sign, digits=3, f2_based=True):
    """A direction row per comparison algorithm: SPANN's `values` (A, T, S) significantly on the
    side `sign` of the other's (other - SPANN has sign `sign`), in every architecture."""
    fixed = run_fixed_f2(run) if f2_based else ()
    out = []
    for other in _others(run):
        name = f"{finding}, SPANN vs {other}"
        tests = _by_architecture(run, values, other)
        if other in fixed:
            why = f"{other} cannot vary f2 in this run (one value on every front): by construction"
            out.append(Result(name, _groups(tests, digits), st.Verdict(st.NA, why)))
            continue
        verdict = st.direction(tests, sign, what, opposite)
        out.append(
            Result(name, _groups(tests, digits), verdict, tuple(tests), (sign, what, opposite))
        )
    return out


def judge_bound(run: Run, sweep: Sequence[Run]) -> list[Result]:
    finding = "non-dominated set <= H + 1"
    if run.history is None or MAIN not in run.algorithms:
        return _na(finding, "needs the run's history and SPANN")
    bound = run.num_hidden + 1
    size = front_genomes(run.history["front_distance"][:, run.algorithms.index(MAIN)])
    over = size > bound
    measured = (
        f"SPANN's non-dominated set, genomes: largest {int(size.max())} (bound {bound}, "
        f"population {run.population}); above the bound in {int(over.sum())} of {over.size} "
        f"(kept generation, experiment) pairs; mean at the end {size[-1].mean():.1f}"
    )
    verdict = st.Verdict("passes") if not over.any() else st.Verdict("fails", f"{over.mean():.1%}")
    return [Result(finding, measured, verdict)]


def judge_population(run: Run, sweep: Sequence[Run]) -> list[Result]:
    finding = "population size"
    thirty = THESIS_DESIGN["population"]
    pops = [r.population for r in sweep]
    if not sweep:
        return _na(finding, "needs a population sweep (--population-sweep)")
    if thirty not in pops or max(pops) <= thirty:
        return _na(finding, "needs a sweep with population 30 and a larger one")
    base = sweep[pops.index(thirty)]
    if MAIN not in base.algorithms:
        return _na(finding, "needs SPANN in the sweep")
    a = base.algorithms.index(MAIN)
    x1 = base.best_f1[a].ravel()
    tests = {
        r.population: st.Compared(
            "pooled", f"population {thirty}", f"population {r.population}", x1, r.best_f1[a].ravel()
        )
        for r in sweep
        if r is not base
    }
    verdict = st.band([tests[max(pops)]], [-np.inf], [MARGIN * float(np.nanmean(x1))])
    measured = "; ".join(c.text() for c in tests.values()) + (
        f" [`{Path(base.path).parent}`: populations {', '.join(map(str, pops))}, "
        f"{len(base.architectures)} architectures x {len(base.seeds)} seeds, "
        f"{base.generations} generations, {base.steps} steps]"
    )
    return [Result(finding, measured, verdict)]


def judge_cost(run: Run, sweep: Sequence[Run]) -> list[Result]:
    if run.history is None:
        return _na("evaluations per controller", "needs the run's history")
    h = run.history
    spent = evaluations_spent(h["num_survivors"], run.population)
    cost = spent / np.maximum(distinct_counts(h["front_hidden"][-1]), 1)
    return _more_than(run, cost, "evaluations per controller", "SPANN cheaper", "dearer", +1, 4)


def judge_good_enough(run: Run, sweep: Sequence[Run]) -> list[Result]:
    f1, which = run.claim_f1()
    out = []
    for other in _others(run):
        tests = _by_architecture(run, f1, other)
        # D = other - SPANN: SPANN good enough where D < MARGIN x the other's mean
        high = [MARGIN * float(np.nanmean(c.x2)) for c in tests]
        verdict = st.band(tests, [-np.inf] * len(tests), high)
        measured = f"{which} f1: " + _groups(tests)
        out.append(Result(f"best f1, SPANN vs {other}", measured, verdict, tuple(tests)))
    return out


def judge_controllers(run: Run, sweep: Sequence[Run]) -> list[Result]:
    if run.front_f2 is None:
        return _na("controllers per run", "needs the final fronts")
    delivered = distinct_counts(run.front_f2)
    return _more_than(run, delivered, "controllers per run", "SPANN more", "fewer", -1)


def judge_diversity(run: Run, sweep: Sequence[Run]) -> list[Result]:
    finding = "diversity on the front, SPANN vs sde"
    if run.history is None or "sde" not in run.algorithms or MAIN not in run.algorithms:
        return _na(finding, "needs the run's history, SPANN and SDE")
    h = run.history
    kept = len(h.get("front_generation", h["front_hidden"]))
    diversity = distinct_counts(h["front_hidden"]).mean(axis=0)
    rows = _more_than(run, diversity, "diversity on the front", "SPANN more diverse", "less", -1)
    row = [r for r in rows if r.finding == finding][0]
    return [row._replace(measured=f"over {kept} kept generations: {row.measured}")]


def judge_rates(run: Run, sweep: Sequence[Run]) -> list[Result]:
    finding = "rates still adapting"
    h = run.history
    if h is None or "bound_delta" not in h:
        return _na(finding, "needs the run's history with bound_delta")
    algs = [a for a in run.algorithms if a in SELF_ADAPTIVE]
    if not algs:
        return _na(finding, "no self-adaptive algorithm in this run")
    g, short = window(h["generation"])
    if short is not None:
        return [Result(finding, short.reason, short)]
    adapting = rates_adapting(h, run.algorithms, g)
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
    measured = (
        f"generations {h['generation'][g]} to {h['generation'][-1]}: "
        + "; ".join(parts)
        + f"; both adapting in {both.mean():.0%} of experiments"
    )
    return [
        Result(finding, measured, st.share(float(both.mean()), ADAPTING_SHARE, "both adapting"))
    ]


def judge_convergence(run: Run, sweep: Sequence[Run]) -> list[Result]:
    finding = "1000 generations converge"
    if run.history is None:
        return _na(finding, "needs the run's history")
    if run.partial:
        why = (
            f"a partial run (generation {run.generations} of {run.planned}) has no last generations"
        )
        return _na(finding, why)
    gens = run.history["generation"]
    g, short = window(gens)
    if short is not None:
        return [Result(finding, short.reason, short)]
    gain = convergence_gain(run.history["best_distance"], g)
    converged = gain < CONVERGED_GAIN
    per_alg = ", ".join(f"{alg} {converged[a].mean():.0%}" for a, alg in enumerate(run.algorithms))
    measured = (
        f"best f1's gain from generation {gens[g]} to {gens[-1]}: median {np.median(gain):.1%}, "
        f"largest {np.max(gain):.1%}; converged: {per_alg}"
    )
    verdict = st.share(float(converged.mean()), CONVERGED_SHARE, "converged")
    return [Result(finding, measured, verdict)]


# ----------------------------------------------------------------------------- the claims

_COST = (
    f"{EC2004}: 'evolving controllers using the proposed algorithm incurs significantly less "
    "computational cost when compared to a self-adaptive weighted sum EMO algorithm, a "
    "self-adaptive single-objective evolutionary algorithm (EA) and a hand-tuned Pareto EMO "
    "algorithm'; its contribution: 'sufficiently good controllers with different locomotion "
    "capabilities in a single run, thereby reducing the evolutionary computational cost'."
)

SANITY = (
    Claim(
        "bound",
        "non-dominated set <= H + 1",
        f"{THESIS} §3.5 (p. 51): minimising the hidden units 'imposes an upper bound on the "
        "possible number of non-dominated solutions that can exist in the population'; 'this "
        "upper bound is simply the maximum number of hidden units allowed + 1'.",
        "Genomes on SPANN's non-dominated set, clones included, in every kept generation. With "
        "f2 a whole number from 0 to H this follows from the definitions (clones aside), so it "
        "checks the bookkeeping, not the thesis: passes or fails, outside the verdicts.",
        False,
        judge_bound,
    ),
)

CLAIMS = (
    Claim(
        "population",
        "population size",
        f"{THESIS} §3.5 (p. 51): 'preliminary experiments have shown that a large population "
        "size was not essential for evolving successful locomotion controllers'.",
        "(ours) SPANN's best f1 at the sweep's largest population not more than "
        f"{MARGIN:.0%} of population 30's mean above it (95% interval), at equal generations, "
        "paired over (architecture, seed).",
        True,
        judge_population,
    ),
    Claim(
        "cost",
        "evaluations per controller",
        _COST,
        "A run's evaluations spent divided by the controllers it delivers (distinct hidden-unit "
        "counts on its final non-dominated set, the same definition for every algorithm). What "
        "follows from the definition: the evaluations spent differ only by the survivors kept, "
        "so the row weighs the controllers row by that saving. Tested: SPANN's significantly "
        "lower in every architecture.",
        True,
        judge_cost,
    ),
    Claim(
        "good_enough",
        "best f1",
        f"{EC2004}: 'sufficiently good controllers'.",
        f"(ours) SPANN's best f1 not more than {MARGIN:.0%} of the other's mean below it (95% "
        "interval), in every architecture; on the replayed f1 where the run's device is not "
        "batch-invariant (a best genome replayed alone misses its recorded f1).",
        True,
        judge_good_enough,
    ),
    Claim(
        "controllers",
        "controllers per run",
        f"{EC2004}: 'controllers with different locomotion capabilities in a single run'.",
        "Significantly more distinct hidden-unit counts on SPANN's final non-dominated set of "
        "(f1, f2) than on the other algorithm's, in every architecture (the same definition for "
        "every algorithm, whatever it optimises).",
        True,
        judge_controllers,
    ),
    Claim(
        "diversity",
        "diversity on the front",
        f"{EC2004}: 'genetic diversity was being maintained naturally by virtue of the "
        "system's inherent multi-objectivity'.",
        "Measured on the genes evoloco's history records per genome, the hidden-unit switches: "
        "distinct hidden-unit counts on the non-dominated set, averaged over the generations "
        "the run kept (`run.fronts_every`). Tested: significantly more for SPANN than for the "
        "same self-adaptive DE on f1 alone (SDE), in every architecture.",
        True,
        judge_diversity,
    ),
    Claim(
        "rates",
        "rates still adapting",
        f"{THESIS} §3.4 (Table 3.3): delta and eta in the genome allow 'for the self-adaptation "
        "of crossover and mutation rates during optimization'.",
        "(ours) A rate still adapts in an experiment if, at the end, less than its whole "
        f"population sits at the repair's bound and its population mean moved at least "
        f"{RATE_MOVES} over the last {LAST_SHARE:.0%} of the generations (at least "
        f"{st.MIN_WINDOW} generations, else n/a); agrees if both rates do in "
        f"{ADAPTING_SHARE:.0%} of the self-adaptive experiments.",
        True,
        judge_rates,
    ),
    Claim(
        "convergence",
        "1000 generations converge",
        f"{THESIS} §3.5 (p. 51): 1000 generations, 'to ensure that the evolutionary "
        "optimization has been given enough time to converge to a reasonably optimal solution'.",
        f"(ours) Best f1 grew by less than {CONVERGED_GAIN:.0%} over the last {LAST_SHARE:.0%} "
        f"of the generations (at least {st.MIN_WINDOW} generations, else n/a) in "
        f"{CONVERGED_SHARE:.0%} of the experiments; n/a on a partial run.",
        True,
        judge_convergence,
    ),
)


def scale(run: Run, claim: Claim, sweep: Sequence[Run]) -> str:
    """'' where the evidence is of the thesis design; else what it is, for the verdict's mark."""
    if not claim.about_design:
        return ""
    if claim.key == "population":
        if not sweep:
            return ""
        s = sweep[0]
        if s.generations >= THESIS_DESIGN["generations"] and s.steps == THESIS_DESIGN["steps"]:
            return ""
        return f"small sweep: {s.generations} generations of {s.steps} steps"
    if run.is_thesis_design():
        return ""
    return "partial run" if run.partial else "small run"


def evaluate(run: Run, sweep: Sequence[Run] = (), claims=CLAIMS) -> list[Row]:
    """Every claim's rows on `run` (and the population sweep)."""
    return [
        Row(claim, result, scale(run, claim, sweep))
        for claim in claims
        for result in claim.judge(run, sweep)
    ]


def holm_verdicts(rows: Sequence[Row]) -> list[st.Verdict | None]:
    """Each direction row judged again with Holm's correction over every direction test of
    `rows` (family-wise alpha 0.05); None for the rows that are not direction tests."""
    ps = [c.test.p for r in rows if r.result.direction for c in r.result.tests]
    flags = iter(st.holm(ps, st.ALPHA)) if ps else iter(())
    out = []
    for r in rows:
        if r.result.direction is None:
            out.append(None)
            continue
        sig = [bool(next(flags)) for _ in r.result.tests]
        out.append(st.direction(r.result.tests, *r.result.direction, significant=sig))
    return out


def untested(run: Run) -> list[str]:
    """Claims with no test here, and why (with what the run shows where it bears on them)."""
    out = [
        f"{EC2004}: 'self-adaptation was found to be highly beneficial in reducing redundancy'. "
        "The abstract does not define redundancy, and evoloco measures none.",
        "Evaluations until a run's best f1 first reached 90% of its own final best f1 "
        "(comparisons.md's cost table) is evoloco's metric, not the paper's, and it rewards a "
        "run that stops improving early: it is a table of the report, not a test of the claim.",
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
