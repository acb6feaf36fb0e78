"""evosax strategies as evoloco algorithms: `algorithms.lookup("evosax.cma_es")` and the like.

A strategy evolves the controllers' weights on f1 alone:
  - the parameter vector is the genome's omega flattened ((1 + I + H) * (H + O) values), plus, with
    `switches="evolved"`, H more values z whose signs switch the hidden units (rho_h = [z_h > 0];
    the first population enters as z = rho - 0.5). With `switches="on"` (the default) every
    proposal has all H hidden units on, so f2 = H: the strategies do not see f2 at all;
  - the fitness evosax minimises is the first objective, -f1 (a failed simulation has f1 = 0);
  - distribution-based strategies (CMA-ES, OpenAI-ES, SNES, PGPE, ...) start at the genome of the
    initial population with the best f1; population-based ones (DE, PSO, GA) from the initial
    population as evaluated;
  - the state's `population` and `objectives` are an archive: the N best genomes by f1 evaluated
    so far (the initial population first), so the study's best f1, fronts, checkpoints and best
    genomes read as they do for SPANN's elitist population. The strategy's own state rides along
    in `strategy`; delta and eta of the genomes are NaN (these strategies have no such rates).

Each strategy's options record (`STRATEGIES[name].options`) has `switches`, `std_init` where the
strategy samples with a spread, `optimizer` and `learning_rate` (an optax optimiser) where it
follows an estimated gradient (OpenAI-ES, PGPE, SNES, xNES, SimpleES), and evosax's scalar
parameters of that strategy with evosax's defaults (e.g. DE's `crossover_rate`, CMA-ES's
`c_mean`). The strategy's `init` gets the key given to `init`; generation g's key k is split into
(ask key, tell key).

Runtime (`algorithm.params`, a NamedTuple per strategy): every numeric option. evosax's own
parameters go to the strategy as its `params`; `learning_rate` reaches the optax optimiser through
`optax.inject_hyperparams` (set before every `tell`). Static: `switches`, `optimizer`, and
`std_init` of the strategies that take it as a schedule (OpenAI-ES, ARS, SimpleGA: evosax calls
the schedule itself), where it is compiled in.
"""

import dataclasses
import functools
from typing import Any, Literal, NamedTuple

import evosax.algorithms
import jax
import jax.numpy as jnp
import numpy as np
import optax
from evosax.algorithms.distribution_based.base import DistributionBasedAlgorithm

from evoloco.algorithms.base import Algorithm, AlgorithmEntry, Info, check_size, no_rates
from evoloco.genome import Genome

# evoloco name -> evosax class: the strategies whose constructor needs nothing beyond
# (population_size, solution) and that run here (tests/test_evosax.py runs every one)
_CLASSES = {
    "cma_es": "CMA_ES",
    "sep_cma_es": "Sep_CMA_ES",
    "ma_es": "MA_ES",
    "lm_ma_es": "LM_MA_ES",
    "open_es": "Open_ES",
    "pgpe": "PGPE",
    "snes": "SNES",
    "xnes": "xNES",
    "simple_es": "SimpleES",
    "ars": "ARS",
    "cr_fm_nes": "CR_FM_NES",
    "differential_evolution": "DifferentialEvolution",
    "pso": "PSO",
    "simple_ga": "SimpleGA",
}
_OPTIMIZERS = {"adam": optax.adam, "sgd": optax.sgd}


def _promotion():
    """evosax mixes dtypes implicitly; let it, even where the caller runs with strict promotion."""
    return jax.numpy_dtype_promotion("standard")


def _strong(tree: Any) -> Any:
    """evosax's state with strong dtypes (its Python-number fields trace as weak ones), so that a
    state restored from a checkpoint has the same types and reuses the compiled program."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.result_type(x)), tree)


class State(NamedTuple):
    population: Genome  # (N, ...) the N best genomes by f1 evaluated so far
    objectives: jax.Array  # float32 (N, K) theirs, minimised
    strategy: Any  # the evosax strategy's state (a pytree)
    generation: jax.Array  # int32 ()


class Proposal(NamedTuple):
    population: Genome  # (N, ...) the strategy's candidates as genomes
    candidates: jax.Array  # (N, D) the same as parameter vectors
    strategy: Any  # the evosax state after ask
    tell_key: jax.Array


def _option(name: str, kind: Any, default: Any, doc: str) -> tuple:
    return name, kind, dataclasses.field(default=default, metadata={"doc": doc})


def _options_type(cls_name: str) -> type:
    """The frozen options record of one strategy: only the options it uses."""
    cls = getattr(evosax.algorithms, cls_name)
    with _promotion():
        params = cls(4, jnp.zeros(2)).default_params
    init_args = cls.__init__.__code__.co_varnames
    fields = [
        _option(
            "switches",
            Literal["on", "evolved"],
            "on",
            '"on": every hidden unit switched on (f2 = H); "evolved": H more parameters z, '
            "rho_h = [z_h > 0]",
        )
    ]
    if hasattr(params, "std_init") or "std_schedule" in init_args:
        doc = "initial standard deviation of the search (genome.init draws weights with 1)"
        fields.append(_option("std_init", float, 1.0, doc))
    if "optimizer" in init_args:
        doc = "optax optimiser of the mean's estimated-gradient step"
        fields.append(_option("optimizer", Literal["adam", "sgd"], "adam", doc))
        fields.append(_option("learning_rate", float, 0.01, "its learning rate"))
    for name, value in vars(params).items():
        if name != "std_init" and isinstance(value, bool | int | float):
            doc = f"evosax {cls_name} parameter {name} (evosax's default)"
            fields.append(_option(name, type(value), value, doc))
    return dataclasses.make_dataclass(
        f"{cls_name}Options",
        fields,
        frozen=True,
        namespace={"__doc__": f"Options of evosax's {cls_name} on the controllers' weights."},
    )


def _num_params(population: Genome, switches: str) -> int:
    rows, cols = population.omega.shape[-2:]
    return rows * cols + (population.rho.shape[-1] if switches == "evolved" else 0)


def _to_vectors(population: Genome, switches: str) -> jax.Array:
    """Genomes (N, ...) -> parameter vectors (N, D)."""
    n = population.omega.shape[0]
    flat = population.omega.reshape(n, -1)
    if switches == "evolved":
        flat = jnp.concatenate([flat, population.rho - 0.5], axis=-1)
    return flat


def _to_genomes(vectors: jax.Array, like: Genome, switches: str) -> Genome:
    """Parameter vectors (N, D) -> genomes shaped like `like` (N, ...)."""
    n, (rows, cols), hidden = vectors.shape[0], like.omega.shape[-2:], like.rho.shape[-1]
    omega = vectors[:, : rows * cols].reshape(n, rows, cols).astype(jnp.float32)
    if switches == "evolved":
        rho = (vectors[:, rows * cols :] > 0).astype(jnp.float32)
    else:
        rho = jnp.ones((n, hidden), jnp.float32)
    nan = jnp.full((n,), jnp.nan, jnp.float32)
    return Genome(omega=omega, rho=rho, delta=nan, eta=nan)


def _archive(population, objectives, new_population, new_objectives):
    """The N best by f1 (first objective; NaN last) of the archive and the new candidates; ties
    keep the archive's older members first."""
    n = objectives.shape[0]
    both = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), population, new_population)
    objs = jnp.concatenate([objectives, new_objectives.astype(jnp.float32)])
    key = jnp.where(jnp.isnan(objs[:, 0]), jnp.inf, objs[:, 0])
    best = jnp.argsort(key, stable=True)[:n]
    return jax.tree.map(lambda x: x[best], both), objs[best]


STATIC_OPTIONS = ("switches", "optimizer")  # every other option is a runtime value


def _params_type(options: type) -> type:
    """The runtime params record of a strategy: one field per numeric option."""
    fields = [f.name for f in dataclasses.fields(options) if f.name not in STATIC_OPTIONS]
    return NamedTuple(options.__name__.replace("Options", "Params"), [(f, Any) for f in fields])


def _runtime(value: bool | int | float) -> np.ndarray:
    """An option's value as a runtime scalar of its own type (float32, int32 or bool)."""
    if isinstance(value, bool):
        return np.bool_(value)
    return np.int32(value) if isinstance(value, int) else np.float32(value)


class _Plan(NamedTuple):
    cls_name: str
    pop_size: int
    options: Any  # the options record (its static fields choose the strategy's structure)


@functools.lru_cache(maxsize=64)
def _strategy(plan: _Plan, num_params: int):
    """The evosax strategy object and its default params for one problem size (host side,
    cached, so the same strategy object serves every trace)."""
    cls = getattr(evosax.algorithms, plan.cls_name)
    opts = dataclasses.asdict(plan.options)
    kwargs = {}
    init_args = cls.__init__.__code__.co_varnames
    if "optimizer" in init_args:  # the learning rate is a hyperparameter of its state
        optimizer = optax.inject_hyperparams(_OPTIMIZERS[opts["optimizer"]])
        kwargs["optimizer"] = optimizer(learning_rate=opts["learning_rate"])
    if "std_schedule" in init_args:
        kwargs["std_schedule"] = optax.constant_schedule(opts["std_init"])
    # concrete even when first asked for inside a trace (the cache outlives the trace)
    with _promotion(), jax.ensure_compile_time_eval():
        strategy = cls(plan.pop_size, jnp.zeros(num_params, jnp.float32), **kwargs)
        params = strategy.default_params
    return strategy, params


def _evosax_params(defaults: Any, params: Any) -> Any:
    """evosax's params record with the runtime values of ours in place of its defaults."""
    return defaults.replace(
        **{k: getattr(params, k) for k in params._fields if hasattr(defaults, k)}
    )


def _with_learning_rate(inner: Any, params: Any) -> Any:
    """The strategy's state with the optimiser's learning rate set to params.learning_rate."""
    if "learning_rate" not in params._fields:
        return inner
    opt = inner.opt_state
    rate = jnp.asarray(params.learning_rate, jnp.float32)
    return inner.replace(
        opt_state=opt._replace(hyperparams={**opt.hyperparams, "learning_rate": rate})
    )


def _init(
    plan: _Plan,
    defaults_p: Any,
    population: Genome,
    objectives: jax.Array,
    key: jax.Array,
    params: Any = None,
) -> State:
    check_size(plan.pop_size, population, objectives)
    p = defaults_p if params is None else params
    switches = plan.options.switches
    strategy, defaults = _strategy(plan, _num_params(population, switches))
    population = no_rates(population)
    vectors = _to_vectors(population, switches)
    fitness = objectives[:, 0].astype(jnp.float32)
    evo = _evosax_params(defaults, p)
    with _promotion():
        if isinstance(strategy, DistributionBasedAlgorithm):
            best = jnp.argmin(jnp.where(jnp.isnan(fitness), jnp.inf, fitness))
            inner = strategy.init(key, vectors[best], evo)
        else:
            inner = strategy.init(key, vectors, fitness, evo)
    inner = _with_learning_rate(inner, p)
    return State(population, objectives.astype(jnp.float32), _strong(inner), jnp.int32(0))


def _propose(
    plan: _Plan, defaults_p: Any, state: State, key: jax.Array, params: Any = None
) -> Proposal:
    p = defaults_p if params is None else params
    switches = plan.options.switches
    strategy, defaults = _strategy(plan, _num_params(state.population, switches))
    ask_key, tell_key = jax.random.split(key)
    with _promotion():
        candidates, inner = strategy.ask(ask_key, state.strategy, _evosax_params(defaults, p))
    population = _to_genomes(candidates, state.population, switches)
    return Proposal(population, candidates, inner, tell_key)


def _accept(
    plan: _Plan,
    defaults_p: Any,
    state: State,
    proposal: Proposal,
    objectives: jax.Array,
    failed: jax.Array,
    params: Any = None,
) -> tuple[State, Info]:
    p = defaults_p if params is None else params
    strategy, defaults = _strategy(plan, proposal.candidates.shape[-1])
    fitness = objectives[:, 0].astype(jnp.float32)
    inner = _with_learning_rate(proposal.strategy, p)
    with _promotion():
        inner, _ = strategy.tell(
            proposal.tell_key, proposal.candidates, fitness, inner, _evosax_params(defaults, p)
        )
    population, kept = _archive(state.population, state.objectives, proposal.population, objectives)
    n = plan.pop_size
    info = Info(
        survivors=jnp.zeros(n, bool),
        accepted=jnp.ones(n, bool),
        num_survivors=jnp.int32(0),
        num_nondominated=jnp.int32(0),
        mean_delta=jnp.float32(jnp.nan),
        mean_eta=jnp.float32(jnp.nan),
        failed=jnp.asarray(failed, bool),
    )
    return State(population, kept, _strong(inner), state.generation + 1), info


def _maker(name: str, cls_name: str):
    def make(pop_size: int, options: Any = None) -> Algorithm:
        entry = STRATEGIES[name]
        options = entry.options() if options is None else options
        if not isinstance(options, entry.options):
            raise ValueError(
                f"options must be a {entry.options.__name__}, got {type(options).__name__}"
            )
        if getattr(options, "std_init", 1.0) <= 0 or getattr(options, "learning_rate", 1.0) <= 0:
            raise ValueError("std_init and learning_rate must be > 0")
        try:  # evosax asserts its constraints (e.g. an even population for OpenAI-ES)
            with _promotion():
                getattr(evosax.algorithms, cls_name)(pop_size, jnp.zeros(2))
        except AssertionError as err:
            raise ValueError(f"evosax {cls_name}, population {pop_size}: {err}") from None
        plan = _Plan(cls_name, pop_size, options)
        params_type = _PARAMS[name]
        params = params_type(*(_runtime(getattr(options, f)) for f in params_type._fields))
        return Algorithm(
            init=functools.partial(_init, plan, params),
            propose=functools.partial(_propose, plan, params),
            accept=functools.partial(_accept, plan, params),
            params=params,
        )

    return make


STRATEGIES: dict[str, AlgorithmEntry] = {
    name: AlgorithmEntry(_options_type(c), _maker(name, c)) for name, c in _CLASSES.items()
}
"""The supported strategies by their evoloco names (without the "evosax." prefix)."""

_PARAMS = {name: _params_type(entry.options) for name, entry in STRATEGIES.items()}
