"""Self-adapted rates (issue 23): the rules that make a child's delta and eta, compared.

Rules (`algorithms.REPAIRS`): the DE step a1 + N(0,1)(a2 - a3) then "clip" into [0, 1] (the old
default), "reflect", "resample" U(0, 1) where outside, "floor" (clip into [0.01, 1]); or
"lognormal", a1 exp(N(0,1) / sqrt(genes)) into [0.01, 1]. Two measurements, SPANN only:

  quadruped  every rule as its own algorithm group of one compiled study (same seeds, so the
             same initial genomes, paired): final best f1, front size, and which experiments
             kept live rates (a rate collapses when every genome of the population has it
             below study.LOW_RATE); paired t-tests (equation 3.3) of each rule against clip.
  zdt1       each rule on ZDT1 (population 100, 20,000 evaluations, bounds [0, 1], 50
             survivors as in tests/test_algorithms.py), hypervolume (reference (1.1, 1.1))
             against pymoo's NSGA-II on the same seeds.

  XLA_FLAGS=--xla_force_host_platform_device_count=4 nice -n 5 python -m benchmarks.rate_rules \\
      --out benchmarks/results/rate_rules_cpu.json

`--thesis-small RUN_DIR` instead summarises a finished run (e.g. `evoloco study thesis_small`
under the default rule): per algorithm, the experiments whose rates stayed above 1e-3.
"""

import argparse
import contextlib
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.indicators.hv import HV
from pymoo.optimize import minimize
from pymoo.problems import get_problem

from benchmarks.loop import study_config
from benchmarks.throughput import emit, header
from evoloco import algorithms, creature, physics, rundir, stats, study
from evoloco.findings import metrics, statistics

REF = np.array([1.1, 1.1])
ZDT_POP, ZDT_GENERATIONS, ZDT_DIM = 100, 199, 30


@contextlib.contextmanager
def rule_algorithms(rules):
    """SPANN under each rule as its own algorithm name ("spann_<rule>"), for one study."""
    names = {f"spann_{rule}": rule for rule in rules}
    entry = algorithms.ALGORITHMS["spann"]
    algorithms.ALGORITHMS.update({name: entry for name in names})
    try:
        yield names
    finally:
        for name in names:
            del algorithms.ALGORITHMS[name]


def mean_sd(x):
    """[mean, sample sd] of the non-NaN values (findings.statistics.summary)."""
    return list(statistics.summary(x)[1:])


def alive(history) -> np.ndarray:
    """bool (..., ) per experiment: neither rate ever collapsed."""
    gens = history["generation"]
    return (metrics.collapse_generation(history["low_delta"], gens) == 0) & (
        metrics.collapse_generation(history["low_eta"], gens) == 0
    )


def quadruped(args, rules):
    with rule_algorithms(rules) as names:
        config = study_config(
            creature.QuadrupedSpec(),
            physics.Settings(),
            args.population,
            tuple(range(args.seeds)),
            args.steps,
            args.generations,
            (args.architecture,),
            tuple(names),
        )
        config.algorithms = {name: {"repair": rule} for name, rule in names.items()}
        t0 = time.perf_counter()
        s = study.make_study(config)
        state = s.init()
        state, hist = s.advance(state, args.generations)
        hist = {k: np.asarray(v) for k, v in jax.device_get(hist._asdict()).items()}
        seconds = time.perf_counter() - t0
        best_genomes, _ = study.best_genomes(state)
    best_f1 = hist["best_distance"][-1, :, 0]  # (rules, seeds)
    _, front_size, _ = metrics.front_metrics(hist["front_distance"][-1], hist["front_hidden"][-1])
    front_size = front_size[:, 0]
    gens = hist["generation"]
    live = alive(hist)[:, 0]
    clip = rules.index("clip")
    rows = []
    for r, rule in enumerate(rules):
        collapse = {
            rate: metrics.collapse_generation(hist[f"low_{rate}"], gens)[r, 0].tolist()
            for rate in ("delta", "eta")
        }
        best_rates = {
            rate: np.asarray(getattr(best_genomes, rate))[r, 0].tolist()
            for rate in ("delta", "eta")
        }
        rows.append(
            {
                "rule": rule,
                "best_f1": best_f1[r].tolist(),
                "best_f1_mean_sd": mean_sd(best_f1[r]),
                "front_size": front_size[r].tolist(),
                "front_size_mean_sd": mean_sd(front_size[r]),
                "experiments_with_live_rates": int(live[r].sum()),
                "collapse_generation": collapse,  # per seed; 0: never
                "best_genome_rates": best_rates,  # per seed, at the end
                "best_genomes_with_a_rate_below_1e-3": int(
                    np.sum(
                        np.minimum(*(np.asarray(v) for v in best_rates.values())) < study.LOW_RATE
                    )
                ),
                "t_best_f1_vs_clip": None
                if r == clip
                else float(stats.paired_ttest(best_f1[r], best_f1[clip])),
                "t_front_size_vs_clip": None
                if r == clip
                else float(stats.paired_ttest(front_size[r], front_size[clip])),
                # seeds' median, per generation, of the population means and low shares
                "median_mean_delta": np.median(hist["mean_delta"][:, r, 0], -1).tolist(),
                "median_mean_eta": np.median(hist["mean_eta"][:, r, 0], -1).tolist(),
                "mean_low_delta": np.mean(hist["low_delta"][:, r, 0], -1).tolist(),
                "mean_low_eta": np.mean(hist["low_eta"][:, r, 0], -1).tolist(),
            }
        )
    return {
        "setup": (
            f"SPANN, the quadruped (QuadrupedSpec defaults), {args.architecture}, seeds "
            f"0..{args.seeds - 1}, population {args.population}, {args.generations} generations "
            f"of {args.steps} control steps, H = 15; t: equation 3.3 with D = rule - clip over "
            "the paired seeds (|t| > 2.262: p < 0.05, df 9)"
        ),
        "seconds_including_compile": seconds,
        "rows": rows,
    }


def zdt1_objectives(pop):
    x = algorithms.vector_of(pop)
    f1 = x[:, 0]
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], axis=1), jnp.zeros(f1.shape, bool)


def hypervolume(objectives) -> float:
    f = np.asarray(objectives, np.float64)
    return float(HV(ref_point=REF)(f[np.all(f < REF, axis=1)]))


def zdt1(args, rules):
    seeds = tuple(range(args.seeds))
    t0 = time.perf_counter()
    nsga2 = [
        hypervolume(
            minimize(get_problem("zdt1"), NSGA2(pop_size=ZDT_POP), ("n_eval", 20000), seed=s).F
        )
        for s in seeds
    ]
    rows = []
    for rule in rules:
        options = algorithms.SpannOptions(
            bounds=(0.0, 1.0), max_survivors=ZDT_POP // 2, repair=rule
        )
        alg = algorithms.spann(ZDT_POP, options)
        pops = [algorithms.vector_population(jax.random.key(s), ZDT_POP, ZDT_DIM) for s in seeds]
        states = jax.tree.map(
            lambda *x: jnp.stack(x),
            *[alg.init(p, zdt1_objectives(p)[0], jax.random.key(0)) for p in pops],
        )
        run = jax.jit(
            jax.vmap(
                lambda st, k, a=alg: algorithms.run(a, st, k, zdt1_objectives, ZDT_GENERATIONS)
            )
        )
        keys = jnp.stack([jax.random.fold_in(jax.random.key(100), s) for s in seeds])
        final, info = jax.device_get(run(states, keys))
        hv = [hypervolume(o) for o in final.objectives]
        rows.append(
            {
                "rule": rule,
                "hypervolume": hv,
                "hypervolume_mean_sd": mean_sd(hv),
                "t_vs_nsga2": float(stats.paired_ttest(np.asarray(hv), np.asarray(nsga2))),
                "final_mean_delta": np.mean(final.population.delta, -1).tolist(),
                "final_mean_eta": np.mean(final.population.eta, -1).tolist(),
                "final_share_eta_below_1e-3": np.mean(
                    final.population.eta < study.LOW_RATE, -1
                ).tolist(),
                "final_share_delta_below_1e-3": np.mean(
                    final.population.delta < study.LOW_RATE, -1
                ).tolist(),
            }
        )
    return {
        "setup": (
            f"SPANN on ZDT1 (D = {ZDT_DIM}), population {ZDT_POP}, {ZDT_GENERATIONS} generations "
            "(20,000 evaluations), bounds [0, 1], max_survivors 50; NSGA-II: pymoo defaults, "
            f"population {ZDT_POP}, 20,000 evaluations; seeds 0..{args.seeds - 1}; hypervolume "
            "of the final population's points inside the reference (1.1, 1.1); t: equation 3.3, "
            "D = rule - NSGA-II"
        ),
        "nsga2_hypervolume": nsga2,
        "nsga2_hypervolume_mean_sd": mean_sd(nsga2),
        "seconds_including_compile": time.perf_counter() - t0,
        "rows": rows,
    }


def thesis_small(run_dir):
    res = rundir.load_results(run_dir)
    live = alive(res.history)  # (A, T, S)
    best = res.best or {}
    rows = []
    for a, alg in enumerate(res.algorithms):
        has_rates = "repair" in algorithms.option_docs(algorithms.lookup(alg).options)
        low_best = (
            (best["delta"][a] < study.LOW_RATE) | (best["eta"][a] < study.LOW_RATE)
            if best
            else np.zeros(live[a].shape, bool)
        )
        rows.append(
            {
                "algorithm": alg,
                "self_adapted": bool(has_rates),
                "experiments": int(live[a].size),
                "experiments_with_live_rates": int(live[a].sum()),
                "best_genomes_with_a_rate_below_1e-3": int(low_best.sum()),
                **{
                    f"final_mean_{k}": float(np.mean(res.history[k][-1, a]))
                    for k in ("low_delta", "low_eta", "bound_delta", "bound_eta")
                },
            }
        )
    adaptive = [r for r in rows if r["self_adapted"]]
    kept = sum(r["experiments_with_live_rates"] for r in adaptive)
    total = sum(r["experiments"] for r in adaptive)
    repair = {
        r["algorithm"]: (res.config.algorithms.get(r["algorithm"]) or {}).get(
            "repair", algorithms.DEFAULT_REPAIR
        )
        for r in rows
        if r["self_adapted"]
    }
    return {
        "run": str(run_dir),
        "config": {
            "population": res.config.evolution.population,
            "generations": res.config.evolution.generations,
            "steps": res.config.evolution.steps,
            "seeds": res.seeds,
            "architectures": res.architectures,
            "repair": repair,
        },
        "rows": rows,
        "self_adaptive_experiments_with_live_rates": f"{kept} of {total}",
        "share_live": kept / total if total else float("nan"),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rules", nargs="+", default=list(algorithms.REPAIRS))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--architecture", default="NNType0")
    parser.add_argument("--population", type=int, default=20)
    parser.add_argument("--generations", type=int, default=25)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--skip", choices=("quadruped", "zdt1"), default=None)
    parser.add_argument("--thesis-small", default=None, metavar="RUN_DIR")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    result = {**header("rate_rules"), "load_before": list(os.getloadavg())}
    if args.thesis_small:
        result["thesis_small"] = thesis_small(args.thesis_small)
    else:
        if "clip" not in args.rules:
            parser.error("--rules must include clip (the baseline of the t-tests)")
        for part, measure in (("zdt1", zdt1), ("quadruped", quadruped)):
            if args.skip != part:
                result[part] = measure(args, args.rules)
                print(f"rate_rules: {part} done", file=sys.stderr, flush=True)
    result["load_after"] = list(os.getloadavg())
    emit(result, args.out)


if __name__ == "__main__":
    main()
