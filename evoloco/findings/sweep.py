"""`evoloco report SWEEP_DIR`: one table and one plot across a sweep's points.

    write_report(parent)  SWEEP_DIR/summary.md (the table, with a link to every plot: the
                          sweep's and each point's), tables/sweep.csv, plots/sweep.png

Per point (a run directory of the sweep, finished or stopped), algorithm and architecture: the
final best f1's mean over the seeds with its 95% t-interval (scipy's t, df = seeds - 1). A point
with no results yet is listed as such; a stopped point is marked partial. Reads what the points
hold; simulates nothing (each point's own report is `evoloco report SWEEP_DIR/POINT`).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from evoloco import rundir, stats
from evoloco.findings import statistics as st

TABLE = "sweep.csv"
PLOT = "sweep.png"
COLUMNS = (
    "point",
    "algorithm",
    "architecture",
    "generation",
    "partial",
    "n",
    "mean",
    "low",
    "high",
)


def _interval(x: np.ndarray) -> tuple[int, float, float, float]:
    """(n, mean, low, high) of the mean of x's finite values, its 95% t-interval."""
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    d = stats.difference_ci(np.zeros_like(x), x)
    return d.n, d.mean, d.low, d.high


def sweep_rows(parent: Path) -> tuple[list[tuple], list[str]]:
    """The table's rows (COLUMNS) and the points with nothing to read yet."""
    rows, empty = [], []
    for label in rundir.sweep_points(parent):
        try:
            res = rundir.load_results(parent / label)
        except rundir.RunDirError as err:
            empty.append(f"{label} ({err})")
            continue
        final, gen = res.final_best(), int(res.history["generation"][-1])
        for a, alg in enumerate(res.algorithms):
            for t, arch in enumerate(res.architectures):
                rows.append((label, alg, arch, gen, res.partial, *_interval(final[a, t])))
    return rows, empty


def _csv(rows: list[tuple]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    writer.writerows(rows)
    return out.getvalue()


def _markdown(parent: Path, rows: list[tuple], empty: list[str], plotted: bool) -> str:
    lines = [
        f"## Sweep `{parent.name}`: final best f1 across its points",
        "",
        "Mean over the seeds with its 95% t-interval (df = seeds - 1); partial: a stopped "
        "point, read from its checkpoint. Numbers: tables/sweep.csv.",
        "",
        "| point | algorithm | architecture | generation | best f1 (m), mean [95% CI] | seeds |",
        "|---|---|---|---|---|---|",
    ]
    for label, alg, arch, gen, partial, n, mean, low, high in rows:
        where = f"{gen} (partial)" if partial else str(gen)
        lines.append(
            f"| {label} | {alg} | {arch} | {where} | {mean:.4f} [{low:.4f}, {high:.4f}] | {n} |"
        )
    caveat = st.few_df_line(sorted({r[5] for r in rows}))
    lines += ([""] + [caveat]) if caveat else []
    if empty:
        lines += ["", "No results yet: " + "; ".join(empty) + "."]
    lines += ["", "Plots:", ""]
    if plotted:
        lines.append(f"- [{rundir.PLOTS}/{PLOT}]({rundir.PLOTS}/{PLOT}): the table, drawn")
    for label in rundir.sweep_points(parent):
        for png in sorted((parent / label / rundir.PLOTS).glob("*.png")):
            rel = png.relative_to(parent).as_posix()
            lines.append(f"- [{rel}]({rel})")
    return "\n".join(lines) + "\n"


def plot(rows: list[tuple], path: Path) -> Path:
    """One panel per algorithm: mean and 95% interval per point, one line per architecture."""
    import matplotlib  # optional heavy dependency: only the plots need it

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    algs = list(dict.fromkeys(r[1] for r in rows))
    archs = list(dict.fromkeys(r[2] for r in rows))
    points = list(dict.fromkeys(r[0] for r in rows))
    fig, axes = plt.subplots(
        1, len(algs), figsize=(4.8 * len(algs), 3.6), dpi=100, squeeze=False, sharey=True,
        layout="constrained",
    )  # fmt: skip
    for a, alg in enumerate(algs):
        ax = axes[0, a]
        for t, arch in enumerate(archs):
            mine = [r for r in rows if r[1] == alg and r[2] == arch]
            x = np.array([points.index(r[0]) for r in mine]) + (t - len(archs) / 2) * 0.05
            mean = np.array([r[6] for r in mine])
            err = np.nan_to_num(
                np.array([[r[6] - r[7] for r in mine], [r[8] - r[6] for r in mine]])
            )
            ax.errorbar(x, mean, yerr=err, marker="o", capsize=3, lw=1.2, label=arch)
        ax.set_xticks(range(len(points)), points, rotation=20, fontsize="small")
        ax.set_title(alg)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("final best f1 (m), mean and 95% CI")
    axes[0, -1].legend(fontsize="small")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_report(parent: Path, plots: bool = True) -> list[Path]:
    """summary.md, tables/sweep.csv and (with plots) plots/sweep.png in the sweep's directory."""
    parent = Path(parent)
    rundir.check_writable(parent)
    rows, empty = sweep_rows(parent)
    if not rows:
        raise rundir.RunDirError(
            f"no point of the sweep {parent} has results yet: " + "; ".join(empty)
        )
    written = []
    (parent / "tables").mkdir(exist_ok=True)
    rundir.write_text(parent / "tables" / TABLE, _csv(rows))
    written.append(parent / "tables" / TABLE)
    if plots:
        (parent / rundir.PLOTS).mkdir(exist_ok=True)
        written.append(plot(rows, parent / rundir.PLOTS / PLOT))
    rundir.write_text(parent / rundir.SUMMARY, _markdown(parent, rows, empty, plots))
    written.append(parent / rundir.SUMMARY)
    return written
