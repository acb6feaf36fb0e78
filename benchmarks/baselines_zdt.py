"""evoloco's NSGA-II and GDE3 (and SPANN) against pymoo's NSGA-II and GDE3 on ZDT1, ZDT2, ZDT3.

30 variables in [0, 1], population 100, 20,000 evaluations (the initial 100 and 199 generations of
100), the same seeds on both sides (paired by seed number: the two libraries draw differently),
hypervolume of the final population against the reference point (1.1, 1.1) by pymoo's HV.
pymoo runs at its defaults, but for GDE3 CR = F = 0.5 (evoloco's, jMetal's; pymoo draws F from
U(0, 1) by default). SPANN runs with max_survivors 50, as tests/test_algorithms.py does, against
pymoo's NSGA-II.

Each row says whether evoloco's mean hypervolume is within 3% of pymoo's (ratio >= 0.97), and
counts the collapsed runs of each side (hypervolume below half of pymoo's median: the whole
population at one end of the front, as GDE3 at CR = F = 0.5 does on ZDT2 in pymoo as in evoloco
in some seeds), with Fisher's exact test of the two counts. The verdict: NSGA-II within 3% on
every problem; GDE3 within 3% on the median, its collapses not significantly more frequent
(Fisher p >= 0.05), on every problem.

  python -m benchmarks.baselines_zdt --seeds 20 --out benchmarks/results/baselines_zdt_cpu.json
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats
from pymoo.algorithms.moo.gde3 import GDE3
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.indicators.hv import HV
from pymoo.optimize import minimize
from pymoo.problems import get_problem

from benchmarks.throughput import emit, header
from evoloco import algorithms

REFERENCE = (1.1, 1.1)
POPULATION, GENERATIONS, DIM = 100, 199, 30  # 100 + 199 x 100 = 20,000 evaluations
TOLERANCE = 0.03
OPTIONS = {
    "nsga2": {"bounds": (0.0, 1.0)},
    "gde3": {"bounds": (0.0, 1.0)},
    "spann": {"bounds": (0.0, 1.0), "max_survivors": POPULATION // 2},
}
PYMOO = {
    "nsga2": lambda population: NSGA2(pop_size=population),
    "gde3": lambda population: GDE3(pop_size=population, CR=0.5, F=0.5),
}


def zdt(name: str):
    """ZDT1, 2 or 3 (Zitzler, Deb & Thiele 2000) on vector genomes: pop -> ((N, 2), failed)."""

    def evaluate(pop):
        x = algorithms.vector_of(pop)
        f1 = x[:, 0]
        g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
        r = f1 / g
        h = {
            "zdt1": 1.0 - jnp.sqrt(r),
            "zdt2": 1.0 - r**2,
            "zdt3": 1.0 - jnp.sqrt(r) - r * jnp.sin(10.0 * jnp.pi * f1),
        }[name]
        return jnp.stack([f1, g * h], axis=1), jnp.zeros(f1.shape, bool)

    return evaluate


def hypervolume(objectives: np.ndarray) -> float:
    """pymoo's HV of the rows inside the reference point (0 where none is)."""
    objectives = np.asarray(objectives, np.float64)
    inside = objectives[np.all(objectives < np.asarray(REFERENCE), axis=1)]
    return float(HV(ref_point=np.asarray(REFERENCE))(inside)) if len(inside) else 0.0


def evoloco_runs(
    algorithm: str, problem: str, seeds, population=POPULATION, generations=GENERATIONS, **options
):
    """Final hypervolume of evoloco's `algorithm` per seed (vmapped over the seeds)."""
    entry = algorithms.lookup(algorithm)
    alg = entry.make(population, entry.options(**{**OPTIONS[algorithm], **options}))
    evaluate = zdt(problem)

    def one(seed):
        pop = algorithms.vector_population(jax.random.key(seed), population, DIM)
        state = alg.init(pop, evaluate(pop)[0], jax.random.key(0))
        key = jax.random.fold_in(jax.random.key(seed), 1)
        return algorithms.run(alg, state, key, evaluate, generations)[0].objectives

    final = jax.jit(jax.vmap(one))(jnp.asarray(seeds, jnp.uint32))
    return [hypervolume(o) for o in np.asarray(final)]


def pymoo_runs(algorithm: str, problem: str, seeds, population=POPULATION, evaluations=None):
    """Final hypervolume of pymoo's `algorithm` per seed."""
    evaluations = evaluations or population * (GENERATIONS + 1)
    out = []
    for seed in seeds:
        alg = PYMOO[algorithm](population)
        res = minimize(get_problem(problem), alg, ("n_eval", evaluations), seed=int(seed))
        out.append(hypervolume(res.F))
    return out


def verdict(rows: list[dict]) -> str:
    """NSGA-II: mean within 3% of pymoo's; GDE3: median within 3%, collapses not significantly
    more frequent (Fisher p >= 0.05); on every problem."""
    failed = [
        f"{r['problem']} {r['evoloco']}"
        for r in rows
        if (r["evoloco"] == "nsga2" and not r["within_3_percent"])
        or (
            r["evoloco"] == "gde3"
            and not (r["median_within_3_percent"] and r["fisher_p_more_collapses"] >= 0.05)
        )
    ]
    if failed:
        return "does not hold on: " + ", ".join(failed)
    return (
        "holds: NSGA-II within 3% of pymoo's mean, GDE3 within 3% of its median with no "
        "significantly more collapses, on ZDT1, ZDT2 and ZDT3"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    seeds = list(range(args.seeds))
    rows = []
    for problem in ("zdt1", "zdt2", "zdt3"):
        theirs = {name: pymoo_runs(name, problem, seeds) for name in PYMOO}
        for name in ("nsga2", "gde3", "spann"):
            t0 = time.perf_counter()
            ours = evoloco_runs(name, problem, seeds)
            seconds = time.perf_counter() - t0
            reference = "gde3" if name == "gde3" else "nsga2"
            ratio = float(np.mean(ours) / np.mean(theirs[reference]))
            median_ratio = float(np.median(ours) / np.median(theirs[reference]))
            low = 0.5 * float(np.median(theirs[reference]))
            collapsed = [int(np.sum(np.asarray(x) < low)) for x in (ours, theirs[reference])]
            table = [[c, len(seeds) - c] for c in collapsed]
            fisher = float(scipy.stats.fisher_exact(table, alternative="greater").pvalue)
            row = {
                "problem": problem,
                "evoloco": name,
                "pymoo": reference,
                "evoloco_hv": ours,
                "pymoo_hv": theirs[reference],
                "evoloco_mean": float(np.mean(ours)),
                "pymoo_mean": float(np.mean(theirs[reference])),
                "ratio": ratio,
                "within_3_percent": bool(ratio >= 1.0 - TOLERANCE),
                "evoloco_median": float(np.median(ours)),
                "pymoo_median": float(np.median(theirs[reference])),
                "median_ratio": median_ratio,
                "median_within_3_percent": bool(median_ratio >= 1.0 - TOLERANCE),
                "collapsed_below": low,
                "evoloco_collapsed": collapsed[0],
                "pymoo_collapsed": collapsed[1],
                "fisher_p_more_collapses": fisher,
                "evoloco_seconds_incl_compile": round(seconds, 2),
            }
            rows.append(row)
            print(
                f"{problem} {name}: {row['evoloco_mean']:.4f} vs pymoo {reference} "
                f"{row['pymoo_mean']:.4f} (ratio {ratio:.4f}, medians {median_ratio:.4f}, "
                f"collapsed {collapsed[0]} vs {collapsed[1]}, p {fisher:.3f})",
                flush=True,
            )
    result = {
        **header("baselines_zdt"),
        "reference_point": list(REFERENCE),
        "population": POPULATION,
        "evaluations": POPULATION * (GENERATIONS + 1),
        "variables": DIM,
        "seeds": seeds,
        "pymoo_gde3": "GDE3(pop_size=100, CR=0.5, F=0.5)",
        "pymoo_nsga2": "NSGA2(pop_size=100)",
        "tolerance": TOLERANCE,
        "rows": rows,
        "verdict": verdict(rows),
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
