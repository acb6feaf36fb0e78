"""The DE family of SPEC section 4: SPANN, PDE, SDE and a self-adaptive weighted-sum EMO.

Each is an `Algorithm` made by `make(pop_size, options)` from a frozen options record whose fields
are exactly the options that algorithm uses (so a config naming any other is refused). Static:
the population, the selection's kind, the rate rule (`repair`), the mutation's unit and the
bounds. Runtime (`DeParams`): the survivor counts, PDE's fixed rates and the weighted sum's weights.

One generation (SPEC 4, Abbass 2002; Abbass, Sarker & Newton 2001; Teo & Abbass 2004):
  1. Selection objectives: both objectives (Pareto: SPANN, PDE), or one scalar per row
     broadcast to all K columns (then "non-dominated" means "best", ties included): the weighted
     sum of the objectives, each min-max normalised over the population's valid rows (f1 in
     metres and f2 in hidden units have unlike scales), or the first objective alone (SDE).
  2. Survivors: the non-dominated rows; if fewer than `min_survivors` (3), whole following fronts
     are added until there are; if more than `max_survivors`, PDE's neighbourhood-distance rule
     (`pareto.thin`) drops the most crowded until `max_survivors` remain, so every generation
     makes children. Survivors stay in place, objectives and all (exact elitism). SPANN keeps
     the whole non-dominated set (chapter 3.5: "we only preserve the non-dominated set"; at most
     H + 1 = 16 points on the quadruped, population 30 about double that): by default it thins
     only when the set would fill the population (max_survivors = pop_size - 1). PDE thins
     above its threshold (pop_size // 2 by default).
  3. Every other slot gets a child of three distinct survivors a1 (main), a2, a3 drawn uniformly:
     delta_c = delta_a1 + N(0,1) (delta_a2 - delta_a3), eta_c likewise, each repaired into [0, 1]
     (self-adaptive algorithms; PDE's children keep a1's rates, the fixed ones). The repair is
     an option; its default, "floor", clips into [0.01, 1] so that a rate cannot be absorbed at
     0 (docs/self_adaptation.md, issue 23). Crossover per
     unit: each column of omega crosses with probability delta_c, one column drawn uniformly
     always does; w_c = w_a1 + N(0,1) (w_a2 - w_a3), one N(0,1) draw per weight; the switch rho_h
     of hidden unit h (column h) crosses with its column: rho_c = [rho_a1 + N(0,1)(rho_a2 -
     rho_a3) >= 0.5]. Other genes copy a1. Mutation with probability eta_c per gene (or per unit,
     an option): w += N(0, eta_c) (eta_c the standard deviation) and rho_h flips. Then omega is
     clipped into the bounds, if any (test problems).
  4. The whole proposal is evaluated once (`propose`, evaluate, `accept`); survivors keep their
     stored objectives. Children enter the population, except PDE's (see `pde`).

Generic genomes: a plain D-vector problem is a Genome with omega (1, D) (each variable one
"unit"), rho (0,); see `vector_population`. Rows with a NaN objective are invalid: never
selected, unless fewer than three valid rows exist (then rows are taken by index to keep three
parents). Objectives should otherwise be finite; give a failed evaluation a finite worst value.
"""

import dataclasses
import functools
import math
from typing import Literal, NamedTuple, get_args

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import pareto
from evoloco.algorithms.base import (
    Algorithm,
    Info,
    Proposal,
    State,
    check_size,
    integer,
    option,
    options_of,
    real,
)
from evoloco.genome import Genome

# PDE's fixed rates, hand-tuned on the quadruped (benchmarks/tune_pde.py, its result
# benchmarks/results/tune_pde_cpu.json): crossover {0.1, 0.5, 0.9} x mutation {0.01, 0.05, 0.2},
# NNType0 and NNType3, seeds 0 and 1, population 20, 8 generations of 50 control steps, scored by
# the mean final best f1. Best: (0.1, 0.01), 0.0329 m; the grid spans 0.0306-0.0329 m with a seed
# sd of 0.001-0.006 m, so on runs this short the rates matter little.
PDE_CROSSOVER_RATE = 0.1
PDE_MUTATION_RATE = 0.01

# How self-adaptive algorithms make a child's delta and eta (`child_rates`, docs/self_adaptation.md)
Repair = Literal["clip", "reflect", "resample", "floor", "lognormal"]
REPAIRS: tuple[str, ...] = get_args(Repair)
DEFAULT_REPAIR: Repair = "floor"
RATE_FLOOR = 0.01  # lower bound of the rules "floor" and "lognormal"


@dataclasses.dataclass(frozen=True)
class _Survival:
    min_survivors: int = option(
        3,
        'the "at least 3" rule of Abbass 2002: whole following fronts are added until the '
        "survivors number at least this (>= 3: DE needs three distinct parents)",
    )
    max_survivors: int | None = option(
        None,
        "thinning threshold (PDE's neighbourhood-distance rule drops the most crowded "
        "survivors down to this); null: pop_size - 1 (keep the whole non-dominated set unless "
        "it would fill the population), PDE pop_size // 2; at most pop_size - 1",
    )
    mutation: Literal["gene", "unit"] = option(
        "gene",
        '"gene" (Abbass 2002: each weight and switch mutates with probability eta) or "unit" '
        "(a whole column of omega and its switch mutate together)",
    )
    bounds: tuple[float, float] | None = option(
        None, "(lower, upper) to clip omega into (test problems, e.g. [0, 1] for ZDT1); null: none"
    )


@dataclasses.dataclass(frozen=True)
class _SelfAdaptive(_Survival):
    repair: Repair = option(
        DEFAULT_REPAIR,
        "how a child's delta and eta are made and kept in [0, 1] (docs/self_adaptation.md): the "
        'DE step, then "clip", "reflect" at the bounds, "resample" U(0, 1) or "floor" (clip '
        f'into [{RATE_FLOOR}, 1]); or "lognormal" (main parent x exp(N(0, 1) / sqrt(genes)), '
        f"into [{RATE_FLOOR}, 1])",
    )


@dataclasses.dataclass(frozen=True)
class SpannOptions(_SelfAdaptive):
    """SPANN: self-adaptive Pareto DE on all objectives (Abbass 2002; Teo & Abbass 2004)."""


@dataclasses.dataclass(frozen=True)
class PdeOptions(_Survival):
    """PDE: Pareto DE with fixed, hand-tuned rates (Abbass, Sarker & Newton 2001)."""

    crossover_rate: float = option(
        PDE_CROSSOVER_RATE, "fixed crossover probability per unit (delta), in [0, 1]"
    )
    mutation_rate: float = option(
        PDE_MUTATION_RATE, "fixed mutation probability and step deviation (eta), in [0, 1]"
    )


@dataclasses.dataclass(frozen=True)
class SdeOptions(_SelfAdaptive):
    """SDE: self-adaptive DE on the first objective (f1) alone; the others are ignored.

    Survivors are the best rows (ties included), then the next best values until there are
    min_survivors (the same rule as SPANN with one objective)."""


@dataclasses.dataclass(frozen=True)
class WeightedSumOptions(_SelfAdaptive):
    """Self-adaptive weighted-sum EMO: DE on sum_k w_k (f_k - min f_k) / (max f_k - min f_k).

    Each objective is min-max normalised over the population's valid rows every generation, so
    that f1 (metres, ~0.01-0.3) and f2 (hidden units, 0..15) weigh as the weights say. Selection
    as in SDE, on the scalar."""

    weights: tuple[float, ...] | None = option(
        None, "one weight per objective, on the normalised objectives; null: all equal (1 / K)"
    )


# ---------------------------------------------------------------------------- selection

Selection = Literal["pareto", "weighted_sum", "first_objective"]


def selection_objectives(
    objectives: jax.Array, selection: Selection, weights: jax.Array | None = None
) -> jax.Array:
    """(N, K) objectives as selection sees them: all of them, or a scalar broadcast to K.

    NaN rows are invalid: they take no part in the weighted sum's normalisation.
    """
    if selection == "pareto":
        return objectives
    if selection == "first_objective":
        return jnp.broadcast_to(objectives[:, :1], objectives.shape)
    finite = jnp.isfinite(objectives) & ~jnp.any(jnp.isnan(objectives), axis=-1, keepdims=True)
    lo = jnp.min(jnp.where(finite, objectives, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(finite, objectives, -jnp.inf), axis=0)
    scale = 1.0 / jnp.where(hi > lo, hi - lo, 1.0)
    unit = jnp.clip((objectives - jnp.where(hi >= lo, lo, 0.0)) * scale, 0.0, 1.0)
    scalar = jnp.sum(jnp.asarray(weights, jnp.float32) * unit, axis=-1)
    return jnp.broadcast_to(scalar[:, None], objectives.shape)


def survivors_of(
    objectives: jax.Array, min_survivors: int | jax.Array, max_survivors: int | jax.Array
) -> tuple[jax.Array, jax.Array]:
    """The survivors of one generation (step 2 of the module docstring).

    Args:
      objectives: (N, K) float32 selection objectives, all minimised; NaN rows are invalid.
    Returns:
      survivors bool (N,) with at least 3 and at most max_survivors rows; the number of rows of
      the first front, int32 ().
    """
    valid = ~jnp.any(jnp.isnan(objectives), axis=-1)
    first = pareto.nondominated(objectives, valid)
    survivors = pareto.first_fronts(objectives, min_survivors, valid)
    survivors = pareto.thin(objectives, survivors, max_survivors)
    need = 3 - jnp.sum(survivors, dtype=jnp.int32)  # only without three valid rows
    survivors |= ~survivors & (jnp.cumsum(~survivors, dtype=jnp.int32) <= need)
    return survivors, jnp.sum(first, dtype=jnp.int32)


# ---------------------------------------------------------------------------- variation


def repair_rates(x: jax.Array, key: jax.Array, repair: Repair) -> jax.Array:
    """delta or eta (any shape) back into [0, 1]: clip, reflect at the bounds, resample U(0, 1)
    where outside, or clip into [RATE_FLOOR, 1] ("floor" and "lognormal")."""
    if repair == "clip":
        return jnp.clip(x, 0.0, 1.0)
    if repair == "reflect":
        folded = jnp.abs(x) % 2.0
        return jnp.where(folded > 1.0, 2.0 - folded, folded)
    if repair == "resample":
        inside = (x >= 0.0) & (x <= 1.0)
        return jnp.where(inside, x, jax.random.uniform(key, x.shape, x.dtype))
    return jnp.clip(x, RATE_FLOOR, 1.0)


def lowest_rate(repair: Repair) -> float:
    """The lowest delta or eta a rule gives a child: 0, or RATE_FLOOR."""
    return RATE_FLOOR if repair in ("floor", "lognormal") else 0.0


def lognormal_tau(num_genes: int) -> float:
    """Learning rate of the "lognormal" rule: 1 / sqrt(D), D genes (Schwefel's one step size)."""
    return 1.0 / math.sqrt(num_genes)


def child_rates(
    keys: tuple[jax.Array, jax.Array],
    parents: tuple[jax.Array, ...],
    repair: Repair,
    num_genes: int,
) -> jax.Array:
    """A child's delta or eta from its parents' (a1, a2, a3), each (n,): the DE step
    r1 + N(0,1) (r2 - r3), or, for "lognormal", the evolution strategies' r1 exp(tau N(0,1));
    then repaired. keys: (the step's, the repair's)."""
    (k_step, k_repair), (r1, r2, r3) = keys, parents
    z = jax.random.normal(k_step, r1.shape)
    if repair == "lognormal":
        x = r1 * jnp.exp(lognormal_tau(num_genes) * z)
    else:
        x = r1 + z * (r2 - r3)
    return repair_rates(x, k_repair, repair)


def parent_triples(key: jax.Array, n: int, count: jax.Array) -> tuple[jax.Array, ...]:
    """n triples (a1, a2, a3) of distinct integers in [0, count), each triple uniform; count >= 3.

    Returns:
      three int32 (n,).
    """
    ka, kb, kc = jax.random.split(key, 3)
    a = jax.random.randint(ka, (n,), 0, count, jnp.int32)
    b = jax.random.randint(kb, (n,), 0, count - 1, jnp.int32)
    b = b + (b >= a).astype(jnp.int32)
    c = jax.random.randint(kc, (n,), 0, count - 2, jnp.int32)
    c = c + (c >= jnp.minimum(a, b)).astype(jnp.int32)
    c = c + (c >= jnp.maximum(a, b)).astype(jnp.int32)
    return a, b, c


class Variation(NamedTuple):
    """Static choices of the variation operators (step 3 of the module docstring)."""

    self_adaptive: bool = True  # adapt delta and eta; else children keep a1's (fixed) rates
    repair: Repair = DEFAULT_REPAIR
    per_unit_mutation: bool = False
    bounds: tuple[float, float] | None = None


DEFAULT_VARIATION = Variation()


def children(
    key: jax.Array,
    population: Genome,
    survivors: jax.Array,
    variation: Variation = DEFAULT_VARIATION,
) -> tuple[Genome, jax.Array]:
    """One child per slot, from three distinct survivors (step 3 of the module docstring).

    Args:
      key: PRNG key.
      population: Genome, leading axis N.
      survivors: bool (N,), at least 3 rows.
    Returns:
      Genome of N children (the caller keeps the survivors' slots) and int32 (N,) the slot of
      each child's main parent a1.
    """
    n = survivors.shape[0]
    keys = jax.random.split(key, 12)
    order = jnp.argsort(~survivors, stable=True)  # survivors first
    a, b, c = parent_triples(keys[0], n, jnp.sum(survivors, dtype=jnp.int32))
    g1, g2, g3 = (jax.tree.map(lambda x, i=order[i]: x[i], population) for i in (a, b, c))

    _, rows, cols = g1.omega.shape
    hidden = g1.rho.shape[-1]
    if variation.self_adaptive:
        num_genes = rows * cols + hidden
        delta, eta = (
            child_rates(k, tuple(getattr(g, r) for g in (g1, g2, g3)), variation.repair, num_genes)
            for k, r in (((keys[1], keys[2]), "delta"), ((keys[3], keys[4]), "eta"))
        )
    else:
        delta, eta = g1.delta, g1.eta

    forced = jax.random.randint(keys[5], (n,), 0, cols, jnp.int32)
    cross = jax.random.uniform(keys[6], (n, cols)) < delta[:, None]
    cross |= jnp.arange(cols, dtype=jnp.int32)[None, :] == forced[:, None]
    step_w = jax.random.normal(keys[7], (n, rows, cols))
    omega = jnp.where(cross[:, None, :], g1.omega + step_w * (g2.omega - g3.omega), g1.omega)
    step_r = jax.random.normal(keys[8], (n, hidden))
    crossed_rho = (g1.rho + step_r * (g2.rho - g3.rho) >= 0.5).astype(g1.rho.dtype)
    rho = jnp.where(cross[:, :hidden], crossed_rho, g1.rho)

    if variation.per_unit_mutation:
        unit = jax.random.uniform(keys[10], (n, 1, cols)) < eta[:, None, None]
        mutate_w, flip = unit, unit[:, 0, :hidden]
    else:
        gene = jax.random.uniform(keys[9], (n, rows + 1, cols)) < eta[:, None, None]
        mutate_w, flip = gene[:, :rows], gene[:, rows, :hidden]
    noise = eta[:, None, None] * jax.random.normal(keys[11], (n, rows, cols))
    omega = jnp.where(mutate_w, omega + noise, omega)
    if variation.bounds is not None:
        omega = jnp.clip(omega, *variation.bounds)
    rho = jnp.where(flip, 1.0 - rho, rho)
    return Genome(omega=omega, rho=rho, delta=delta, eta=eta), order[a]


# ---------------------------------------------------------------------------- the generation


class DeParams(NamedTuple):
    """Runtime hyperparameters of the DE family (None: the algorithm has no such value)."""

    min_survivors: np.ndarray  # int32 (): the "at least 3" rule's count
    max_survivors: np.ndarray  # int32 (): the thinning threshold
    crossover_rate: np.ndarray | None = None  # float32 (): PDE's fixed delta
    mutation_rate: np.ndarray | None = None  # float32 (): PDE's fixed eta
    weights: np.ndarray | None = None  # float32 (K,): the weighted sum's; None: all 1 / K


class _Plan(NamedTuple):
    """Everything static that tells the DE family apart."""

    pop_size: int
    selection: Selection
    variation: Variation
    child_must_dominate: bool  # PDE: a child enters only if it dominates its main parent
    params: DeParams  # the defaults, from the options


def _init(
    plan: _Plan,
    population: Genome,
    objectives: jax.Array,
    key: jax.Array,
    params: DeParams | None = None,
) -> State:
    """The key is not used: the DE family draws nothing before its first generation."""
    del key
    p = plan.params if params is None else params
    check_size(plan.pop_size, population, objectives)
    if p.weights is not None and p.weights.shape[-1] != objectives.shape[-1]:
        raise ValueError(f"{p.weights.shape[-1]} weights for {objectives.shape[-1]} objectives")
    if p.crossover_rate is not None:  # the genomes carry the fixed rates in use
        population = population._replace(
            delta=jnp.full_like(population.delta, p.crossover_rate),
            eta=jnp.full_like(population.eta, p.mutation_rate),
        )
    return State(population, objectives.astype(jnp.float32), jnp.int32(0))


def _propose(plan: _Plan, state: State, key: jax.Array, params: DeParams | None = None) -> Proposal:
    p = plan.params if params is None else params
    weights = p.weights
    if plan.selection == "weighted_sum" and weights is None:
        weights = (1.0 / state.objectives.shape[-1],) * state.objectives.shape[-1]
    sel = selection_objectives(state.objectives, plan.selection, weights)
    survivors, num_first = survivors_of(sel, p.min_survivors, p.max_survivors)
    kids, parent = children(key, state.population, survivors, plan.variation)

    def keep(old, new):
        return jnp.where(survivors.reshape((-1,) + (1,) * (old.ndim - 1)), old, new)

    population = jax.tree.map(keep, state.population, kids)
    slots = jnp.arange(survivors.shape[0], dtype=jnp.int32)
    return Proposal(population, survivors, jnp.where(survivors, slots, parent), num_first)


def _accept(
    plan: _Plan,
    state: State,
    proposal: Proposal,
    objectives: jax.Array,
    failed: jax.Array,
    params: DeParams | None = None,
) -> tuple[State, Info]:
    del params  # the DE family's acceptance has no hyperparameter
    survivors = proposal.survivors
    objectives = objectives.astype(jnp.float32)
    enter = ~survivors
    if plan.child_must_dominate:
        enter &= pareto.dominates(objectives, state.objectives[proposal.parent])

    def pick(new, old):
        return jnp.where(enter.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)

    population = jax.tree.map(pick, proposal.population, state.population)
    objectives = pick(objectives, state.objectives)
    info = Info(
        survivors=survivors,
        accepted=enter,
        num_survivors=jnp.sum(survivors, dtype=jnp.int32),
        num_nondominated=proposal.num_nondominated,
        mean_delta=jnp.mean(population.delta),
        mean_eta=jnp.mean(population.eta),
        failed=jnp.asarray(failed, bool) & ~survivors,
    )
    return State(population, objectives, state.generation + 1), info


def _make(
    pop_size: int,
    options: _Survival,
    default_max: int,
    selection: Selection,
    repair: Repair = DEFAULT_REPAIR,
    fixed_rates: tuple[float, float] | None = None,
    weights: tuple[float, ...] | None = None,
) -> Algorithm:
    max_survivors = options.max_survivors
    if max_survivors is None:
        max_survivors = default_max
    if not 3 <= options.min_survivors <= max_survivors <= pop_size - 1:
        raise ValueError(
            f"need 3 <= min_survivors ({options.min_survivors}) <= max_survivors "
            f"({max_survivors}) <= pop_size - 1 ({pop_size - 1})"
        )
    if options.mutation not in ("gene", "unit") or repair not in REPAIRS:
        raise ValueError(
            f"mutation in ('gene', 'unit'), repair in {REPAIRS}; got "
            f"{options.mutation!r}, {repair!r}"
        )
    bounds = None if options.bounds is None else tuple(float(b) for b in options.bounds)
    if bounds is not None and not (len(bounds) == 2 and bounds[0] < bounds[1]):
        raise ValueError(f"bounds must be (lower, upper) with lower < upper, got {bounds}")
    variation = Variation(
        self_adaptive=fixed_rates is None,
        repair=repair,
        per_unit_mutation=options.mutation == "unit",
        bounds=bounds,
    )
    crossover_rate, mutation_rate = (None, None) if fixed_rates is None else fixed_rates
    params = DeParams(
        min_survivors=integer(options.min_survivors),
        max_survivors=integer(max_survivors),
        crossover_rate=real(crossover_rate),
        mutation_rate=real(mutation_rate),
        weights=None if weights is None else np.asarray(weights, np.float32),
    )
    plan = _Plan(pop_size, selection, variation, fixed_rates is not None, params)
    return Algorithm(
        init=functools.partial(_init, plan),
        propose=functools.partial(_propose, plan),
        accept=functools.partial(_accept, plan),
        params=params,
        lowest_rate=0.0 if fixed_rates is not None else lowest_rate(repair),
    )


def spann(pop_size: int, options: SpannOptions | None = None) -> Algorithm:
    """SPANN: self-adaptive Pareto DE on all objectives (Abbass 2002; Teo & Abbass 2004)."""
    o = options_of(SpannOptions, options)
    return _make(pop_size, o, pop_size - 1, "pareto", o.repair)


def pde(pop_size: int, options: PdeOptions | None = None) -> Algorithm:
    """PDE: Pareto DE with fixed rates (Abbass, Sarker & Newton 2001, CEC 2001).

    Followed: only the non-dominated solutions survive; above a threshold (max_survivors,
    pop_size // 2 by default) the neighbourhood-distance rule removes the most crowded; below
    three, the dominated fronts fill up to three; a child is made from a main parent a1 and two
    supporting parents a2, a3 with a N(0, 1) step, crossover with a fixed probability (one
    variable always), mutation by N(0, rate) with a fixed probability; and a child is placed
    into the population only if it dominates its main parent.
    Departs, for one fixed-shape evaluation per generation: the paper repeats the selection
    until the population is full of such children; here each free slot gets one child per
    generation, and a child that does not dominate its main parent is discarded, its slot
    keeping its previous occupant (which the next selection drops again unless it is needed),
    so the retry happens in the next generation. The operators are the shared ones of SPEC 4
    (per unit on the network genome; the switches rho cross and flip), and the initial
    population is the study's (omega ~ N(0, 1)), not the paper's N(0.5, 0.15) on [0, 1].
    """
    o = options_of(PdeOptions, options)
    rates = (o.crossover_rate, o.mutation_rate)
    if not all(0.0 <= r <= 1.0 for r in rates):
        raise ValueError(f"crossover_rate and mutation_rate must be in [0, 1], got {rates}")
    return _make(pop_size, o, pop_size // 2, "pareto", fixed_rates=rates)


def sde(pop_size: int, options: SdeOptions | None = None) -> Algorithm:
    """SDE: self-adaptive DE on f1 alone; see SdeOptions."""
    o = options_of(SdeOptions, options)
    return _make(pop_size, o, pop_size - 1, "first_objective", o.repair)


def weighted_sum(pop_size: int, options: WeightedSumOptions | None = None) -> Algorithm:
    """Self-adaptive weighted-sum EMO; see WeightedSumOptions."""
    o = options_of(WeightedSumOptions, options)
    weights = None if o.weights is None else tuple(float(w) for w in o.weights)
    return _make(pop_size, o, pop_size - 1, "weighted_sum", o.repair, weights=weights)
