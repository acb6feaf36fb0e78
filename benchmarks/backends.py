"""Physics backends side by side in one process: `rollout.evaluate`'s env-steps/s for each, the
same population and episode, timed in interleaved rounds (the machine may be shared: compare the
ratios, measured under the same load, more than the absolute numbers).

One env-step is one control step (`substeps` physics steps) of one creature, NNType3, H = 15.

  python -m benchmarks.backends --impls c,rollout --batches 32,128,1024 --steps 100 --rounds 5 \
      --out benchmarks/results/backends_rollout_cpu.json
"""

import argparse
import os
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.throughput import emit, header
from evoloco import genome, physics, rollout
from evoloco.physics import mujoco_c


def compiled_evaluate(impl: str, batch: int, steps: int):
    """`run(population) -> Fitness`: rollout.evaluate's program for `impl`, compiled."""
    engine = physics.prepare(*rollout.options(impl=impl), batch)
    arch = jnp.full((batch,), 3, jnp.int32)
    pop = genome.init_population(jax.random.key(0), batch)
    lowered = rollout._evaluate_jit.lower(engine, pop, arch, steps, batch)
    program = lowered.compile()
    return lambda p: program(engine, p, arch)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--impls", default="c,rollout", help="backends, the first the baseline")
    parser.add_argument("--batches", default="32,128,1024")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=5, help="timed calls of each, interleaved")
    parser.add_argument("--out", default=None, help="JSON path")
    args = parser.parse_args(argv)
    impls = args.impls.split(",")
    for impl in impls:
        physics.Settings(impl=impl)  # an unknown name: its one-line error before any work
    result = {
        **header("backends"),
        "impls": impls,
        "steps": args.steps,
        "rounds": args.rounds,
        "threads": mujoco_c.num_threads(),
        "load_average_at_start": os.getloadavg(),
        "rows": [],
    }
    pop_key = jax.random.key(1)
    for batch in [int(b) for b in args.batches.split(",")]:
        pop = genome.init_population(pop_key, batch)
        runs = {impl: compiled_evaluate(impl, batch, args.steps) for impl in impls}
        distance = {impl: np.asarray(run(pop).distance) for impl, run in runs.items()}  # warm-up
        seconds = {impl: [] for impl in impls}
        for r in range(args.rounds):
            order = impls if r % 2 == 0 else impls[::-1]  # neither always goes first
            for impl in order:
                t0 = time.perf_counter()
                jax.block_until_ready(runs[impl](pop))
                seconds[impl].append(time.perf_counter() - t0)
        row = {"batch": batch}
        base = impls[0]
        for impl in impls:
            median = statistics.median(seconds[impl])
            row[impl] = {
                "seconds": seconds[impl],
                "env_steps_per_s_median": batch * args.steps / median,
                "env_steps_per_s_best": batch * args.steps / min(seconds[impl]),
                "median_distance": float(np.median(distance[impl])),
            }
        for impl in impls[1:]:
            per_round = [b / s for b, s in zip(seconds[base], seconds[impl], strict=True)]
            row[f"speed_{impl}_over_{base}"] = {
                "median": statistics.median(per_round),
                "min": min(per_round),
                "max": max(per_round),
            }
            row[f"max_abs_distance_diff_{impl}_{base}"] = float(
                np.max(np.abs(distance[impl] - distance[base]))
            )
        result["rows"].append(row)
        print(
            f"batch {batch}: "
            + ", ".join(f"{i} {row[i]['env_steps_per_s_median']:,.0f}" for i in impls)
            + " env-steps/s (median); "
            + ", ".join(
                f"{i}/{base} {row[f'speed_{i}_over_{base}']['median']:.3f}" for i in impls[1:]
            ),
            flush=True,
        )
    result["load_average_at_end"] = os.getloadavg()
    # the verdict: a backend is faster than the baseline where it was in every round at every batch
    result["faster_than_" + impls[0]] = {
        impl: all(row[f"speed_{impl}_over_{impls[0]}"]["min"] > 1 for row in result["rows"])
        for impl in impls[1:]
    }
    emit(result, args.out)
    return result


if __name__ == "__main__":
    main()
