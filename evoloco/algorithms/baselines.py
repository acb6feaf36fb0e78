"""NSGA-II (Deb et al. 2002) and GDE3 (Kukkonen & Lampinen 2005): the field's standard baselines.

The field's standard baselines, in the same Algorithm shape. Both evaluate N new genomes a
generation and choose the next N from the parents and the new ones together by non-dominated
sorting, then NSGA-II's crowding distance within the last front that fits (`crowded_best`).
Nothing is kept without being chosen again, so Info.survivors is empty and Info.accepted marks
the slots that now hold a new genome. Genomes carry no rates: delta and eta are NaN, as for the
evosax strategies. On the network genome the weights omega are the real variables and the
switches rho the binary ones.

Static: the population and the bounds. Runtime (`Nsga2Params`, `Gde3Params`): the rates, the
distribution indices, the mutation's span and DE's scale factor.
"""

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import pareto
from evoloco.algorithms.base import (
    Algorithm,
    Info,
    check_size,
    no_rates,
    option,
    options_of,
    real,
)
from evoloco.algorithms.de import parent_triples
from evoloco.algorithms.operators import bitflip, polynomial_mutation, sbx
from evoloco.genome import Genome

BASELINE_MIN_POPULATION = 4  # GDE3's target and three other distinct parents


@dataclasses.dataclass(frozen=True)
class _Baseline:
    bounds: tuple[float, float] | None = option(
        None,
        "(lower, upper) of every real variable (test problems, e.g. [0, 1] for ZDT); null: "
        "unbounded (the network weights)",
    )
    bitflip_rate: float | None = option(
        None,
        "probability that each hidden-unit switch rho_h of a new genome flips (bit-flip "
        "mutation), in [0, 1]; null: 1 / H",
    )


@dataclasses.dataclass(frozen=True)
class Nsga2Options(_Baseline):
    """NSGA-II (Deb, Pratap, Agarwal & Meyarivan 2002), with the paper's parameters."""

    crossover_rate: float = option(0.9, "probability that a pair of parents crosses (SBX)")
    crossover_eta: float = option(20.0, "SBX's distribution index eta_c (>= 0)")
    mutation_rate: float | None = option(
        None, "probability that each real variable mutates (polynomial mutation); null: 1 / D"
    )
    mutation_eta: float = option(20.0, "polynomial mutation's distribution index eta_m (>= 0)")
    mutation_span: float = option(
        4.0,
        "x_u - x_l of polynomial mutation where bounds is null (> 0): 4, the central 95% of the "
        "initial N(0, 1) weights",
    )


@dataclasses.dataclass(frozen=True)
class Gde3Options(_Baseline):
    """GDE3 (Kukkonen & Lampinen 2005): DE/rand/1/bin, a trial against its target, NSGA-II's
    sorting and crowding to prune. CR = F = 0.5, the defaults of jMetal's GDE3."""

    crossover_rate: float = option(
        0.5, "CR: probability that each gene comes from the donor (one drawn gene always does)"
    )
    scale_factor: float = option(0.5, "F (> 0): the donor is x_r1 + F (x_r2 - x_r3)")


class RankedState(NamedTuple):
    """State of NSGA-II and GDE3: the population with its ranks and crowding distances."""

    population: Genome  # leading axis N
    objectives: jax.Array  # float32 (N, K), all minimised
    rank: jax.Array  # int32 (N,): 0 = first front (N for a row with a NaN objective)
    crowding: jax.Array  # float32 (N,): within its front, inf at the front's ends
    generation: jax.Array  # int32 ()


class Offspring(NamedTuple):
    """N new genomes, to be evaluated."""

    population: Genome  # leading axis N


class Nsga2Params(NamedTuple):
    """NSGA-II's runtime hyperparameters (float32 scalars; None: the 1 / D or 1 / H rule)."""

    crossover_rate: np.ndarray
    crossover_eta: np.ndarray
    mutation_rate: np.ndarray | None
    mutation_eta: np.ndarray
    mutation_span: np.ndarray
    bitflip_rate: np.ndarray | None


class Gde3Params(NamedTuple):
    """GDE3's runtime hyperparameters (float32 scalars; None: the 1 / H rule)."""

    crossover_rate: np.ndarray
    scale_factor: np.ndarray
    bitflip_rate: np.ndarray | None


class _Plan(NamedTuple):
    """The static choices of NSGA-II and GDE3, and the default params."""

    pop_size: int
    lower: float  # -inf where unbounded
    upper: float  # +inf where unbounded
    params: Nsga2Params | Gde3Params


def crowded_best(
    objectives: jax.Array, count: int, valid: jax.Array | None = None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """NSGA-II's environmental selection: the `count` best rows by (rank, larger crowding).

    Whole fronts are taken in order; the last one that does not fit whole gives its rows of
    largest crowding distance (ties by row index). Invalid rows come last.

    Args:
      objectives: (M, K) float, all minimised.
      count: rows to choose, <= M.
      valid: optional bool (M,).
    Returns:
      int32 (count,) chosen rows, best first; their ranks int32 (count,) and crowding
      distances float32 (count,), as computed on all M rows (fronts are sorted only until
      `count` rows are ranked; a row chosen beyond them, where fewer are valid, has rank M).
    """
    rank = pareto.ranks(objectives, valid, enough=count)  # later fronts are not needed
    crowding = pareto.crowding_distance(objectives, rank)
    chosen = jnp.lexsort((-crowding, rank))[:count].astype(jnp.int32)
    return chosen, rank[chosen], crowding[chosen]


def _init(
    plan: _Plan,
    population: Genome,
    objectives: jax.Array,
    key: jax.Array,
    params: Nsga2Params | Gde3Params | None = None,
) -> RankedState:
    """The key and params are not used: the first ranking draws nothing."""
    del key, params
    check_size(plan.pop_size, population, objectives)
    objectives = objectives.astype(jnp.float32)
    rank = pareto.ranks(objectives)
    crowding = pareto.crowding_distance(objectives, rank)
    return RankedState(no_rates(population), objectives, rank, crowding, jnp.int32(0))


def _nsga2_propose(
    plan: _Plan, state: RankedState, key: jax.Array, params: Nsga2Params | None = None
) -> Offspring:
    p = plan.params if params is None else params
    n, pop = plan.pop_size, state.population
    pairs = (n + 1) // 2
    k_a, k_b, k_coin, k_sbx, k_pm, k_ux, k_flip = jax.random.split(key, 7)
    # 2 * pairs binary tournaments by Deb's crowded comparison (rank, then larger crowding)
    a = jax.random.randint(k_a, (2 * pairs,), 0, n, jnp.int32)
    b = jax.random.randint(k_b, (2 * pairs,), 0, n - 1, jnp.int32)
    b = b + (b >= a).astype(jnp.int32)
    ra, rb, ca, cb = state.rank[a], state.rank[b], state.crowding[a], state.crowding[b]
    a_wins = (ra < rb) | ((ra == rb) & (ca > cb))
    tie = (ra == rb) & (ca == cb)
    a_wins |= tie & (jax.random.uniform(k_coin, (2 * pairs,)) < 0.5)
    winner = jnp.where(a_wins, a, b)
    p1, p2 = winner[:pairs], winner[pairs:]

    x = pop.omega.reshape(n, -1)
    x1, x2 = sbx(k_sbx, x[p1], x[p2], p.crossover_rate, p.crossover_eta, plan.lower, plan.upper)
    kids = jnp.concatenate([x1, x2])[:n]
    rate = 1.0 / kids.shape[-1] if p.mutation_rate is None else p.mutation_rate
    kids = polynomial_mutation(
        k_pm, kids, rate, p.mutation_eta, plan.lower, plan.upper, p.mutation_span
    )
    # the switches: uniform crossover with the pair's SBX (same pairs, same crossing
    # probability), then bit-flip mutation
    k_mate, k_bits = jax.random.split(k_ux)
    r1, r2 = pop.rho[p1], pop.rho[p2]
    mate = jax.random.uniform(k_mate, (pairs, 1)) < p.crossover_rate
    swap = mate & (jax.random.uniform(k_bits, r1.shape) < 0.5)
    rho = jnp.concatenate([jnp.where(swap, r2, r1), jnp.where(swap, r1, r2)])[:n]
    rho = bitflip(k_flip, rho, p.bitflip_rate)
    child = Genome(kids.reshape(pop.omega.shape), rho, pop.delta, pop.eta)
    return Offspring(child)


def _gde3_propose(
    plan: _Plan, state: RankedState, key: jax.Array, params: Gde3Params | None = None
) -> Offspring:
    p = plan.params if params is None else params
    n, pop = plan.pop_size, state.population
    k_parents, k_bounce, k_cross, k_forced, k_flip = jax.random.split(key, 5)
    target = jnp.arange(n, dtype=jnp.int32)
    r1, r2, r3 = (
        r + (r >= target).astype(jnp.int32) for r in parent_triples(k_parents, n, n - 1)
    )  # three distinct rows, none the target
    x = pop.omega.reshape(n, -1)
    base = x[r1]
    donor = base + p.scale_factor * (x[r2] - x[r3])
    # bounce-back (pymoo's GDE3 repair): between the base and the bound it crossed
    u = jax.random.uniform(k_bounce, donor.shape)
    donor = jnp.where(donor < plan.lower, plan.lower + u * (base - plan.lower), donor)
    donor = jnp.where(donor > plan.upper, plan.upper - u * (plan.upper - base), donor)
    dim, hidden = x.shape[-1], pop.rho.shape[-1]
    forced = jax.random.randint(k_forced, (n, 1), 0, dim + hidden, jnp.int32)
    take = jax.random.uniform(k_cross, (n, dim + hidden)) < p.crossover_rate
    take |= jnp.arange(dim + hidden, dtype=jnp.int32)[None, :] == forced
    trial = jnp.where(take[:, :dim], donor, x)
    # the switches: the donor's are the base's (DE/rand/1), then bit-flip mutation
    rho = bitflip(k_flip, jnp.where(take[:, dim:], pop.rho[r1], pop.rho), p.bitflip_rate)
    return Offspring(Genome(trial.reshape(pop.omega.shape), rho, pop.delta, pop.eta))


def _ranked_accept(
    plan: _Plan,
    pool_valid: Callable[[jax.Array, jax.Array], jax.Array],
    state: RankedState,
    offspring: Offspring,
    objectives: jax.Array,
    failed: jax.Array,
    params: Nsga2Params | Gde3Params | None = None,
) -> tuple[RankedState, Info]:
    del params  # the environmental selection has no hyperparameter
    n = plan.pop_size
    objectives = objectives.astype(jnp.float32)
    pool = jnp.concatenate([state.objectives, objectives])
    chosen, rank, crowding = crowded_best(pool, n, pool_valid(state.objectives, objectives))
    population = jax.tree.map(
        lambda old, new: jnp.concatenate([old, new])[chosen], state.population, offspring.population
    )
    info = Info(
        survivors=jnp.zeros((n,), bool),
        accepted=chosen >= n,
        num_survivors=jnp.int32(0),
        num_nondominated=jnp.sum(rank == 0, dtype=jnp.int32),
        mean_delta=jnp.float32(jnp.nan),
        mean_eta=jnp.float32(jnp.nan),
        failed=jnp.asarray(failed, bool),
    )
    return RankedState(population, pool[chosen], rank, crowding, state.generation + 1), info


def _everyone(parents: jax.Array, offspring: jax.Array) -> jax.Array:
    """NSGA-II: parents and offspring all compete."""
    return jnp.ones((parents.shape[0] + offspring.shape[0],), bool)


def _one_to_one(parents: jax.Array, trials: jax.Array) -> jax.Array:
    """GDE3's selection: a trial that weakly dominates its target replaces it; a target that
    dominates its trial discards it; otherwise both compete."""
    trial_wins = jnp.all(trials <= parents, axis=-1)
    return jnp.concatenate([~trial_wins, ~pareto.dominates(parents, trials)])


def _bounds(pop_size: int, options: _Baseline) -> tuple[float, float]:
    if pop_size < BASELINE_MIN_POPULATION:
        raise ValueError(f"pop_size must be at least {BASELINE_MIN_POPULATION}, got {pop_size}")
    if options.bounds is None:
        return -math.inf, math.inf
    bounds = tuple(float(b) for b in options.bounds)
    if not (len(bounds) == 2 and all(map(math.isfinite, bounds)) and bounds[0] < bounds[1]):
        raise ValueError(f"bounds must be finite (lower, upper), lower < upper, got {bounds}")
    return bounds


def _check(rates: dict[str, float | None], indices: dict[str, float], scales: dict[str, float]):
    for name, value in rates.items():
        if value is not None and not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {value}")
    for name, value in indices.items():
        if not 0.0 <= value < math.inf:
            raise ValueError(f"{name} must be finite and >= 0, got {value}")
    for name, value in scales.items():
        if not 0.0 < value < math.inf:
            raise ValueError(f"{name} must be finite and > 0, got {value}")


def _params(params: type, options: _Baseline) -> Nsga2Params | Gde3Params:
    """The runtime params record `params` of `options`: its fields' values as float32 scalars."""
    return params(**{name: real(getattr(options, name)) for name in params._fields})


def _ranked(
    plan: _Plan,
    propose: Callable[..., Offspring],
    pool_valid: Callable[[jax.Array, jax.Array], jax.Array],
) -> Algorithm:
    """The Algorithm of a baseline: `propose`'s N new genomes, then the best N of the pool
    (`pool_valid`'s rows of parents and offspring) by rank and crowding (`_ranked_accept`)."""
    return Algorithm(
        init=functools.partial(_init, plan),
        propose=functools.partial(propose, plan),
        accept=functools.partial(_ranked_accept, plan, pool_valid),
        params=plan.params,
    )


def nsga2(pop_size: int, options: Nsga2Options | None = None) -> Algorithm:
    """NSGA-II (Deb et al. 2002): binary tournaments by the crowded comparison, SBX and
    polynomial mutation on the real variables, uniform crossover and bit-flip mutation on the
    switches, then the best N of parents and offspring by rank and crowding distance."""
    o = options_of(Nsga2Options, options)
    lower, upper = _bounds(pop_size, o)
    _check(
        {
            "crossover_rate": o.crossover_rate,
            "mutation_rate": o.mutation_rate,
            "bitflip_rate": o.bitflip_rate,
        },
        {"crossover_eta": o.crossover_eta, "mutation_eta": o.mutation_eta},
        {"mutation_span": o.mutation_span},
    )
    plan = _Plan(pop_size, lower, upper, _params(Nsga2Params, o))
    return _ranked(plan, _nsga2_propose, _everyone)


def gde3(pop_size: int, options: Gde3Options | None = None) -> Algorithm:
    """GDE3 (Kukkonen & Lampinen 2005): each slot's target x_i gets a trial of DE/rand/1/bin
    (donor x_r1 + F (x_r2 - x_r3), r1, r2, r3 distinct and not i, bounce-back into bounds); the
    switches take the base's bits where the gene crosses, then bit-flip mutation. A trial that
    weakly dominates its target replaces it, one its target dominates is dropped, otherwise
    both stay; the pool is pruned back to N by rank and crowding distance (NSGA-II's, computed
    once, as in the 2005 paper)."""
    o = options_of(Gde3Options, options)
    lower, upper = _bounds(pop_size, o)
    _check(
        {"crossover_rate": o.crossover_rate, "bitflip_rate": o.bitflip_rate},
        {},
        {"scale_factor": o.scale_factor},
    )
    plan = _Plan(pop_size, lower, upper, _params(Gde3Params, o))
    return _ranked(plan, _gde3_propose, _one_to_one)
