"""The shapes every algorithm shares: its functions (`Algorithm`), the records they pass (State,
Proposal, Info), one generation (`generation`) and many (`run`), and vector genomes.

An algorithm is made once, host side, from its typed options record (`make(pop_size, options)`):
what changes shapes or the program's structure (the population, a rule's kind, bounds) is closed
over; its numeric hyperparameters (rates, scale factors, distribution indices, weights, step
sizes) form its `params` record, a NamedTuple of float32 / int32 scalars that every function takes
as its last argument, as evosax's strategies take theirs. Passed into a jitted program, params are
traced values: one compiled program serves every value of them, and params vmap like seeds.
Left out (None), a function uses `algorithm.params`, the values the options gave.
"""

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from evoloco.genome import Genome


class Evolving(Protocol):
    """What the study reads of every algorithm's state, whatever else the state holds."""

    population: Genome  # leading axis N on every leaf
    objectives: jax.Array  # float32 (N, K), all minimised
    generation: jax.Array  # int32 (): generations accepted so far


class State(NamedTuple):
    """State of the DE family (fixed rates live in the genomes' delta and eta)."""

    population: Genome  # leading axis N on every leaf
    objectives: jax.Array  # float32 (N, K), all minimised
    generation: jax.Array  # int32 (): generations accepted so far


class Proposal(NamedTuple):
    """The DE family's next population before its evaluation."""

    population: Genome  # leading axis N: survivors in place, children elsewhere
    survivors: jax.Array  # bool (N,): slots kept from the current population
    parent: jax.Array  # int32 (N,): slot of each child's main parent a1 (own slot for survivors)
    num_nondominated: jax.Array  # int32 (): first front under the selection objectives


class Info(NamedTuple):
    """Per-generation metrics, the same fields for every algorithm (NaN / zeros where unused)."""

    survivors: jax.Array  # bool (N,): the elite set kept in place this generation
    accepted: jax.Array  # bool (N,): slots that now hold a new child
    num_survivors: jax.Array  # int32 ()
    num_nondominated: jax.Array  # int32 (): first front under the selection objectives
    mean_delta: jax.Array  # float32 (): of the new population (NaN: the algorithm has none)
    mean_eta: jax.Array  # float32 ()
    failed: jax.Array  # bool (N,): children whose evaluation failed


class Algorithm(NamedTuple):
    """The functions the study calls; all pure, jittable and vmappable over experiments.

    `ask` and `tell` are evosax's names for `propose` and `accept`.
    """

    init: Callable[..., Any]
    """(population (N, ...), objectives (N, K), key, params=None) -> state (an `Evolving`)."""
    propose: Callable[..., Any]
    """(state, key, params=None) -> proposal with .population (N, ...), to be evaluated."""
    accept: Callable[..., tuple[Any, Info]]
    """(state, proposal, objectives (N, K), failed bool (N,), params=None) -> (state, Info)."""
    params: Any
    """The runtime hyperparameters the options gave: a NamedTuple of numpy float32 or int32
    values, None where a rule stands instead of a value (e.g. NSGA-II's mutation rate 1 / D)."""
    lowest_rate: float = 0.0
    """The lowest delta or eta a child gets from the self-adaptation rule (docs/self_adaptation.md):
    0.01 for "floor" and "lognormal", else 0 (also where rates are fixed or absent)."""

    @property
    def ask(self) -> Callable[..., Any]:
        """evosax's name for `propose`."""
        return self.propose

    @property
    def tell(self) -> Callable[..., tuple[Any, Info]]:
        """evosax's name for `accept`."""
        return self.accept


class AlgorithmEntry(NamedTuple):
    options: type  # frozen dataclass: the algorithm's options, with defaults
    make: Callable[[int, Any], Algorithm]  # make(pop_size, options); ValueError on bad values


def option(default: Any, doc: str) -> Any:
    """A field of an options record, with its one-line description."""
    return dataclasses.field(default=default, metadata={"doc": doc})


def option_docs(options: type) -> dict[str, str]:
    """{field: its one-line description} of an options record."""
    return {f.name: f.metadata.get("doc", "") for f in dataclasses.fields(options)}


def options_of(cls: type, options: Any) -> Any:
    """`options`, checked to be a `cls`; None: `cls()`, the defaults."""
    if options is None:
        return cls()
    if not isinstance(options, cls):
        raise ValueError(f"options must be a {cls.__name__}, got {type(options).__name__}")
    return options


def real(x: float | None) -> np.ndarray | None:
    """A runtime float32 scalar of a params record (numpy, so that making an algorithm starts no
    device); None stays None."""
    return None if x is None else np.float32(x)


def integer(x: int) -> np.ndarray:
    """A runtime int32 scalar of a params record."""
    return np.int32(x)


def check_size(pop_size: int, population: Genome, objectives: jax.Array) -> None:
    """Refuse a population or objectives of another size than the algorithm was made for."""
    if population.omega.shape[0] != pop_size or objectives.shape[0] != pop_size:
        raise ValueError(
            f"population of {population.omega.shape[0]} with {objectives.shape[0]} objective "
            f"rows; the algorithm was made for {pop_size}"
        )


def no_rates(population: Genome) -> Genome:
    """The population with delta and eta NaN (algorithms without such rates)."""
    return population._replace(
        delta=jnp.full_like(population.delta, jnp.nan), eta=jnp.full_like(population.eta, jnp.nan)
    )


def generation(
    algorithm: Algorithm,
    state: Any,
    key: jax.Array,
    evaluate: Callable[[Genome], tuple[jax.Array, jax.Array]],
    params: Any = None,
) -> tuple[Any, Info]:
    """One generation: `propose`, evaluate the proposal, `accept`.

    Args:
      evaluate: population (leading axis N) -> (objectives (N, K) float32 minimised, failed
        bool (N,)). Called once, on the whole proposal; survivors' values are not used.
      params: the algorithm's runtime hyperparameters; None: `algorithm.params`.
    """
    proposal = algorithm.propose(state, key, params)
    objectives, failed = evaluate(proposal.population)
    return algorithm.accept(state, proposal, objectives, failed, params)


def run(
    algorithm: Algorithm,
    state: Any,
    key: jax.Array,
    evaluate: Callable[[Genome], tuple[jax.Array, jax.Array]],
    generations: int,
    params: Any = None,
) -> tuple[Any, Info]:
    """`generations` generations in a lax.scan, one key each; Info gets a leading axis."""
    return jax.lax.scan(
        lambda s, k: generation(algorithm, s, k, evaluate, params),
        state,
        jax.random.split(key, generations),
    )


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
