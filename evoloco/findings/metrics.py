"""What a run measures, computed once from its Run (evoloco.findings.runs), for the claims and
for a report's comparison tables (evoloco.tables) alike. Plain arrays in, plain arrays out.

Per run (algorithm a, architecture t, seed s), `RunMetrics`:
  best f1          final best distance (m).
  hidden units     f2 of the best-f1 controller of the final population (on the final front).
  front size       genomes on the final non-dominated set (clones, equal in f1 and f2, each count).
  distinct H       distinct hidden-unit counts on that set: the controllers of different sizes
                   that one run delivers at once, whatever the algorithm optimises (with two
                   objectives also its distinct (f1, f2) points, so front size - distinct H counts
                   the clones).
  evaluations      children evaluated until the run's best f1 first reached COST_FRACTION of its
                   own final best f1, counting the initial population: N + sum over generations
                   1..g of (N - survivors). NaN for a run whose final best f1 is not positive.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from evoloco import study
from evoloco.findings.runs import FindingsError, Run

COST_FRACTION = 0.9


class RunMetrics(NamedTuple):
    """Per-run metrics, each (A, T, S) float64, and the axes they run along."""

    algorithms: tuple[str, ...]
    architectures: tuple[str, ...]
    seeds: tuple[int, ...]
    best_f1: np.ndarray
    best_hidden: np.ndarray
    front_size: np.ndarray
    distinct_hidden: np.ndarray
    evaluations: np.ndarray
    delta_collapse: np.ndarray | None = None  # `collapse_generation` of delta (None: unrecorded)
    eta_collapse: np.ndarray | None = None
    hypervolume: np.ndarray | None = None  # final hypervolume (None: unrecorded)
    hypervolume_reference: tuple[float, float] | None = None  # its (f1, f2) reference point
    fixed_f2: tuple[str, ...] = ()  # algorithms whose f2 takes one value on every kept front


# ----------------------------------------------------------------------------- measures


def evaluations_by_generation(num_survivors: np.ndarray, population: int) -> np.ndarray:
    """Evaluations spent up to each generation: N + sum over generations 1..g of (N - survivors)
    (survivors are not evaluated again). num_survivors: (G, ...) -> (G, ...) float64."""
    return population + np.cumsum(population - np.asarray(num_survivors, np.float64), axis=0)


def evaluations_spent(num_survivors: np.ndarray, population: int) -> np.ndarray:
    """Evaluations of a whole run: (G, ...) -> (...)."""
    return evaluations_by_generation(num_survivors, population)[-1]


def evaluations_to_fraction(
    best_distance: np.ndarray, num_survivors: np.ndarray, population: int, fraction: float
) -> np.ndarray:
    """Evaluations until best f1 first reaches `fraction` of the run's final best f1.

    Args:
      best_distance: (G, ...) best f1 after generations 1..G.
      num_survivors: (G, ...) survivors kept in generations 1..G (not evaluated again).
      population: N.
    Returns:
      float64 (...): N + sum_{g' <= g} (N - survivors_g'), g the first generation reaching the
      target; NaN where the final best f1 is not positive.
    """
    best = np.asarray(best_distance, np.float64)
    final = best[-1]
    reached = best >= fraction * final
    first = np.argmax(reached, axis=0)  # reached[-1] is true, so a generation exists
    spent = evaluations_by_generation(num_survivors, population)
    cost = np.take_along_axis(spent, first[None], axis=0)[0]
    return np.where(final > 0, cost, np.nan)


def distinct_counts(front_f2: np.ndarray) -> np.ndarray:
    """Distinct hidden-unit counts on non-dominated sets: (..., N), NaN off the set -> (...)."""
    f2 = np.asarray(front_f2, np.float64)
    counts = np.zeros(f2.shape[:-1])
    for index in np.ndindex(f2.shape[:-1]):
        counts[index] = len(np.unique(f2[index][~np.isnan(f2[index])]))
    return counts


def front_genomes(front_f1: np.ndarray) -> np.ndarray:
    """Genomes on a non-dominated set, clones included: (..., N) NaN off the set -> (...)."""
    return np.isfinite(np.asarray(front_f1, np.float64)).sum(axis=-1).astype(np.float64)


def best_hidden(front_f1: np.ndarray, front_f2: np.ndarray) -> np.ndarray:
    """f2 of the best-f1 point of each non-dominated set (the fewest hidden units among ties):
    (..., N), NaN off the set -> (...), NaN for an empty set."""
    f1 = np.asarray(front_f1, np.float64)
    f2 = np.asarray(front_f2, np.float64)
    out = np.full(f1.shape[:-1], np.nan)
    for index in np.ndindex(f1.shape[:-1]):
        on = ~np.isnan(f1[index])
        if on.any():
            x1, x2 = f1[index][on], f2[index][on]
            out[index] = np.min(x2[x1 == x1.max()])
    return out


def front_metrics(
    front_f1: np.ndarray, front_f2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(hidden units of the best-f1 point, genomes, distinct hidden counts) of non-dominated sets
    (..., N), NaN off the set: three float64 (...)."""
    return best_hidden(front_f1, front_f2), front_genomes(front_f1), distinct_counts(front_f2)


def fixed_f2(front_f2: np.ndarray, algorithms: Sequence[str], axis: int = 0) -> tuple[str, ...]:
    """The algorithms whose f2 takes one value on every front held (they cannot vary it).
    front_f2: NaN off the sets, the algorithms along `axis`."""
    f2 = np.moveaxis(np.asarray(front_f2, np.float64), axis, 0)
    return tuple(
        alg
        for alg, values in zip(algorithms, f2, strict=True)
        if len(np.unique(values[~np.isnan(values)])) == 1
    )


def run_fixed_f2(run: Run) -> tuple[str, ...]:
    """`fixed_f2` on every front the run kept (its history), else on its final fronts."""
    if run.history is not None:
        return fixed_f2(run.history["front_hidden"], run.algorithms, axis=1)
    return () if run.front_f2 is None else fixed_f2(run.front_f2, run.algorithms)


def collapse_generation(low_share: np.ndarray, generation: np.ndarray) -> np.ndarray:
    """The generation at which a self-adapted rate collapsed: the first whose whole population
    has the rate below study.LOW_RATE.

    Args:
      low_share: (G, ...) share of the population with the rate below LOW_RATE, NaN where the
        algorithm self-adapts no rates (or, for a resumed old run, where it was not recorded).
      generation: (G,) generation numbers.
    Returns:
      float64 (...): that generation; 0 where it never collapsed; NaN where nothing was recorded.
    """
    share = np.asarray(low_share, np.float64)
    collapsed = share >= 1.0
    first = np.asarray(generation, np.float64)[np.argmax(collapsed, axis=0)]
    recorded = np.isfinite(share).any(axis=0)
    return np.where(recorded, np.where(collapsed.any(axis=0), first, 0.0), np.nan)


# ----------------------------------------------------------------------------- a run's metrics


def from_history(
    history: Mapping[str, np.ndarray],
    algorithms: Sequence[str],
    architectures: Sequence[str],
    seeds: Sequence[int],
    population: int,
    hypervolume_reference: tuple[float, float] | None = None,
) -> RunMetrics:
    """RunMetrics from a study's history (fields (G, A, T, S[, N]), the front fields on the kept
    generations' axis); the reference point of its hypervolume field where it has one."""
    hidden, size, distinct = front_metrics(
        history["front_distance"][-1], history["front_hidden"][-1]
    )
    optional = {
        f"{rate}_collapse": collapse_generation(history[f"low_{rate}"], history["generation"])
        for rate in ("delta", "eta")
        if f"low_{rate}" in history  # runs made before issue 23 did not record it
    }
    if "hypervolume" in history:  # runs made before issue 32 did not record it
        optional["hypervolume"] = np.asarray(history["hypervolume"][-1], np.float64)
        optional["hypervolume_reference"] = hypervolume_reference
    return RunMetrics(
        algorithms=tuple(algorithms),
        architectures=tuple(architectures),
        seeds=tuple(int(s) for s in seeds),
        fixed_f2=fixed_f2(history["front_hidden"], algorithms, axis=1),
        best_f1=np.asarray(history["best_distance"][-1], np.float64),
        best_hidden=hidden,
        front_size=size,
        distinct_hidden=distinct,
        evaluations=evaluations_to_fraction(
            history["best_distance"], history["num_survivors"], population, COST_FRACTION
        ),
        **optional,
    )


def run_metrics(run: Run) -> RunMetrics:
    """The metrics of a run that holds its history (a finished or stopped run)."""
    if run.history is None:
        raise FindingsError(f"{run.path} kept no history: its metrics cannot be computed")
    return from_history(
        run.history,
        run.algorithms,
        run.architectures,
        run.seeds,
        run.population,
        study.hypervolume_reference(run.num_hidden),
    )
