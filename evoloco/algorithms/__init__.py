"""The evolutionary algorithms, one module per family:

- `base`: the shapes every algorithm shares (Algorithm, State, Proposal, Info, `generation`,
  `run`) and vector genomes;
- `de`: the DE family of SPEC section 4 (SPANN, PDE, SDE, a weighted-sum EMO);
- `baselines` and `operators`: NSGA-II and GDE3, with SBX, polynomial and bit-flip mutation;
- `evosax_strategies`: evosax's strategies (an optional extra, imported on first use);
- `registry`: the algorithms by the names configs use, and `lookup`.

An algorithm is `make(pop_size, options)` -> `Algorithm(init, propose, accept, params)`; its
numeric hyperparameters are the runtime record `params`, so one compiled program serves every value
of them. `ask` and `tell` are evosax's names for `propose` and `accept`. A run of SPANN on the
quadruped, from Python (docs/api.md has the same loop with `algorithms.generation`):

```python
import jax
import evoloco
from evoloco import algorithms, genome
config = evoloco.load_config("quick", ["evolution.population=8", "evolution.steps=20"])
evaluate = evoloco.make_evaluator(config, "NNType3")  # Genome (8, ...) -> (8, 2), (8,)
spann = algorithms.spann(8)
pop = genome.init_population(jax.random.key(0), 8)
state = spann.init(pop, jax.jit(evaluate)(pop)[0], jax.random.key(1))
@jax.jit
def step(state, key, params):  # params traced: one program serves every value of them
    proposal = spann.ask(state, key, params)
    return spann.tell(state, proposal, *evaluate(proposal.population), params)
for g in range(3):
    state, info = step(state, jax.random.fold_in(jax.random.key(2), g), spann.params)
    print(g, float(-state.objectives[:, 0].min()), int(info.num_nondominated))
```

`spann.params._replace(min_survivors=np.int32(4))` (or PDE's `crossover_rate`, NSGA-II's
`crossover_eta`, ...) runs through the same compiled `step`.
"""

from evoloco.algorithms.base import (
    Algorithm,
    AlgorithmEntry,
    Evolving,
    Info,
    Proposal,
    State,
    generation,
    option_docs,
    run,
    vector_of,
    vector_population,
)
from evoloco.algorithms.baselines import (
    BASELINE_MIN_POPULATION,
    Gde3Options,
    Gde3Params,
    Nsga2Options,
    Nsga2Params,
    Offspring,
    RankedState,
    crowded_best,
    gde3,
    nsga2,
)
from evoloco.algorithms.de import (
    DEFAULT_REPAIR,
    DEFAULT_VARIATION,
    PDE_CROSSOVER_RATE,
    PDE_MUTATION_RATE,
    RATE_FLOOR,
    REPAIRS,
    DeParams,
    PdeOptions,
    Repair,
    SdeOptions,
    Selection,
    SpannOptions,
    Variation,
    WeightedSumOptions,
    child_rates,
    children,
    lognormal_tau,
    lowest_rate,
    parent_triples,
    pde,
    repair_rates,
    sde,
    selection_objectives,
    spann,
    survivors_of,
    weighted_sum,
)
from evoloco.algorithms.operators import (
    SBX_EPS,
    SBX_VARIABLE_RATE,
    bitflip,
    polynomial_mutation,
    sbx,
)
from evoloco.algorithms.registry import (
    ALGORITHMS,
    EVOSAX_INSTALL,
    EVOSAX_PREFIX,
    THESIS_ALGORITHMS,
    evosax_names,
    lookup,
    unknown_algorithm,
)

__all__ = [
    "ALGORITHMS",
    "BASELINE_MIN_POPULATION",
    "DEFAULT_REPAIR",
    "DEFAULT_VARIATION",
    "EVOSAX_INSTALL",
    "EVOSAX_PREFIX",
    "PDE_CROSSOVER_RATE",
    "PDE_MUTATION_RATE",
    "RATE_FLOOR",
    "REPAIRS",
    "SBX_EPS",
    "SBX_VARIABLE_RATE",
    "THESIS_ALGORITHMS",
    "Algorithm",
    "AlgorithmEntry",
    "DeParams",
    "Evolving",
    "Gde3Options",
    "Gde3Params",
    "Info",
    "Nsga2Options",
    "Nsga2Params",
    "Offspring",
    "PdeOptions",
    "Proposal",
    "RankedState",
    "Repair",
    "SdeOptions",
    "Selection",
    "SpannOptions",
    "State",
    "Variation",
    "WeightedSumOptions",
    "bitflip",
    "child_rates",
    "children",
    "crowded_best",
    "evosax_names",
    "gde3",
    "generation",
    "lognormal_tau",
    "lookup",
    "lowest_rate",
    "nsga2",
    "option_docs",
    "parent_triples",
    "pde",
    "polynomial_mutation",
    "repair_rates",
    "run",
    "sbx",
    "sde",
    "selection_objectives",
    "spann",
    "survivors_of",
    "unknown_algorithm",
    "vector_of",
    "vector_population",
    "weighted_sum",
]
