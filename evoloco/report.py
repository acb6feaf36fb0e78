"""Tables and plots from a saved run directory (read through evoloco.rundir, which has its layout).

    write_report(run_dir)   summary.md, ttest.md, comparisons.md, tables/*.csv, replayed.json,
                            gait.npz, plots/f1.png, plots/fronts.png, plots/rates.png,
                            plots/hypervolume.png, plots/gait.png
    summary_text(run_dir)   the algorithm x architecture table printed at the end of a run

What a report says can be reproduced: the best genome of every experiment is replayed alone (a
batch of one, the run's own physics), and summary.md gives the replayed f1 next to the f1 that
evolution recorded. They can differ where the physics rounds by batch position (MJX-JAX, and
contact dynamics amplify it); plain MuJoCo (impl "c") and MJX-Warp on the CPU simulate each world
on its own, so the sentence under the table names the cause by the run's implementation
(the backend's replay_note). The t-tests and the choice of the best experiment use the recorded
values, as the thesis did.

Plots are drawn with matplotlib's Agg backend at fixed sizes (FIGURE_SIZES, DPI), so their pixel
sizes are known in advance:
- f1.png: best f1 per generation, one panel per algorithm, one line per architecture: the mean
  over seeds with the band from the minimum to the maximum seed.
- fronts.png: final Pareto fronts, f1 (distance) against f2 (active hidden units), one panel per
  algorithm, one colour and marker per architecture (per seed when the study has one
  architecture). The front drawn is the non-dominated set of the group's final points
  (`front_split`: pooled over its seeds); points of a seed's front that another seed dominates
  are drawn faintly, unjoined.
- rates.png: the self-adapted crossover and mutation rates over the generations, one panel per
  algorithm (comparisons.md's rates table gives the generation at which they collapsed).
- hypervolume.png: the population's hypervolume of (f1, f2) over the generations, one panel per
  architecture, one line per algorithm (mean over seeds, band from the minimum to the maximum
  seed), the reference point (study.hypervolume_reference) in the title; its numbers are in
  tables/hypervolume_generations.csv. Left out for runs that did not record it.
- gait.png: the best gait of the run, replayed: its 8 joint angles (named, one colour per leg,
  hips solid, knees dashed; the legend beside the plot) and 4 foot contacts over time.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from evoloco import pareto, rundir, stats, study, tables
from evoloco import replay as replay_mod
from evoloco.config import Config
from evoloco.creature import FOOT_NAMES, JOINT_NAMES, limb_name
from evoloco.findings import metrics as findings_metrics
from evoloco.findings import page as findings_page
from evoloco.findings import runs as findings_runs
from evoloco.findings import statistics as findings_statistics
from evoloco.rundir import RunResults, load_results, log

REPLAYED = replay_mod.FILE
COMPARISONS = "comparisons.md"  # every comparison of evoloco.tables, the claims checked
TABLES = "tables"  # tables/<name>.csv: the tables of comparisons.md

DPI = 100
PANEL_WIDTH, PANEL_HEIGHT = 4.8, 3.6  # inches per panel of f1.png, fronts.png and rates.png
GAIT_SIZE = (9.6, 6.4)  # inches


class ReportError(RuntimeError):
    """A run directory that lacks what a report needs."""


def figure_pixels(name: str, num_algorithms: int) -> tuple[int, int]:
    """(height, width) in pixels of plots/<name>.png for a run with `num_algorithms` (for
    hypervolume.png, pass the number of architectures: its panels)."""
    if name == "gait":
        w, h = GAIT_SIZE
    else:
        w, h = PANEL_WIDTH * num_algorithms, PANEL_HEIGHT
    return round(h * DPI), round(w * DPI)


# ----------------------------------------------------------------------------- tables


def partial_note(res: RunResults) -> str:
    """For a stopped run's report, a first paragraph saying so ("" for a finished run)."""
    if not res.partial:
        return ""
    gen, total = int(res.history["generation"][-1]), res.config.evolution.generations
    return (
        f"**Partial run**: what the checkpoint holds, generation {gen} of {total}; the run "
        f"stopped before its end (`evoloco evolve --resume {res.run_dir}` continues it).\n\n"
    )


def summary_markdown(res: RunResults, replayed: np.ndarray | None = None) -> str:
    """algorithm x architecture: mean +- sd over seeds of the final best f1, failed simulations;
    with `replayed` (A, T, S), the best genomes' f1 replayed alone too."""
    final = res.final_best()
    failed = res.history.get("failed")
    total_failed = failed.sum(axis=0) if failed is not None else None  # (A, T, S)
    e = res.config.evolution
    replay_head = " replayed mean | replayed max |" if replayed is not None else ""
    lines = [
        partial_note(res)
        + f"Final best f1 (m), mean +- sd over {len(res.seeds)} seed(s); population "
        f"{e.population}, {int(res.history['generation'][-1])} generations, {e.steps} steps. "
        "Failed: simulations that went non-finite, summed over generations and seeds."
        + (
            " Replayed: the best genomes simulated again, each alone (what a user replaying them "
            "gets back)."
            if replayed is not None
            else ""
        ),
        "",
        "| algorithm | architecture | best f1 mean | sd | max | failed |" + replay_head,
        "|---|---|---|---|---|---|" + ("---|---|" if replayed is not None else ""),
    ]
    for a, alg in enumerate(res.algorithms):
        for t, arch in enumerate(res.architectures):
            _, mean, sd = findings_statistics.summary(final[a, t])
            nfail = int(total_failed[a, t].sum()) if total_failed is not None else 0
            sd_text = f"{sd:.4f}" if math.isfinite(sd) else "-"
            row = (
                f"| {alg} | {arch} | {mean:.4f} | {sd_text} | {float(np.max(final[a, t])):.4f} "
                f"| {nfail} |"
            )
            if replayed is not None:
                r = replayed[a, t]
                row += f" {float(np.mean(r)):.4f} | {float(np.max(r)):.4f} |"
            lines.append(row)
    if replayed is not None:
        lines += ["", replay_sentence(res, replayed)]
    return "\n".join(lines) + "\n"


REPLAY_RTOL = 1e-5  # replayed and recorded f1 within this relative difference count as equal


def replay_sentence(res: RunResults, replayed: np.ndarray) -> str:
    """How far the replayed best f1 (A, T, S) are from the recorded ones, in one sentence."""
    recorded = np.asarray(res.final_best(), np.float64)
    diff = np.abs(replayed - recorded) / np.maximum(np.abs(recorded), 1e-12)
    differ = ~np.isclose(replayed, recorded, rtol=REPLAY_RTOL, atol=1e-9)
    if not differ.any():
        return (
            f"Replayed alone, every best genome reaches its recorded f1 (within {REPLAY_RTOL:g} "
            "relative)."
        )
    a, t, s = np.unravel_index(np.argmax(np.where(differ, diff, -1)), diff.shape)
    return (
        f"Replayed alone, {int(differ.sum())} of {differ.size} best genomes differ from their "
        f"recorded f1 (largest: {res.algorithms[a]} {res.architectures[t]} seed {res.seeds[s]}, "
        f"recorded {recorded[a, t, s]:.5f} m, replayed {replayed[a, t, s]:.5f} m, "
        f"{100 * diff[a, t, s]:.2g}%); every value is in {REPLAYED}. "
        f"{replay_mod.engine(res).backend.replay_note}"
    )


def summary_text(run_dir: str | Path) -> str:
    """Summary table for the terminal (reads summary.md written by write_report)."""
    path = Path(run_dir) / rundir.SUMMARY
    body = path.read_text() if path.exists() else summary_markdown(load_results(run_dir))
    return f"{body}\nResults in {run_dir}"


def ttest_markdown(res: RunResults) -> str:
    """t-test tables of every architecture against NNType0, via evoloco.stats.ttest_table."""
    header = (
        "Paired t-tests on final best f1 (thesis section 3.5.1, equation 3.3): each architecture "
        "against NNType0 over the paired seeds; a bracketed t marks a lower mean than NNType0.\n\n"
    )
    if "NNType0" not in res.architectures:
        return header + "Not computed: the study has no NNType0 baseline.\n"
    if len(res.seeds) < 2:
        return header + "Not computed: a paired t-test needs at least 2 seeds.\n"
    final = res.final_best()
    results = {
        alg: {arch: np.asarray(final[a, t]) for t, arch in enumerate(res.architectures)}
        for a, alg in enumerate(res.algorithms)
    }
    return header + stats.ttest_table(results, baseline="NNType0")


def comparisons(res: RunResults) -> tuple[str, list[tables.Table]]:
    """comparisons.md's text and its tables (evoloco.tables), from the run's history."""
    run = findings_runs.from_results(res, rundir.load_versions(res.run_dir))
    found = tables.comparison_tables(findings_metrics.run_metrics(run))
    e = res.config.evolution
    head = (
        partial_note(res)
        + f"## Comparisons over {len(res.seeds)} paired seed(s)\n\npopulation {e.population}, "
        f"{int(res.history['generation'][-1])} generations, {e.steps} steps. The chapter's own "
        "test is the first table (architectures against NNType0 on f1, section 3.5.1); the "
        "others are evoloco's, after the related papers (Teo & Abbass).\n\n"
    )
    body = "\n".join(t.markdown() for t in found)
    return head + body + "\n" + findings_page.comparisons_section(run), found


# ----------------------------------------------------------------------------- plots


def _plt():
    import matplotlib  # optional heavy dependency: only the plots need it

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _colors(n: int) -> list:
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def _panels(plt, name: str, num_algorithms: int):
    """One row of panels, one per algorithm, sized by `figure_pixels`: (figure, axes (1, A))."""
    h, w = figure_pixels(name, num_algorithms)
    return plt.subplots(
        1,
        num_algorithms,
        figsize=(w / DPI, h / DPI),
        dpi=DPI,
        squeeze=False,
        sharey=True,
        layout="constrained",
    )


def _save_panels(plt, fig, axes, ylabel: str, num_seeds: int, path: Path) -> Path:
    """Per-generation panels (one row) finished alike: integer generations, grid, the y label on
    the first, the legend on the last; saved to `path` and closed."""
    from matplotlib.ticker import MaxNLocator

    for ax in axes[0]:
        ax.set_xlabel("generation")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(ylabel)
    axes[0, -1].legend(
        fontsize="small", title=f"mean, min-max of {num_seeds} seed(s)", title_fontsize="small"
    )
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_f1(res: RunResults, path: Path) -> Path:
    plt = _plt()

    best = res.history["best_distance"]  # (G, A, T, S)
    gens = res.history["generation"]
    num_alg = len(res.algorithms)
    fig, axes = _panels(plt, "f1", num_alg)
    colors = _colors(len(res.architectures))
    for a, alg in enumerate(res.algorithms):
        ax = axes[0, a]
        for t, arch in enumerate(res.architectures):
            y = best[:, a, t, :]
            ax.plot(gens, y.mean(axis=1), color=colors[t], label=arch, lw=1.5)
            ax.fill_between(gens, y.min(axis=1), y.max(axis=1), color=colors[t], alpha=0.2, lw=0)
        ax.set_title(alg)
    return _save_panels(plt, fig, axes, "best f1: distance (m)", len(res.seeds), path)


def front_split(distance: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split points (f1 maximised, f2 minimised) into the non-dominated ones and the rest.

    Args:
      distance, hidden: (M,) f1 and f2 of the points; a point with a NaN is dropped.
    Returns:
      (front (K, 2), dominated (M', 2)), columns (f2, f1); the front sorted by f2 then f1, its
      duplicates kept (pareto.nondominated on (-f1, f2)).
    """
    points = np.stack([np.asarray(hidden, np.float32), np.asarray(distance, np.float32)], -1)
    points = points[np.isfinite(points).all(axis=1)]
    if not len(points):
        return points, points
    on = np.asarray(pareto.nondominated(jnp.asarray(points * np.float32([1, -1]))))
    front = points[on]
    return front[np.lexsort((front[:, 1], front[:, 0]))], points[~on]


def plot_rates(res: RunResults, path: Path) -> Path:
    """Self-adapted rates over the generations: per algorithm, per architecture the seeds' mean
    of the population mean delta (solid) and eta (dashed), on a log scale linear below 1e-3."""
    plt = _plt()
    from matplotlib.ticker import MaxNLocator

    gens = res.history["generation"]
    fig, axes = _panels(plt, "rates", len(res.algorithms))
    colors = _colors(len(res.architectures))
    for a, alg in enumerate(res.algorithms):
        ax = axes[0, a]
        for t, arch in enumerate(res.architectures):
            for field, style in (("mean_delta", "-"), ("mean_eta", "--")):
                y = res.history[field][:, a, t, :]
                if np.isfinite(y).any():
                    label = f"{arch} {field[5:]}" if a == len(res.algorithms) - 1 else None
                    ax.plot(
                        gens, np.nanmean(y, axis=1), style, color=colors[t], lw=1.2, label=label
                    )
        ax.set_yscale("symlog", linthresh=1e-3)
        ax.set_ylim(0.0, 1.0)
        ax.set_title(f"{alg}: crossover and mutation rates")
        ax.set_xlabel("generation")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("population mean (delta solid, eta dashed)")
    if axes[0, -1].get_legend_handles_labels()[0]:
        axes[0, -1].legend(fontsize="x-small", ncol=2, title=f"mean of {len(res.seeds)} seed(s)")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def hypervolume_curves(res: RunResults) -> tables.Table | None:
    """tables/hypervolume_generations.csv's table; None for a run that did not record it."""
    if "hypervolume" not in res.history:
        return None
    return tables.hypervolume_generations(
        res.history["hypervolume"],
        res.history["generation"],
        res.algorithms,
        res.architectures,
        study.hypervolume_reference(res.config.evolution.num_hidden),
    )


def plot_hypervolume(res: RunResults, path: Path) -> Path:
    """Hypervolume over the generations: per architecture, one line per algorithm."""
    plt = _plt()

    hv = np.asarray(res.history["hypervolume"], np.float64)  # (G, A, T, S)
    gens = res.history["generation"]
    fig, axes = _panels(plt, "hypervolume", len(res.architectures))
    colors = _colors(len(res.algorithms))
    f1, f2 = study.hypervolume_reference(res.config.evolution.num_hidden)
    for t, arch in enumerate(res.architectures):
        ax = axes[0, t]
        for a, alg in enumerate(res.algorithms):
            y = hv[:, a, t, :]
            if not np.isfinite(y).any():
                continue
            with np.errstate(all="ignore"):
                mean, low, high = np.nanmean(y, 1), np.nanmin(y, 1), np.nanmax(y, 1)
            ax.plot(gens, mean, color=colors[a], label=alg, lw=1.5)
            ax.fill_between(gens, low, high, color=colors[a], alpha=0.2, lw=0)
        ax.set_title(f"{arch}: reference f1 = {f1:g} m, f2 = {f2:g}", fontsize="small")
    ylabel = "hypervolume of (f1, f2) (m x hidden units)"
    return _save_panels(plt, fig, axes, ylabel, len(res.seeds), path)


def plot_fronts(res: RunResults, path: Path) -> Path:
    plt = _plt()
    dist = res.history["front_distance"][-1]  # (A, T, S, N)
    hidden = res.history["front_hidden"][-1]
    num_alg = len(res.algorithms)
    by_seed = len(res.architectures) == 1
    if by_seed:  # one group per seed, each its own front
        groups = [(f"seed {seed}", [(0, s)]) for s, seed in enumerate(res.seeds)]
        pooled = "one front per seed"
    else:  # one group per architecture, pooled over its seeds
        seeds = range(len(res.seeds))
        groups = [(arch, [(t, s) for s in seeds]) for t, arch in enumerate(res.architectures)]
        pooled = f"non-dominated over {len(res.seeds)} seed(s); faint: dominated"
    fig, axes = _panels(plt, "fronts", num_alg)
    colors = _colors(len(groups))
    markers = "osD^v<>p*h"
    for a, alg in enumerate(res.algorithms):
        ax = axes[0, a]
        for g, (label, runs) in enumerate(groups):
            d = np.concatenate([dist[a, t, s] for t, s in runs])
            h = np.concatenate([hidden[a, t, s] for t, s in runs])
            front, dominated = front_split(d, h)
            style = dict(color=colors[g], marker=markers[g % len(markers)], ls="")
            ax.plot(*dominated.T, ms=3, alpha=0.25, mfc="none", **style)
            ax.step(*front.T, where="post", color=colors[g], lw=1.0, alpha=0.8)
            ax.plot(*front.T, ms=5, label=label, **style)
        ax.set_title(f"{alg}: final fronts")
        ax.set_xlabel("f2: active hidden units")
        ax.set_xlim(-0.5, res.config.evolution.num_hidden + 0.5)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("f1: distance (m)")
    axes[0, -1].legend(fontsize="small", title=pooled, title_fontsize="x-small")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def best_experiment(res: RunResults) -> tuple[int, int, int]:
    """(algorithm, architecture, seed) indices of the experiment with the highest final f1."""
    final = np.where(np.isfinite(res.final_best()), res.final_best(), -np.inf)
    return tuple(int(i) for i in np.unravel_index(np.argmax(final), final.shape))


def select_experiment(
    res: RunResults,
    algorithm: str | None = None,
    architecture: str | None = None,
    seed: int | None = None,
) -> tuple[int, int, int]:
    """Indices of the best experiment among those matching the given names (None: any)."""
    final = np.where(np.isfinite(res.final_best()), res.final_best(), -np.inf)
    mask = np.ones(final.shape, bool)
    for axis, (value, labels, what) in enumerate(
        (
            (algorithm, res.algorithms, "algorithm"),
            (architecture, res.architectures, "architecture"),
            (seed, res.seeds, "seed"),
        )
    ):
        if value is None:
            continue
        if value not in labels:
            raise ReportError(
                f"no {what} {value!r} in this run; it has {', '.join(map(str, labels))}"
            )
        sel = np.zeros(final.shape[axis], bool)
        sel[labels.index(value)] = True
        mask &= np.expand_dims(sel, [i for i in range(3) if i != axis])
    # A matching experiment always beats a non-matching one, even when its f1 is not finite.
    scores = np.where(mask, np.maximum(final.astype(np.float64), -1e300), -np.inf)
    idx = np.unravel_index(np.argmax(scores), final.shape)
    return tuple(int(i) for i in idx)


def joint_label(code: str) -> str:
    """Legend text of a joint: 'UBL upper back left (hip)', 'LBL lower back left (knee)'."""
    return f"{code} {limb_name(code)} ({'hip' if code[0] == 'U' else 'knee'})"


def gait_figure(gait: dict[str, Any]):
    """The figure of plot_gait: joint angles above (legend to their right), foot contacts below."""
    plt = _plt()
    sensors = np.asarray(gait["sensors"])  # (T+1, 12)
    time = np.arange(sensors.shape[0]) * float(gait["dt"])
    w, h = GAIT_SIZE
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(w, h), dpi=DPI, sharex=True, height_ratios=(3, 2), layout="constrained"
    )
    leg_colors = _colors(len(FOOT_NAMES))  # one colour per leg, by its last two letters
    leg_of = {foot[1:]: i for i, foot in enumerate(FOOT_NAMES)}
    for j, code in enumerate(JOINT_NAMES):
        ax1.plot(
            time,
            sensors[:, j],
            color=leg_colors[leg_of[code[1:]]],
            lw=1.0,
            ls="-" if code[0] == "U" else "--",
            label=joint_label(code),
        )
    ax1.set_ylabel("joint angle (rad)")
    ax1.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
    xy = np.asarray(gait["torso_xy"])
    dist = float(np.hypot(*(xy[-1] - xy[0])))
    ax1.set_title(
        f"best gait: {gait['algorithm']} {gait['architecture']} seed {int(gait['seed'])}, "
        f"f1 = {dist:.4f} m"
    )
    ax1.grid(alpha=0.3)
    for f in range(len(FOOT_NAMES)):
        touching = sensors[:, 8 + f] > 0
        ax2.fill_between(
            time, f + 0.1, f + 0.9, where=touching, step="mid", color=leg_colors[f], lw=0
        )
    ax2.set_yticks(
        np.arange(len(FOOT_NAMES)) + 0.5,
        [f"{limb_name(foot)[len('lower ') :]} foot ({foot})" for foot in FOOT_NAMES],
    )
    ax2.set_ylim(0, len(FOOT_NAMES))
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("ground contact")
    ax2.grid(alpha=0.3, axis="x")
    return fig


def plot_gait(gait: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig = gait_figure(gait)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------- all of it


def write_gait(
    res: RunResults, index: tuple[int, int, int] | None = None, name: str = rundir.GAIT
) -> Path:
    """Replay one experiment's best genome (default: the best experiment) into run_dir/name."""
    index = best_experiment(res) if index is None else index
    return rundir.save_gait(res.run_dir, replay_mod.gait(res, index), name)


def write_report(
    run_dir: str | Path, config: Config | None = None, plots: bool = True, replay: bool = True
) -> list[Path]:
    """Write summary.md and ttest.md; with replay=True (and best genomes saved) also replayed.json
    and gait.npz; with plots=True plots/*.png. Returns the paths written."""
    res = load_results(run_dir, config)
    run_dir = res.run_dir
    rundir.check_writable(run_dir)  # a read-only run directory: refused before replaying
    written = []
    replayed = None
    if replay and res.best is not None:
        replayed = replay_mod.bests(res)
        rundir.write_text(run_dir / REPLAYED, rundir.to_json(replay_mod.records(res, replayed)))
        written.append(run_dir / REPLAYED)
        differ = ~np.isclose(replayed, res.final_best(), rtol=REPLAY_RTOL, atol=1e-9)
        if differ.any():
            log(f"note: {replay_sentence(res, replayed).split('; every')[0]} (see summary.md)")
    rundir.write_text(run_dir / rundir.SUMMARY, summary_markdown(res, replayed))
    written.append(run_dir / rundir.SUMMARY)
    rundir.write_text(run_dir / rundir.TTEST, ttest_markdown(res))
    written.append(run_dir / rundir.TTEST)
    text, found = comparisons(res)
    rundir.write_text(run_dir / COMPARISONS, text)
    written.append(run_dir / COMPARISONS)
    (run_dir / TABLES).mkdir(exist_ok=True)
    curves = hypervolume_curves(res)
    for table in found + ([curves] if curves is not None else []):
        rundir.write_text(run_dir / TABLES / f"{table.name}.csv", table.csv())
        written.append(run_dir / TABLES / f"{table.name}.csv")
    if replayed is not None:
        written.append(write_gait(res))
    if plots:
        (run_dir / rundir.PLOTS).mkdir(exist_ok=True)
        written.append(plot_f1(res, run_dir / rundir.PLOTS / "f1.png"))
        written.append(plot_fronts(res, run_dir / rundir.PLOTS / "fronts.png"))
        written.append(plot_rates(res, run_dir / rundir.PLOTS / "rates.png"))
        if curves is not None:
            written.append(plot_hypervolume(res, run_dir / rundir.PLOTS / "hypervolume.png"))
        if replayed is not None:
            gait = rundir.load_gait(run_dir / rundir.GAIT)
            written.append(plot_gait(gait, run_dir / rundir.PLOTS / "gait.png"))
    return written


__all__ = [
    "ReportError",
    "comparisons",
    "summary_markdown",
    "summary_text",
    "ttest_markdown",
    "write_report",
]
