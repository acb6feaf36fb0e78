"""The comparison tables of a study and the statements of the related papers, from its results.

The input is a run's metrics (evoloco.findings.metrics.RunMetrics, from `metrics.run_metrics`:
best f1, hidden units, front size, distinct H, evaluations, collapses, hypervolume, each (A, T,
S)); no I/O here. Every test is the paired t-test of thesis equation 3.3 (`evoloco.stats`) over
the seeds, which pair up across experiments; t > 0 (mean of X1 - X2 > 0, X2 lower) is
bracketed; * and ** mark |t| above
the two-tailed critical values at alpha 0.05 and 0.01 for df = N - 1.

Tables (`comparison_tables`): architectures against NNType0 per algorithm (the chapter's own
test, section 3.5.1); SPANN against each comparison algorithm per architecture on best f1; the
f2 side (mean +- sd); the cost side with SPANN against each comparison algorithm (every other
algorithm of the study, evosax strategies and the NSGA-II and GDE3 baselines included); SPANN
against each on the final hypervolume. Under each table: the count of significant tests against
the count expected by chance, with Holm's correction, and a caveat where df < 3. The claims of
the sources are judged by evoloco.findings, not here.

Each table has a Markdown form ("mean ± sd", bracketed |t|, marks) and a CSV form of numbers: the
labels, then n, mean, sd (of the row's own non-NaN values), t (signed, D = X1 - X2), df and the
two-tailed p of scipy's t distribution at that df (NaN for the baseline row, which is not tested).
"""

import csv
import io
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from evoloco import stats
from evoloco.findings import runs
from evoloco.findings import statistics as st
from evoloco.findings.metrics import RunMetrics
from evoloco.findings.statistics import paired

BASELINE_ARCH, MAIN_ALGORITHM = runs.BASE_ARCH, runs.MAIN


class Table(NamedTuple):
    """One table: a file stem, a title, the Markdown header and rows (text cells, "mean ± sd"),
    notes under it, and the same rows as numbers for the CSV (`data_columns`, `data`)."""

    name: str
    title: str
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    notes: tuple[str, ...] = ()
    data_columns: tuple[str, ...] = ()
    data: tuple[tuple[str | int | float, ...], ...] = ()

    def markdown(self) -> str:
        lines = [f"### {self.title}", "", "| " + " | ".join(self.columns) + " |"]
        lines.append("|" + "---|" * len(self.columns))
        lines += ["| " + " | ".join(row) + " |" for row in self.rows]
        if self.notes:
            lines += [""] + list(self.notes)
        return "\n".join(lines) + "\n"

    def csv(self) -> str:
        """The numeric rows: labels as text, every other cell a number ("nan" where none)."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.data_columns)
        writer.writerows(self.data)
        return out.getvalue()


# ----------------------------------------------------------------------------- formatting


def _legend(sizes: set[int], x1: str, x2: str, ps: Sequence[float] = ()) -> tuple[str, ...]:
    """The critical values of each N, what D is, and, for the table's tests (two-tailed p `ps`),
    the count expected by chance with Holm's correction and a caveat for df < 3."""
    lines = tuple(
        f"N = {n}, df = {n - 1}: * |t| > {stats.critical_value(n, 0.05):.3f} (alpha 0.05), "
        f"** |t| > {stats.critical_value(n, 0.01):.3f} (alpha 0.01), two-tailed."
        for n in sorted(sizes)
        if n >= 2
    )
    note = (
        f"t of thesis equation 3.3 with D = {x1} - {x2}; a bracketed t: {x2} has the lower mean. "
        "The CSV gives t signed, with its df and two-tailed p."
    )
    extra = (st.chance_line(ps, "tests of this table"),) if len(ps) else ()
    caveat = st.few_df_line(sorted(sizes))
    return lines + (note,) + extra + ((caveat,) if caveat else ())


# ----------------------------------------------------------------------------- tables

TEST_COLUMNS = ("n", "mean", "sd", "t", "df", "p")  # the CSV's numbers of a tested row


def _against_baseline(
    values: np.ndarray, groups: Sequence[str], members: Sequence[str], base: int, digits: int
) -> tuple[list[tuple[str, ...]], list[tuple], set[int]]:
    """Every member tested against member `base` within each group. values: (groups, members,
    seeds). Returns the Markdown rows (group, member, mean ± sd, t, mark), the numeric rows
    (group, member, n, mean, sd, t, df, p; t, df, p NaN for the baseline) and the sample sizes
    the tests used."""
    rows, data, sizes = [], [], set()
    ps = []
    for g, group in enumerate(groups):
        for i, member in enumerate(members):
            cell = st.mean_sd(values[g, i], digits)
            summary = st.summary(values[g, i])
            if i == base:
                rows.append((group, member, cell, "—", ""))
                data.append((group, member, *summary, *(float("nan"),) * 3))
                continue
            test = paired(values[g, base], values[g, i])
            sizes.add(test.n)
            ps.append(test.p)
            rows.append((group, member, cell, test.text, test.mark))
            data.append((group, member, *summary, test.t, test.df, test.p))
    return rows, data, sizes, ps


def architecture_table(m: RunMetrics, digits: int = 4) -> Table | None:
    """Every architecture against NNType0 within each algorithm, on best f1 (chapter 3.5.1)."""
    if BASELINE_ARCH not in m.architectures:
        return None
    b = m.architectures.index(BASELINE_ARCH)
    rows, data, sizes, ps = _against_baseline(m.best_f1, m.algorithms, m.architectures, b, digits)
    return Table(
        "f1_architectures",
        f"Best f1 (m): each architecture against {BASELINE_ARCH}, per algorithm",
        ("algorithm", "architecture", "best f1 (mean ± sd)", f"t vs {BASELINE_ARCH}", "sig."),
        tuple(rows),
        _legend(sizes, BASELINE_ARCH, "architecture", ps),
        ("algorithm", "architecture") + TEST_COLUMNS,
        tuple(data),
    )


def _against_main(m: RunMetrics, values: np.ndarray, what: str, name: str, digits: int):
    """SPANN against every other algorithm of the study (evosax strategies too), per
    architecture; None without SPANN or without another algorithm."""
    if MAIN_ALGORITHM not in m.algorithms or len(m.algorithms) < 2:
        return None
    s = m.algorithms.index(MAIN_ALGORITHM)
    by_architecture = np.swapaxes(values, 0, 1)  # (T, A, S)
    rows, data, sizes, ps = _against_baseline(
        by_architecture, m.architectures, m.algorithms, s, digits
    )
    return Table(
        name,
        f"{what}: SPANN against each comparison algorithm, per architecture",
        ("architecture", "algorithm", f"{what} (mean ± sd)", "t vs spann", "sig."),
        tuple(rows),
        _legend(sizes, MAIN_ALGORITHM, "algorithm", ps),
        ("architecture", "algorithm") + TEST_COLUMNS,
        tuple(data),
    )


def algorithm_table(m: RunMetrics, digits: int = 4) -> Table | None:
    """SPANN against each comparison algorithm within each architecture, on best f1."""
    return _against_main(m, m.best_f1, "best f1 (m)", "f1_algorithms", digits)


def cost_table(m: RunMetrics) -> Table | None:
    """Evaluations to 90% of the final best f1: SPANN against each comparison algorithm."""
    table = _against_main(
        m, m.evaluations, "evaluations to 90% of final best f1", "cost_algorithms", 0
    )
    if table is None:
        return None
    note = (
        "Evaluations: the initial population plus the children of every generation up to the "
        "first one whose best f1 reached 90% of the run's own final best f1 (survivors are not "
        "evaluated again); runs with a final best f1 <= 0 are left out."
    )
    return table._replace(notes=table.notes + (note,))


def _reference_text(reference: tuple[float, float] | None) -> str:
    if reference is None:
        return "the run's reference point"
    return f"the reference point f1 = {reference[0]:g} m, f2 = {reference[1]:g} hidden units"


def hypervolume_table(m: RunMetrics) -> Table | None:
    """Final hypervolume of (f1, f2): SPANN against each comparison algorithm."""
    if m.hypervolume is None:
        return None
    table = _against_main(m, m.hypervolume, "final hypervolume", "hypervolume_algorithms", 4)
    if table is None:
        return None
    bound = _reference_text(m.hypervolume_reference)
    note = (
        "Hypervolume: the area (m x hidden units) of the final population's (f1, f2) points "
        f"dominate, f1 maximised and f2 minimised, bounded by {bound}; plots/hypervolume.png "
        "and tables/hypervolume_generations.csv give it over the generations."
    )
    if m.fixed_f2:
        note += (
            f" Caveat: {', '.join(m.fixed_f2)} cannot vary f2 in this run (one value on every "
            "front), so its hypervolume differs from SPANN's by construction, not by search."
        )
    return table._replace(notes=table.notes + (note,))


def hypervolume_generations(
    hypervolume: np.ndarray,
    generation: np.ndarray,
    algorithms: Sequence[str],
    architectures: Sequence[str],
    reference: tuple[float, float] | None = None,
) -> Table:
    """The hypervolume over the generations, per algorithm and architecture, over the seeds.

    Args:
      hypervolume: (G, A, T, S), NaN where unrecorded (generations of an older checkpoint).
      generation: (G,).
    Returns:
      a Table for its CSV: algorithm, architecture, generation, n, mean, sd, min, max and the
      reference point's f1 and f2 on every row.
    """
    hv = np.asarray(hypervolume, np.float64)
    ref = (float("nan"),) * 2 if reference is None else tuple(float(r) for r in reference)
    data = []
    for a, alg in enumerate(algorithms):
        for t, arch in enumerate(architectures):
            for g, gen in enumerate(np.asarray(generation)):
                x = hv[g, a, t]
                n, mean, sd = st.summary(x)
                finite = x[~np.isnan(x)]
                low, high = (finite.min(), finite.max()) if finite.size else (np.nan, np.nan)
                data.append((alg, arch, int(gen), n, mean, sd, float(low), float(high), *ref))
    return Table(
        "hypervolume_generations",
        "Hypervolume over the generations (mean, sd, min, max over the seeds)",
        (),
        (),
        (f"Bounded by {_reference_text(reference)}.",),
        (
            "algorithm",
            "architecture",
            "generation",
            "n",
            "mean",
            "sd",
            "min",
            "max",
            "reference_f1",
            "reference_f2",
        ),
        tuple(data),
    )


F2_METRICS = (
    ("hidden units of best", "best_hidden"),
    ("front size", "front_size"),
    ("distinct H", "distinct_hidden"),
)


def f2_table(m: RunMetrics) -> Table:
    """The f2 side, per algorithm and architecture, mean ± sd over the seeds."""
    rows, data = [], []
    for a, alg in enumerate(m.algorithms):
        for t, arch in enumerate(m.architectures):
            values = [getattr(m, field)[a, t] for _, field in F2_METRICS]
            rows.append((alg, arch, *(st.mean_sd(v, 2) for v in values)))
            summaries = [st.summary(v) for v in values]
            data.append((alg, arch, *(x for _, *mean_sd in summaries for x in mean_sd)))
    return Table(
        "f2",
        "f2: hidden units of the best controller, final non-dominated set (mean ± sd over seeds)",
        ("algorithm", "architecture") + tuple(label for label, _ in F2_METRICS),
        tuple(rows),
        (
            "Front size: genomes on the final non-dominated set; distinct H: distinct hidden-unit "
            "counts among them (controllers of different sizes from one run; with two objectives "
            "also the front's distinct (f1, f2) points, so the difference counts clones).",
        ),
        ("algorithm", "architecture")
        + tuple(f"{field}_{s}" for _, field in F2_METRICS for s in ("mean", "sd")),
        tuple(data),
    )


def _collapses(generations: np.ndarray, seeds: Sequence[int]) -> str:
    """'2 of 10 (seed 3 at 12, seed 7 at 40)' from collapse generations (S,)."""
    hit = [(s, int(g)) for s, g in zip(seeds, generations, strict=True) if g > 0]
    where = ", ".join(f"seed {s} at {g}" for s, g in hit)
    return f"{len(hit)} of {len(seeds)}" + (f" ({where})" if hit else "")


def rates_table(m: RunMetrics) -> Table | None:
    """Self-adapted rates: the experiments whose delta or eta collapsed, and when."""
    if m.delta_collapse is None or m.eta_collapse is None:
        return None
    rows = tuple(
        (
            alg,
            arch,
            _collapses(m.delta_collapse[a, t], m.seeds),
            _collapses(m.eta_collapse[a, t], m.seeds),
        )
        for a, alg in enumerate(m.algorithms)
        for t, arch in enumerate(m.architectures)
        if np.isfinite(m.delta_collapse[a, t]).all()
    )
    if not rows:
        return None
    data = tuple(
        (alg, arch, seed, int(m.delta_collapse[a, t, s]), int(m.eta_collapse[a, t, s]))
        for a, alg in enumerate(m.algorithms)
        for t, arch in enumerate(m.architectures)
        if np.isfinite(m.delta_collapse[a, t]).all()
        for s, seed in enumerate(m.seeds)
    )
    return Table(
        "rates",
        "Self-adapted rates: experiments whose rates collapsed, at which generation",
        ("algorithm", "architecture", "delta collapsed", "eta collapsed"),
        rows,
        (
            "A rate has collapsed at the first generation in which every genome of the "
            "population has it below 1e-3 (study.LOW_RATE): crossover down to the one forced "
            "column, or mutation as good as off (docs/self_adaptation.md). plots/rates.png "
            "shows the rates over the generations.",
        ),
        ("algorithm", "architecture", "seed", "delta_collapsed_at", "eta_collapsed_at"),
        data,
    )


def comparison_tables(m: RunMetrics) -> list[Table]:
    """Every table that the study's axes allow, in report order."""
    tables = [
        architecture_table(m),
        algorithm_table(m),
        f2_table(m),
        cost_table(m),
        rates_table(m),
        hypervolume_table(m),
    ]
    return [t for t in tables if t is not None]
