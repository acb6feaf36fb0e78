"""The evolutionary algorithms of SPEC section 4: SPANN, PDE, SDE and a weighted-sum EMO.

All four share one generation step, `step`; what tells them apart is data in the state
(`State.hyper`, `State.options`), so that states of different algorithms stack on a leading axis
and one compiled, vmapped step advances them all.

One generation (SPEC 4, Abbass 2002; Abbass, Sarker & Newton 2001; Teo & Abbass 2004):
  1. Selection objectives: both objectives (Pareto), or one scalar per row broadcast to all K
     columns (then "non-dominated" means "best", ties included): the weighted sum of the
     objectives, each min-max normalised over the population's valid rows (f1 in metres and
     f2 in hidden units have unlike scales), or the first objective alone.
  2. Survivors: the non-dominated rows; if fewer than `min_survivors` (3), whole following fronts
     are added until there are; if more than `max_survivors`, PDE's neighbourhood-distance rule
     (`pareto.thin`) drops the most crowded until `max_survivors` remain, so every generation
     makes children. Survivors stay in place, objectives and all (exact elitism).
  3. Every other slot gets a child of three distinct survivors a1 (main), a2, a3 drawn uniformly:
     delta_c = delta_a1 + N(0,1) (delta_a2 - delta_a3), eta_c likewise, each repaired into [0, 1]
     (self-adaptive algorithms; otherwise the fixed rates). Crossover per unit: each column of
     omega crosses with probability delta_c, one column drawn uniformly always does;
     w_c = w_a1 + N(0,1) (w_a2 - w_a3), one N(0,1) draw per weight; the switch rho_h of hidden
     unit h (column h) crosses with its column: rho_c = [rho_a1 + N(0,1)(rho_a2 - rho_a3) >= 0.5].
     Other genes copy a1. Mutation with probability eta_c per gene (or per unit, an option):
     w += N(0, eta_c) (eta_c the standard deviation) and rho_h flips. Then omega is clipped
     into the bounds, if any (test problems).
  4. The whole population is evaluated once; survivors keep their stored objectives.

The papers' PDE also discards a child that does not dominate its main parent and retries; with
one fixed-shape evaluation per generation, children here always enter the population.

Generic genomes: a plain D-vector problem is a Genome with omega (1, D) (each variable one
"unit"), rho (0,); see `vector_population`. Rows with a NaN objective are invalid: never
selected, unless fewer than three valid rows exist (then rows are taken by index to keep three
parents). Objectives should otherwise be finite; give a failed evaluation a finite worst value.
"""

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evoloco import pareto
from evoloco.genome import Genome

PARETO, WEIGHTED_SUM, FIRST_OBJECTIVE = 0, 1, 2
REPAIRS = {"clip": 0, "reflect": 1, "resample": 2}
MUTATIONS = {"gene": 0, "unit": 1}

# PDE's fixed rates, hand-tuned on ZDT1 (30 variables, population 100, 200 generations) the way
# Abbass, Sarker & Newton 2001 tuned theirs, on a grid: crossover {0.1, 0.3, 0.5, 0.7, 0.9} x
# mutation {0.01, 0.03, 0.1, 0.3}, 3 seeds each; best mean hypervolume (ref. (1.1, 1.1)) 0.866 at
# (0.3, 0.01) and (0.1, 0.01), 0.847 at (0.7, 0.1), 0.759 at (0.9, 0.3). Not tuned on the
# quadruped: a study should sweep them (they are traced, so one compile serves the sweep).
PDE_CROSSOVER_RATE = 0.3
PDE_MUTATION_RATE = 0.01


class Hyper(NamedTuple):
    """Traced hyper-parameters: one compiled step serves all algorithms under vmap."""

    selection: jax.Array  # int32 (): 0 Pareto on all objectives, 1 weighted sum, 2 first only
    self_adaptive: jax.Array  # bool (): use and adapt the genomes' delta, eta
    crossover_rate: jax.Array  # float32 (): fixed delta when not self-adaptive
    mutation_rate: jax.Array  # float32 (): fixed eta when not self-adaptive
    weights: jax.Array  # float32 (K,): weights of the normalised objectives (weighted sum)


class Options(NamedTuple):
    """Traced choices SPEC 4 leaves open (see the factories' keyword arguments)."""

    min_survivors: jax.Array  # int32 ()
    max_survivors: jax.Array  # int32 ()
    repair: jax.Array  # int32 (): REPAIRS code for delta and eta
    per_unit_mutation: jax.Array  # bool ()
    lower: jax.Array  # float32 (): bound on omega (-inf: none)
    upper: jax.Array  # float32 (): bound on omega (+inf: none)


class State(NamedTuple):
    population: Genome  # leading axis N on every leaf
    objectives: jax.Array  # float32 (N, K), all minimised
    hyper: Hyper
    options: Options
    generation: jax.Array  # int32 (): generations stepped so far


class Info(NamedTuple):
    """Per-generation metrics of `step`."""

    survivors: jax.Array  # bool (N,): the elite set selected this generation (kept in place)
    num_survivors: jax.Array  # int32 ()
    num_nondominated: jax.Array  # int32 (): first front under the selection objectives
    mean_delta: jax.Array  # float32 (): of the new population
    mean_eta: jax.Array  # float32 ()
    aux: Any  # what `evaluate` returned beside the objectives


class Algorithm(NamedTuple):
    init: Callable  # init(population, objectives) -> State
    step: Callable  # step(state, key, evaluate) -> (State, Info)


# ---------------------------------------------------------------------------- genomes


def vector_population(
    key: jax.Array, size: int, dim: int, lower: float = 0.0, upper: float = 1.0
) -> Genome:
    """Random genomes of a D-vector problem: x ~ U(lower, upper)^D, delta, eta ~ U(0, 1).

    Returns:
      Genome with omega (size, 1, dim), rho (size, 0), delta (size,), eta (size,).
    """
    k_x, k_d, k_e = jax.random.split(key, 3)
    x = jax.random.uniform(k_x, (size, 1, dim), jnp.float32, lower, upper)
    return Genome(
        omega=x,
        rho=jnp.zeros((size, 0), jnp.float32),
        delta=jax.random.uniform(k_d, (size,), jnp.float32),
        eta=jax.random.uniform(k_e, (size,), jnp.float32),
    )


def vector_of(g: Genome) -> jax.Array:
    """The D-vector of vector genomes: omega (..., 1, D) -> (..., D)."""
    return g.omega[..., 0, :]


# ---------------------------------------------------------------------------- selection


def _selection_objectives(objectives: jax.Array, valid: jax.Array, hyper: Hyper) -> jax.Array:
    """(N, K) objectives as selection sees them: all of them, or a scalar broadcast to K."""
    finite = valid[:, None] & jnp.isfinite(objectives)
    lo = jnp.min(jnp.where(finite, objectives, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(finite, objectives, -jnp.inf), axis=0)
    scale = 1.0 / jnp.where(hi > lo, hi - lo, 1.0)
    unit = jnp.clip((objectives - jnp.where(hi >= lo, lo, 0.0)) * scale, 0.0, 1.0)
    weighted = jnp.sum(hyper.weights * unit, axis=-1)
    scalar = jnp.where(hyper.selection == WEIGHTED_SUM, weighted, objectives[:, 0])
    scalar = jnp.broadcast_to(scalar[:, None], objectives.shape)
    return jnp.where(hyper.selection == PARETO, objectives, scalar)


def select(objectives: jax.Array, hyper: Hyper, options: Options) -> tuple[jax.Array, jax.Array]:
    """The survivors of one generation (steps 1 and 2 of the module docstring).

    Args:
      objectives: (N, K) float32, all minimised; NaN rows are invalid.
    Returns:
      survivors bool (N,) with at least 3 and at most max_survivors rows; the number of rows of
      the first front, int32 ().
    """
    valid = ~jnp.any(jnp.isnan(objectives), axis=-1)
    sel = _selection_objectives(objectives, valid, hyper)
    first = pareto.nondominated(sel, valid)
    survivors = pareto.first_fronts(sel, options.min_survivors, valid)
    survivors = pareto.thin(sel, survivors, options.max_survivors)
    need = 3 - jnp.sum(survivors, dtype=jnp.int32)  # only without three valid rows
    survivors |= ~survivors & (jnp.cumsum(~survivors, dtype=jnp.int32) <= need)
    return survivors, jnp.sum(first, dtype=jnp.int32)


# ---------------------------------------------------------------------------- variation


def _repair(x: jax.Array, key: jax.Array, mode: jax.Array) -> jax.Array:
    """delta or eta back into [0, 1]: clip, reflect at the bounds, or resample U(0, 1)."""
    clipped = jnp.clip(x, 0.0, 1.0)
    folded = jnp.abs(x) % 2.0
    reflected = jnp.where(folded > 1.0, 2.0 - folded, folded)
    inside = (x >= 0.0) & (x <= 1.0)
    resampled = jnp.where(inside, x, jax.random.uniform(key, x.shape, x.dtype))
    return jnp.where(mode == 0, clipped, jnp.where(mode == 1, reflected, resampled))


def _three_distinct(key: jax.Array, n: int, count: jax.Array) -> tuple[jax.Array, ...]:
    """n triples of distinct integers in [0, count), each triple uniform; count >= 3."""
    ka, kb, kc = jax.random.split(key, 3)
    a = jax.random.randint(ka, (n,), 0, count, jnp.int32)
    b = jax.random.randint(kb, (n,), 0, count - 1, jnp.int32)
    b = b + (b >= a).astype(jnp.int32)
    c = jax.random.randint(kc, (n,), 0, count - 2, jnp.int32)
    c = c + (c >= jnp.minimum(a, b)).astype(jnp.int32)
    c = c + (c >= jnp.maximum(a, b)).astype(jnp.int32)
    return a, b, c


def children(
    key: jax.Array, population: Genome, survivors: jax.Array, hyper: Hyper, options: Options
) -> Genome:
    """One child per slot, from three distinct survivors (step 3 of the module docstring).

    Args:
      key: PRNG key.
      population: Genome, leading axis N.
      survivors: bool (N,), at least 3 rows.
    Returns:
      Genome of N children (the caller keeps the survivors' slots).
    """
    n = survivors.shape[0]
    keys = jax.random.split(key, 12)
    order = jnp.argsort(~survivors, stable=True)  # survivors first
    a, b, c = _three_distinct(keys[0], n, jnp.sum(survivors, dtype=jnp.int32))
    g1, g2, g3 = (jax.tree.map(lambda x, i=order[i]: x[i], population) for i in (a, b, c))

    def rate(g: str, k_step, k_repair, fixed):
        x = getattr(g1, g) + jax.random.normal(k_step, (n,)) * (getattr(g2, g) - getattr(g3, g))
        return jnp.where(hyper.self_adaptive, _repair(x, k_repair, options.repair), fixed)

    delta = rate("delta", keys[1], keys[2], hyper.crossover_rate)
    eta = rate("eta", keys[3], keys[4], hyper.mutation_rate)

    _, rows, cols = g1.omega.shape
    hidden = g1.rho.shape[-1]
    forced = jax.random.randint(keys[5], (n,), 0, cols, jnp.int32)
    cross = jax.random.uniform(keys[6], (n, cols)) < delta[:, None]
    cross |= jnp.arange(cols, dtype=jnp.int32)[None, :] == forced[:, None]
    step_w = jax.random.normal(keys[7], (n, rows, cols))
    omega = jnp.where(cross[:, None, :], g1.omega + step_w * (g2.omega - g3.omega), g1.omega)
    step_r = jax.random.normal(keys[8], (n, hidden))
    crossed_rho = (g1.rho + step_r * (g2.rho - g3.rho) >= 0.5).astype(g1.rho.dtype)
    rho = jnp.where(cross[:, :hidden], crossed_rho, g1.rho)

    per_gene = jax.random.uniform(keys[9], (n, rows + 1, cols)) < eta[:, None, None]
    per_unit = jax.random.uniform(keys[10], (n, 1, cols)) < eta[:, None, None]
    mutate = jnp.where(options.per_unit_mutation, per_unit, per_gene)  # (n, rows + 1, cols)
    noise = eta[:, None, None] * jax.random.normal(keys[11], (n, rows, cols))
    omega = jnp.where(mutate[:, :rows], omega + noise, omega)
    omega = jnp.clip(omega, options.lower, options.upper)
    flip = jnp.where(options.per_unit_mutation, per_unit[:, 0, :hidden], per_gene[:, rows, :hidden])
    rho = jnp.where(flip, 1.0 - rho, rho)
    return Genome(omega=omega, rho=rho, delta=delta, eta=eta)


# ---------------------------------------------------------------------------- the step


class Proposal(NamedTuple):
    """The next population before its evaluation (first half of `step`)."""

    population: Genome  # leading axis N: survivors in place, children elsewhere
    survivors: jax.Array  # bool (N,)
    num_nondominated: jax.Array  # int32 ()


def propose(state: State, key: jax.Array) -> Proposal:
    """Selection and variation (steps 1-3 of the module docstring)."""
    survivors, num_first = select(state.objectives, state.hyper, state.options)
    kids = children(key, state.population, survivors, state.hyper, state.options)

    def keep(old, new):
        return jnp.where(survivors.reshape((-1,) + (1,) * (old.ndim - 1)), old, new)

    population = jax.tree.map(keep, state.population, kids)
    return Proposal(population, survivors, num_first)


def accept(
    state: State, proposal: Proposal, fresh: jax.Array, aux: Any = None
) -> tuple[State, Info]:
    """Second half of `step`: the proposal's objectives `fresh` (N, K) (survivors' rows unused)
    and the evaluation's `aux` -> the next State and this generation's Info."""
    survivors, population = proposal.survivors, proposal.population
    objectives = jnp.where(survivors[:, None], state.objectives, fresh.astype(jnp.float32))
    info = Info(
        survivors=survivors,
        num_survivors=jnp.sum(survivors, dtype=jnp.int32),
        num_nondominated=proposal.num_nondominated,
        mean_delta=jnp.mean(population.delta),
        mean_eta=jnp.mean(population.eta),
        aux=aux,
    )
    new = state._replace(population=population, objectives=objectives)
    return new._replace(generation=state.generation + 1), info


def step(
    state: State, key: jax.Array, evaluate: Callable[[Genome], tuple[jax.Array, Any]]
) -> tuple[State, Info]:
    """One generation of any of the four algorithms: `propose`, evaluate, `accept`.

    Args:
      state: State with a population of N.
      key: PRNG key for this generation.
      evaluate: population (leading axis N) -> (objectives (N, K) float32, minimised; aux, any
        pytree). Called once, on the whole population; survivors' values are not used.
    Returns:
      The next State and this generation's Info.
    """
    proposal = propose(state, key)
    fresh, aux = evaluate(proposal.population)
    return accept(state, proposal, fresh, aux)


def run(
    state: State,
    key: jax.Array,
    evaluate: Callable[[Genome], tuple[jax.Array, Any]],
    generations: int,
) -> tuple[State, Info]:
    """`generations` steps in a lax.scan, one key per generation; Info gets a leading axis."""
    return jax.lax.scan(
        lambda s, k: step(s, k, evaluate), state, jax.random.split(key, generations)
    )


# ---------------------------------------------------------------------------- factories


def _init(
    pop_size: int, hyper: dict, options: Options, population: Genome, objectives: jax.Array
) -> State:
    if population.omega.shape[0] != pop_size or objectives.shape[0] != pop_size:
        raise ValueError(
            f"population of {population.omega.shape[0]} with {objectives.shape[0]} objective "
            f"rows; the algorithm was made for {pop_size}"
        )
    num_objectives = objectives.shape[-1]
    weights = hyper["weights"]
    if weights is None:
        weights = (1.0 / num_objectives,) * num_objectives
    if len(weights) != num_objectives:
        raise ValueError(f"{len(weights)} weights for {num_objectives} objectives")
    h = Hyper(
        selection=jnp.int32(hyper["selection"]),
        self_adaptive=jnp.bool_(hyper["self_adaptive"]),
        crossover_rate=jnp.float32(hyper["crossover_rate"]),
        mutation_rate=jnp.float32(hyper["mutation_rate"]),
        weights=jnp.asarray(weights, jnp.float32),
    )
    if not hyper["self_adaptive"]:  # fixed rates: the genomes carry the rates in use
        population = population._replace(
            delta=jnp.full_like(population.delta, h.crossover_rate),
            eta=jnp.full_like(population.eta, h.mutation_rate),
        )
    return State(population, objectives.astype(jnp.float32), h, options, jnp.int32(0))


def _algorithm(
    pop_size: int,
    *,
    selection: int,
    self_adaptive: bool,
    crossover_rate: float = PDE_CROSSOVER_RATE,
    mutation_rate: float = PDE_MUTATION_RATE,
    weights: Sequence[float] | None = None,
    min_survivors: int = 3,
    max_survivors: int | None = None,
    repair: str = "clip",
    mutation: str = "gene",
    bounds: tuple[float, float] | None = None,
) -> Algorithm:
    if max_survivors is None:
        max_survivors = pop_size // 2
    if not 3 <= min_survivors <= max_survivors <= pop_size - 1:
        raise ValueError(
            f"need 3 <= min_survivors ({min_survivors}) <= max_survivors ({max_survivors}) "
            f"<= pop_size - 1 ({pop_size - 1})"
        )
    if repair not in REPAIRS or mutation not in MUTATIONS:
        raise ValueError(f"repair in {list(REPAIRS)}, mutation in {list(MUTATIONS)}")
    lower, upper = bounds if bounds is not None else (-jnp.inf, jnp.inf)
    options = Options(
        min_survivors=jnp.int32(min_survivors),
        max_survivors=jnp.int32(max_survivors),
        repair=jnp.int32(REPAIRS[repair]),
        per_unit_mutation=jnp.bool_(MUTATIONS[mutation] == 1),
        lower=jnp.float32(lower),
        upper=jnp.float32(upper),
    )
    hyper = dict(
        selection=selection,
        self_adaptive=self_adaptive,
        crossover_rate=crossover_rate,
        mutation_rate=mutation_rate,
        weights=None if weights is None else tuple(float(w) for w in weights),
    )
    return Algorithm(init=partial(_init, pop_size, hyper, options), step=step)


_OPTIONS_DOC = """
    Keyword options (all traced values in the state, so `step` is shared):
      min_survivors: the "at least 3" rule of Abbass 2002 (whole following fronts are added
        until the survivors number at least this; >= 3, DE needs three distinct parents).
      max_survivors: thinning threshold, default pop_size // 2 after Abbass, Sarker & Newton
        2001 (PDE keeps at most 50 non-dominated of 100 by its neighbourhood-distance rule);
        at most pop_size - 1. With the quadruped's integer f2 the first front holds at most
        H + 1 distinct points, so at pop_size 30 thinning only removes duplicates.
      repair: how delta and eta return into [0, 1]: "clip" (default; the papers only say the
        rates stay in [0, 1]), "reflect" or "resample" (U(0, 1)).
      mutation: "gene" (default, Abbass 2002: each weight and switch mutates with probability
        eta) or "unit" (a whole column of omega and its switch mutate together).
      bounds: (lower, upper) to clip omega into (test problems, e.g. (0, 1) for ZDT1); none by
        default.
"""


def spann(pop_size: int, **options) -> Algorithm:
    """SPANN: self-adaptive Pareto DE on all objectives (Abbass 2002; Teo & Abbass 2004).

    The genomes' delta and eta are self-adapted; `crossover_rate` and `mutation_rate` are
    stored but unused.
    """
    return _algorithm(pop_size, selection=PARETO, self_adaptive=True, **options)


def pde(
    pop_size: int,
    crossover_rate: float = PDE_CROSSOVER_RATE,
    mutation_rate: float = PDE_MUTATION_RATE,
    **options,
) -> Algorithm:
    """PDE: Pareto DE with fixed, hand-tuned rates (Abbass, Sarker & Newton 2001)."""
    return _algorithm(
        pop_size,
        selection=PARETO,
        self_adaptive=False,
        crossover_rate=crossover_rate,
        mutation_rate=mutation_rate,
        **options,
    )


def sde(pop_size: int, **options) -> Algorithm:
    """SDE: self-adaptive DE on the first objective alone (f1); the others are ignored.

    Survivors are the best rows (ties included), then the next best values until there are
    min_survivors (the same rule as SPANN with one objective).
    """
    return _algorithm(pop_size, selection=FIRST_OBJECTIVE, self_adaptive=True, **options)


def weighted_sum(pop_size: int, weights: Sequence[float] | None = None, **options) -> Algorithm:
    """Self-adaptive weighted-sum EMO: DE on sum_k w_k (f_k - min f_k) / (max f_k - min f_k).

    Each objective is min-max normalised over the population's valid rows every generation, so
    that f1 (metres, ~0.01-0.3) and f2 (hidden units, 0..15) weigh as the weights say; default
    weights are equal (0.5, 0.5 for two objectives). Selection as in `sde`, on the scalar.
    """
    return _algorithm(
        pop_size, selection=WEIGHTED_SUM, self_adaptive=True, weights=weights, **options
    )


for _f in (spann, pde, sde, weighted_sum):
    _f.__doc__ += _OPTIONS_DOC

ALGORITHMS = {"spann": spann, "pde": pde, "sde": sde, "weighted_sum": weighted_sum}
