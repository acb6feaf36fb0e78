"""Scaling of one study over devices: strong (fixed total population) and weak (fixed per device).

Each shape POPxEXPERIMENTS is a study of EXPERIMENTS SPANN experiments (NNType3) of POP creatures,
so a generation simulates POP x EXPERIMENTS creatures, sharded over D devices (evoloco.devices):
  strong   the same shapes at every device count (thesis design 30x160 = 4,800 worlds; 32x2048 =
           65,536): seconds per generation, speed-up and efficiency against 1 device
  weak     POP x (EXPERIMENTS x D): the same work per device at every device count
For each row, the communication of one generation: the collectives that XLA put into the compiled
program that evaluates one generation (`study.init`, whose only sharded part is the same flat
evaluation as a generation's), with the bytes of their results.

On a CPU, --host-devices N splits the host into N XLA devices. They share its cores, but one XLA
CPU device runs a study on about one core, so more devices do speed it up (NOTES.md):
  python -m benchmarks.scaling --host-devices 4 --devices 1,2,4 --strong 16x16 --weak 16x4 \\
      --steps 10 --out benchmarks/results/scaling_cpu.json
(the JSON is rewritten after every row, so a run cut short keeps the rows it measured)
On a machine with 8 GPUs (the defaults):
  python -m benchmarks.scaling --out benchmarks/results/scaling_h100x8.json
"""

import argparse
import json
import os
import time


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--impl", default="jax", choices=("jax", "warp"))
    parser.add_argument("--devices", default="1,2,4,8", help="device counts, e.g. 1,2,4,8")
    parser.add_argument("--strong", default="30x160,32x2048", help="POPxEXPERIMENTS,... (total)")
    parser.add_argument("--weak", default="32x256", help="POPxEXPERIMENTS per device,...")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--generations", type=int, default=2, help="timed generations")
    parser.add_argument("--max-batch", type=int, default=None, help="run.max_batch (per device)")
    parser.add_argument("--host-devices", type=int, default=None, help="CPU: split into N devices")
    parser.add_argument("--out", default=None)
    return parser.parse_args(argv)


ARGS = parse_args()
if ARGS.host_devices:  # must come before JAX starts
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={ARGS.host_devices}"
    os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.loop import study_config  # noqa: E402
from benchmarks.throughput import header  # noqa: E402
from evoloco import devices, rollout, study  # noqa: E402


def bench(spec, settings, population, experiments, on, steps, generations, max_batch):
    """Seconds per generation of one study on the devices `on`, and its communication."""
    config = study_config(spec, settings, population, range(experiments), steps, generations)
    s = study.make_study(config, max_batch=max_batch, on=on)
    t0 = time.perf_counter()
    compiled = s.init.lower().compile()
    compile_s = time.perf_counter() - t0
    comm = devices.collectives(compiled.as_text())
    state = jax.block_until_ready(compiled())
    state, _ = jax.block_until_ready(s.advance(state, generations))  # compile + warm up
    t0 = time.perf_counter()
    state, hist = jax.block_until_ready(s.advance(state, generations))
    per_gen = (time.perf_counter() - t0) / generations
    batch = population * experiments
    return {
        "devices": len(on),
        "population": population,
        "experiments": experiments,
        "batch": batch,
        "per_device": devices.shard_size(batch, len(on)),
        "init_compile_s": compile_s,
        "seconds_per_generation": per_gen,
        "env_steps_per_s": batch * steps / per_gen,
        "communication_per_generation": comm,
        "communication_bytes_per_generation": sum(c["bytes"] for c in comm.values()),
        "failed": int(np.asarray(hist.failed).sum()),
    }


def shapes(text):
    return [tuple(int(v) for v in s.split("x")) for s in text.split(",") if s]


def main():
    args = ARGS
    spec, settings = rollout.options(impl=args.impl)
    counts = [int(c) for c in args.devices.split(",")]
    available = len(jax.local_devices())
    result = {
        **header("scaling"),
        "impl": args.impl,
        "steps": args.steps,
        "max_batch_per_device": args.max_batch or rollout.default_max_batch(),
        "available_devices": available,
        "communication_note": "collectives of the compiled program of one flat evaluation "
        "(study.init), bytes of their results; a generation runs the same evaluation once",
        "strong": [],
        "weak": [],
    }
    runs = [("strong", p, e, d) for p, e in shapes(args.strong) for d in counts]
    runs += [("weak", p, e * d, d) for p, e in shapes(args.weak) for d in counts]
    for kind, population, experiments, count in runs:
        if count > available:
            continue
        row = {"devices": count, "population": population, "experiments": experiments}
        try:
            row = bench(
                spec,
                settings,
                population,
                experiments,
                devices.select(count),
                args.steps,
                args.generations,
                args.max_batch,
            )
        except Exception as err:
            row["error"] = f"{type(err).__name__}: {str(err)[:300]}"
        base = next(
            (r for r in result[kind] if r["devices"] == counts[0] and "error" not in r), None
        )
        if base is not None and "error" not in row:
            work = row["batch"] / base["batch"]  # 1 for strong scaling
            speedup = work * base["seconds_per_generation"] / row["seconds_per_generation"]
            row["speedup"] = speedup
            row["efficiency"] = speedup / (row["devices"] / base["devices"])
        result[kind].append(row)
        print(kind, json.dumps(row), flush=True)
        if args.out:  # after every row: a run cut short keeps what it measured
            with open(args.out, "w") as f:
                json.dump(result, f, indent=1)
    print(f"\n{result['device']}  impl={args.impl}  steps={args.steps}")
    print(f"{'':6} {'dev':>3} {'batch':>7} {'s/gen':>8} {'speedup':>7} {'eff':>5} {'comm B':>8}")
    for kind in ("strong", "weak"):
        for r in result[kind]:
            if "error" in r:
                print(f"{kind:6} {r['devices']:>3} {r['error'][:60]}")
                continue
            print(
                f"{kind:6} {r['devices']:>3} {r['batch']:>7} {r['seconds_per_generation']:>8.3f} "
                f"{r.get('speedup', 1.0):>7.2f} {r.get('efficiency', 1.0):>5.2f} "
                f"{r['communication_bytes_per_generation']:>8}"
            )
    return result


if __name__ == "__main__":
    main()
