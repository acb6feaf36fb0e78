"""The statistics of the findings: paired tests of thesis equation 3.3 over the seeds, intervals,
Holm's correction for many tests, and the verdict words.

Every test is two-tailed: significant at alpha 0.05 exactly where the difference's 95% interval
excludes 0. A verdict is one of VERDICTS, with its reason:
- agrees: the claim holds by its row's test (a direction in every group, or an interval inside a
  margin);
- disagrees: the test goes against it (significant the other way in a group, or the interval
  wholly outside the margin);
- inconclusive: neither, naming the groups and the smallest difference their seeds could detect;
- n/a: the run cannot test it (what is missing is named, e.g. a window shorter than MIN_WINDOW
  generations).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from evoloco import stats

ALPHA, ALPHA_STRICT = stats.ALPHAS
POWER = 0.8  # the power at which the smallest detectable difference is given
MIN_WINDOW = 5  # generations: a "last generations" window shorter than this gives n/a
FEW_DF = 3  # df below this: the test is named as nearly powerless

AGREES, DISAGREES, INCONCLUSIVE, NA = "agrees", "disagrees", "inconclusive", "n/a"
VERDICTS = (AGREES, DISAGREES, INCONCLUSIVE, NA)


class Verdict(NamedTuple):
    """One of VERDICTS and why ("" for agrees)."""

    word: str
    reason: str = ""

    @property
    def text(self) -> str:
        return f"{self.word}: {self.reason}" if self.reason else self.word


def summary(x: np.ndarray) -> tuple[int, float, float]:
    """(n, mean, sample sd) of the non-NaN values of x; NaN where there are too few."""
    x = np.asarray(x, np.float64)
    x = x[~np.isnan(x)]
    mean = float(np.mean(x)) if x.size else float("nan")
    sd = float(np.std(x, ddof=1)) if x.size > 1 else float("nan")
    return int(x.size), mean, sd


def mean_sd(x: np.ndarray, digits: int) -> str:
    """'0.0343 ± 0.0019' over the non-NaN values; '0.0343 ± -' for one; '-' for none."""
    n, mean, sd = summary(x)
    if n == 0:
        return "-"
    return f"{mean:.{digits}f} ± {sd:.{digits}f}" if n > 1 else f"{mean:.{digits}f} ± -"


class Test(NamedTuple):
    """One paired test of X1 against X2 over the seeds: t of equation 3.3 (D = X1 - X2)."""

    t: float
    n: int
    mark: str  # '*', '**' or ''

    @property
    def text(self) -> str:
        return stats.format_t(self.t) if self.n >= 2 else "-"

    @property
    def df(self) -> float:
        return float(self.n - 1) if self.n >= 2 else float("nan")

    @property
    def p(self) -> float:
        return stats.p_value(self.t, self.n)


def paired(x1: np.ndarray, x2: np.ndarray) -> Test:
    """Equation 3.3 on the seeds both groups have a value for (NaN pairs are left out)."""
    x1, x2 = np.asarray(x1, np.float64), np.asarray(x2, np.float64)
    both = ~np.isnan(x1) & ~np.isnan(x2)
    n = int(both.sum())
    if n < 2:
        return Test(float("nan"), n, "")
    t = float(stats.paired_ttest(x1[both], x2[both]))
    return Test(t, n, stats.significance(t, n))


def chapter_outcome(test: Test) -> str:
    """The chapter's two-tailed outcome (section 3.5.1) of one paired test."""
    if test.n < 2:
        return "not tested (fewer than 2 paired seeds)"
    if test.mark == "**":
        return "different at alpha 0.01"
    if test.mark == "*":
        return "different at alpha 0.05, not at 0.01"
    return "not significantly different"


def holm(p: Sequence[float], alpha: float = ALPHA) -> np.ndarray:
    """Holm's step-down correction: which of the hypotheses with p-values `p` (m,) are rejected
    at family-wise error `alpha`. The k-th smallest p is compared with alpha / (m - k + 1) and the
    steps stop at the first that fails. A NaN p (no test) is never rejected and not counted in m.
    -> bool (m,)."""
    p = np.asarray(p, np.float64)
    out = np.zeros(p.shape, bool)
    tested = np.flatnonzero(~np.isnan(p))
    m = len(tested)
    for k, i in enumerate(tested[np.argsort(p[tested], kind="stable")]):
        if p[i] > alpha / (m - k):
            break
        out[i] = True
    return out


def chance_line(p: Sequence[float], what: str, alpha: float = ALPHA) -> str:
    """'k of m tests significant at alpha 0.05 (about m x alpha expected by chance alone when
    nothing differs); h after Holm's correction' for the p-values `p` of one family."""
    p = np.asarray(p, np.float64)
    tested = p[~np.isnan(p)]
    m, k, h = len(tested), int(np.sum(tested < alpha)), int(holm(p, alpha).sum())
    return (
        f"{k} of {m} {what} significant at alpha {alpha:g}, where about {m * alpha:.1f} would be "
        f"by chance alone if nothing differed; {h} after Holm's correction for the {m} "
        f"(family-wise alpha {alpha:g})."
    )


def few_df_line(sizes: Sequence[int]) -> str:
    """A caveat for tests with df < FEW_DF (or none possible), "" if there are none."""
    small = sorted({n for n in sizes if n - 1 < FEW_DF})
    if not small:
        return ""
    parts = []
    for n in small:
        if n < 2:
            parts.append(f"N = {n}: no paired t-test (it needs at least 2 seeds)")
        else:
            crit = stats.critical_value(n, ALPHA)
            parts.append(f"N = {n}, df = {n - 1}: significant only where |t| > {crit:.3f}")
    return (
        f"Caveat: {'; '.join(parts)}. With df < {FEW_DF} a test detects only very large "
        "differences, and its interval is wide; read such rows as descriptions, not tests."
    )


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
    def test(self) -> Test:
        return paired(self.x1, self.x2)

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
    b = list(members).index(base)
    return [
        Compared(group, base, member, values[g, b], values[g, i])
        for g, group in enumerate(groups)
        for i, member in enumerate(members)
        if i != b and (within is None or member == within)
    ]


def direction(
    tests: Sequence[Compared],
    sign: int,
    what: str,
    opposite: str,
    significant: Sequence[bool] | None = None,
) -> Verdict:
    """The claim: other - base has sign `sign`, significantly, in every group. Significant: the
    95% interval excludes 0 (two-tailed alpha 0.05), or as `significant` says (Holm's).
    agrees if so in every group; disagrees if significant the other way in one; else
    inconclusive, naming the groups not significant and the smallest difference their seeds
    could have detected (power POWER)."""
    if not tests:
        return Verdict(NA, "no comparison in this run")
    if significant is None:
        significant = [c.diff.n >= 2 and (c.diff.low > 0 or c.diff.high < 0) for c in tests]
    wrong, unclear = [], []
    for c, sig in zip(tests, significant, strict=True):
        if not sig:
            unclear.append(f"{c.group} (n.s., detectable {c.detectable:.3g})")
        elif np.sign(c.diff.mean) != sign:
            wrong.append(c.group)
    if wrong:
        return Verdict(DISAGREES, f"significantly {opposite} in {', '.join(wrong)}")
    if unclear:
        return Verdict(INCONCLUSIVE, f"{what} not shown in {', '.join(unclear)}")
    return Verdict(AGREES)


def band(tests: Sequence[Compared], low: Sequence[float], high: Sequence[float]) -> Verdict:
    """The claim: other - base lies within (low, high) in every group, judged by the 95%
    interval: agrees if inside in every group, disagrees if wholly outside in one, else
    inconclusive naming the groups."""
    if not tests:
        return Verdict(NA, "no comparison in this run")
    where = [
        stats.within_margin(c.diff, lo, hi) for c, lo, hi in zip(tests, low, high, strict=True)
    ]
    outside = [c.group for c, w in zip(tests, where, strict=True) if w == "outside"]
    unclear = [c.group for c, w in zip(tests, where, strict=True) if w == "inconclusive"]
    if outside:
        return Verdict(DISAGREES, f"outside the margin in {', '.join(outside)}")
    if unclear:
        return Verdict(INCONCLUSIVE, f"the interval crosses the margin in {', '.join(unclear)}")
    return Verdict(AGREES)


def share(value: float, needed: float, what: str) -> Verdict:
    """agrees if `value` (a share of experiments) reaches `needed`, else disagrees."""
    if value >= needed:
        return Verdict(AGREES)
    return Verdict(DISAGREES, f"{what} in {value:.0%} (< {needed:.0%})")
