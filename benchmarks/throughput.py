"""Throughput of `rollout.evaluate` against plain mjx.step and plain MuJoCo in C.

One env-step is one control step (`substeps` physics steps) of one creature. For each batch size:
  evaluate   : rollout.evaluate, NNType3, H = 15 (sense -> controller -> servo targets -> physics)
  mjx_step   : the engine's own limit: a lax.scan of vmapped mjx.step with constant commands,
               same model, implementation, batch and substeps
  memory     : XLA's compiled memory analysis of evaluate (arguments + temporaries) per individual
and once: plain MuJoCo in C on all host cores via mujoco.batch with the same controller in NumPy.

  python -m benchmarks.throughput --impl jax --batches 1024,4096 --steps 200 --out results.json
  python -m benchmarks.throughput --impl c --batches 32,128,1024 --steps 100 --c-batch 1024
      (impl c or rollout: evaluate against plain C alone; no mjx_step rows)
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from evoloco import creature, genome, physics, rollout
from evoloco.physics import mjx_warp


def device_name() -> str:
    dev = jax.devices()[0]
    if dev.platform == "gpu":
        try:
            out = subprocess.run(
                ["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"],
                capture_output=True,
                text=True,
                check=True,
            )
            return out.stdout.strip().splitlines()[0]
        except (OSError, subprocess.CalledProcessError):
            return dev.device_kind
    return f"cpu: {platform.processor() or platform.machine()} x{os.cpu_count()}"


def versions() -> dict:
    from importlib.metadata import version

    import mujoco.mjx as mjx_mod  # noqa: F401

    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "warp-lang"):
        try:
            out[pkg] = version(pkg)
        except Exception:
            out[pkg] = None
    return out


def command_line() -> str:
    """How this process was started: `python -m benchmarks.NAME ARGS` for a benchmark module."""
    script = sys.argv[0]
    if script.endswith(".py"):
        script = f"-m benchmarks.{os.path.basename(script)[:-3]}"
    return " ".join(["python", script, *sys.argv[1:]])


def header(benchmark: str) -> dict:
    """What every result JSON starts with: benchmark, command, device, versions, date."""
    return {
        "benchmark": benchmark,
        "command": command_line(),
        "device": device_name(),
        "versions": versions(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def emit(result: dict, out: str | None) -> None:
    """Print a result JSON, and write it to `out` too where given."""
    text = json.dumps(result, indent=1)
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text + "\n")


def timed(fn, *args, repeats=2):
    """(first call seconds incl. compile, best of `repeats` later calls)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best


def bench_evaluate(engine, batch, steps, key, repeats=2):
    """rollout.evaluate's program on `engine` (physics.prepare for `batch`), `batch` creatures."""
    pop = genome.init_population(key, batch)
    arch = jnp.full((batch,), 3, jnp.int32)
    fn = rollout._evaluate_jit
    compiled = fn.lower(engine, pop, arch, steps, batch).compile()
    mem = compiled.memory_analysis()
    mem_bytes = None
    if mem is not None:
        mem_bytes = int(
            mem.argument_size_in_bytes + mem.temp_size_in_bytes + mem.output_size_in_bytes
        )
    first, best = timed(lambda p: fn(engine, p, arch, steps, batch), pop, repeats=repeats)
    fit = fn(engine, pop, arch, steps, batch)
    return {
        "compile_and_first_s": first,
        "run_s": best,
        "env_steps_per_s": batch * steps / best,
        "memory_bytes": mem_bytes,
        "bytes_per_individual": None if mem_bytes is None else mem_bytes / batch,
        "failed": int(fit.failed.sum()),
        "median_distance": float(jnp.median(fit.distance)),
    }


def bench_mjx_step(engine, batch, steps, diverse=False, repeats=2, fused=False):
    """Plain mjx.step with constant commands on an MJX `engine` (physics.prepare for `batch`):
    the same 1 rad/s for every world, or (`diverse`) a random constant command per world, so that
    worlds differ as they do under evaluate. `fused` (impl warp): a control step's substeps in
    one foreign call (`mjx_warp.warp_steps`), as evaluate steps them."""
    spec, phys = engine.spec, engine.physics
    if engine.batch is not None:  # the home holds the batch (warp)
        data = phys.home
    else:
        data = jax.vmap(lambda _: phys.home)(jnp.arange(batch))
    if diverse:
        ctrl = jax.random.uniform(jax.random.key(1), (batch, 8), minval=-5.0, maxval=5.0)
    else:
        ctrl = jnp.full((batch, 8), 1.0, jnp.float32)
    data = data.replace(ctrl=ctrl)
    step = jax.vmap(mjx.step, in_axes=(None, 0))
    substeps = jax.vmap(mjx_warp.warp_steps(spec.substeps), in_axes=(None, 0)) if fused else None

    @jax.jit
    def run(model, d):
        def control(d, _):
            if fused:
                return substeps(model, d), None
            return jax.lax.fori_loop(0, spec.substeps, lambda _, x: step(model, x), d), None

        with jax.numpy_dtype_promotion("standard"):
            d, _ = jax.lax.scan(control, d, None, length=steps)
        return d.qpos

    first, best = timed(run, phys.model, data, repeats=repeats)
    return {"compile_and_first_s": first, "run_s": best, "env_steps_per_s": batch * steps / best}


def bench_c(spec, batch, steps, nthread=0):
    """Plain MuJoCo in C on all host cores (mujoco.batch) with the controller in NumPy."""
    from mujoco import batch as mjbatch

    model = creature.build_model(spec)
    sims = mjbatch.Batch(model, nsim=batch, nthread=nthread)
    qpos, ctrl = sims.bind("qpos"), sims.bind("ctrl")
    sensordata = sims.bind("sensordata")
    qpos[:] = model.key_qpos[0]
    sims.forward()
    rng = np.random.default_rng(0)
    h, i = 15, 12
    omega = rng.normal(size=(batch, 1 + i + h, h + 8)).astype(np.float64)
    rho = (rng.random((batch, h)) < 0.5).astype(np.float64)
    qidx = creature.joint_qpos_indices(model)
    context = np.zeros((batch, h))
    t0 = time.perf_counter()
    for _ in range(steps):
        x = np.concatenate([qpos[:, qidx], (sensordata[:, 8:12] > 0)], axis=1)
        a_h = omega[:, 0, :h] + np.einsum("bi,bij->bj", x, omega[:, 1 : 1 + i, :h])
        a_h += np.einsum("bi,bij->bj", context, omega[:, 1 + i :, :h])
        context = rho / (1 + np.exp(-a_h))
        a_o = omega[:, 0, h:] + np.einsum("bi,bij->bj", x, omega[:, 1 : 1 + i, h:])
        a_o += np.einsum("bi,bij->bj", context, omega[:, 1 + i :, h:])
        ctrl[:] = 10 / (1 + np.exp(-a_o)) - 5
        sims.step(nstep=spec.substeps)
    elapsed = time.perf_counter() - t0
    return {
        "run_s": elapsed,
        "env_steps_per_s": batch * steps / elapsed,
        "threads": sims.nthread,
        "batch": batch,
        "steps": steps,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--impl", default="jax", choices=physics.IMPLS)
    parser.add_argument("--batches", default="1024,4096,16384,65536,131072")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--iterations", type=int, default=None, help="solver iterations")
    parser.add_argument("--c-batch", type=int, default=2048, help="0 skips the C baseline")
    parser.add_argument("--c-steps", type=int, default=100)
    parser.add_argument("--skip-plain", action="store_true", help="skip plain mjx.step")
    parser.add_argument("--out", default=None, help="JSON path")
    args = parser.parse_args(argv)
    options = {"impl": args.impl}
    if args.iterations:
        options["iterations"] = args.iterations
    spec, settings = rollout.options(**options)
    result = {
        **header("throughput"),
        "spec": {
            k: getattr(spec, k) if k != "impl" else settings.impl
            for k in (
                "impl",
                "timestep",
                "substeps",
                "iterations",
                "ls_iterations",
                "solver",
                "integrator",
            )
        },
        "steps": args.steps,
        "rows": [],
    }
    key = jax.random.key(0)
    for batch in [int(b) for b in args.batches.split(",")]:
        row = {"batch": batch}
        try:
            engine = physics.prepare(spec, settings, batch)
            result["spec"]["impl"] = engine.impl  # "auto" as resolved here
            row["evaluate"] = bench_evaluate(engine, batch, args.steps, key)
            # a host backend (c, rollout): plain C is c_mujoco
            if not args.skip_plain and not engine.backend.calls_host:
                row["mjx_step"] = bench_mjx_step(engine, batch, args.steps)
                row["mjx_step_diverse"] = bench_mjx_step(engine, batch, args.steps, diverse=True)
                for name in ("mjx_step", "mjx_step_diverse"):
                    row[f"ratio_{name}"] = (
                        row["evaluate"]["env_steps_per_s"] / row[name]["env_steps_per_s"]
                    )
        except Exception as err:
            row["error"] = f"{type(err).__name__}: {str(err)[:300]}"
        result["rows"].append(row)
        print(json.dumps(row), flush=True)
        if "error" in row:
            break
        engine = None  # this batch's worlds freed before the next batch's
    if args.c_batch:
        result["c_mujoco"] = bench_c(spec, args.c_batch, args.c_steps)
        print(json.dumps({"c_mujoco": result["c_mujoco"]}), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    print(f"\n{result['device']}  impl={args.impl}  steps={args.steps}  (M env-steps/s)")
    columns = ("batch", "evaluate", "step same", "step diverse", "ratios", "B/indiv")
    print("{:>8} {:>9} {:>9} {:>12} {:>11} {}".format(*columns))
    nan = float("nan")
    for row in result["rows"]:
        ev, ms = row.get("evaluate", {}), row.get("mjx_step", {})
        md = row.get("mjx_step_diverse", {})
        print(
            f"{row['batch']:>8} {ev.get('env_steps_per_s', nan) / 1e6:>9.3f} "
            f"{ms.get('env_steps_per_s', nan) / 1e6:>9.3f} "
            f"{md.get('env_steps_per_s', nan) / 1e6:>12.3f} "
            f"{row.get('ratio_mjx_step', nan):>5.2f} {row.get('ratio_mjx_step_diverse', nan):>5.2f}"
            f" {ev.get('bytes_per_individual') or 0:>7.0f}"
            + (f"  {row['error'][:60]}" if "error" in row else "")
        )
    if "c_mujoco" in result:
        c = result["c_mujoco"]
        print(
            f"C MuJoCo ({c['threads']} threads, batch {c['batch']}): "
            f"{c['env_steps_per_s'] / 1e6:.3f} M env-steps/s"
        )
    return result


if __name__ == "__main__":
    main()
