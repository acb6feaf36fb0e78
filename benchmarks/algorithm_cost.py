"""The algorithms' own cost per generation: SPANN, the NSGA-II and GDE3 baselines, and evosax's
DifferentialEvolution.

Same population (30) and genome size (omega 28 x 23 + rho 15 = 659 numbers); the objective is a
cheap analytic function, so the time is the algorithm's: selection, non-dominated sorting,
variation. Timed for one experiment and for the thesis design's 160 experiments vmapped.

  python -m benchmarks.algorithm_cost --generations 200 --out results.json
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp

from benchmarks.throughput import header
from evoloco import algorithms, genome


def cheap_objectives(pop):
    """(N, 2): a smooth function of the weights for f1, the active hidden units for f2."""
    f1 = -jnp.tanh(jnp.mean(pop.omega, axis=(-1, -2)))
    return jnp.stack([f1, jnp.sum(pop.rho, -1)], -1), jnp.zeros(f1.shape, bool)


def time_scan(fn, *args):
    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


EVOLOCO = ("spann", "nsga2", "gde3")


def ours(name, pop_size, generations, lanes):
    entry = algorithms.lookup(name)
    alg = entry.make(pop_size, entry.options())

    def one(key):
        pop = genome.init_population(key, pop_size)
        state = alg.init(pop, cheap_objectives(pop)[0], jax.random.key(0))

        def gen(state, k):
            return algorithms.generation(alg, state, k, cheap_objectives)[0], None

        state, _ = jax.lax.scan(gen, state, jax.random.split(key, generations))
        return state.objectives

    run = jax.jit(jax.vmap(one))
    return time_scan(run, jax.random.split(jax.random.key(0), lanes)) / generations


def evosax_de(pop_size, generations, lanes):
    from evosax.algorithms import DifferentialEvolution

    template = jnp.zeros(28 * 23 + 15)
    de = DifferentialEvolution(pop_size, template)
    params = de.default_params

    def fitness(x):
        return -jnp.tanh(jnp.mean(x[:, : 28 * 23], -1))

    def one(key):
        x0 = jax.random.normal(key, (pop_size, template.size))
        state = de.init(key, x0, fitness(x0), params)

        def gen(state, k):
            x, state = de.ask(k, state, params)
            state, _ = de.tell(k, x, fitness(x), state, params)
            return state, None

        state, _ = jax.lax.scan(gen, state, jax.random.split(key, generations))
        return state.best_fitness

    run = jax.jit(jax.vmap(one))
    return time_scan(run, jax.random.split(jax.random.key(0), lanes)) / generations


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--generations", type=int, default=200)
    parser.add_argument("--population", type=int, default=30)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    rows = []
    for lanes in (1, 160):
        row = {"lanes": lanes}
        for name in EVOLOCO:
            row[f"{name}_s_per_generation"] = ours(name, args.population, args.generations, lanes)
        try:
            row["evosax_de_s_per_generation"] = evosax_de(args.population, args.generations, lanes)
        except ImportError as err:
            row["evosax_de_s_per_generation"] = None
            row["evosax_error"] = str(err)
        rows.append(row)
        print(json.dumps(row), flush=True)
    result = {
        **header("algorithm_cost"),
        "population": args.population,
        "genome_size": 28 * 23 + 15,
        "generations": args.generations,
        "rows": rows,
    }
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
