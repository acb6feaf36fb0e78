"""One MuJoCo Warp physics step of the quadruped, taken apart (issue 19).

Sections of the JSON (each per batch of worlds, diverse constant commands as in latency.py):
  floor     a CUDA graph of N dependent tiny Warp kernels, replayed: the launch cost per kernel
            on this card (N = 112, 224; 30 and 4,800 threads)
  kernels   eager steps timed per kernel (wp.timing_begin with TIMING_KERNEL): each kernel's
            name, launches per step and summed GPU time per step; their sum, and the wall time of
            the same eager steps
  solver    Newton iterations per world and step (d.solver_niter): mean, max, histogram
  graphs    MuJoCo Warp called directly, without JAX: a CUDA graph of 1 step, of one control step
            (substeps steps) and of 5 control steps, captured with wp.ScopedCapture and replayed
  variants  the control-step graph under disable flags that skip stages this creature does not
            use, other timesteps (6.67 ms x 3, 10 ms x 2: per 20 ms control step), and K groups of
            worlds stepped concurrently on K Warp streams
  mjx       the same physics through MJX (vmapped mjx.step in a lax.scan: benchmarks.latency)

  python -m benchmarks.step_breakdown --batches 30,4800 --out step_breakdown.json

Needs warp-lang and a CUDA device for the graph sections (on the CPU only `kernels`-free eager
timing and the solver counts run).
"""

import argparse
import dataclasses
import json
import time
from collections import defaultdict

import mujoco
import numpy as np
import warp as wp
from mujoco.mjx.third_party import mujoco_warp as mjw

from benchmarks.throughput import header
from evoloco import creature, physics
from evoloco.physics import mjx_warp

# flags that skip stages with nothing to compute for this creature: no joint damping or
# stiffness (spring, damper), no dof friction loss, no equality constraints
NO_OP_FLAGS = (
    mujoco.mjtDisableBit.mjDSBL_SPRING
    | mujoco.mjtDisableBit.mjDSBL_DAMPER
    | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    | mujoco.mjtDisableBit.mjDSBL_EQUALITY
)


@wp.kernel
def _tiny(x: wp.array(dtype=float)):
    i = wp.tid()
    x[i] = x[i] * 0.999 + 0.001


def replay_ms(graph, repeats: int, streams=None) -> float:
    """Mean wall milliseconds of one replay of `graph` (after 3 warm-up replays); a list of
    graphs with `streams`: each replayed on its own stream, all of them one replay."""
    graphs = graph if streams else [graph]
    streams = streams or [None]

    def replay():
        for g, stream in zip(graphs, streams, strict=True):
            wp.capture_launch(g, stream=stream)

    for _ in range(3):
        replay()
    wp.synchronize()
    t0 = time.perf_counter()
    for _ in range(repeats):
        replay()
    wp.synchronize()
    return (time.perf_counter() - t0) / repeats * 1e3


def floor(kernels: int, threads: int, repeats: int = 200) -> dict:
    """A graph of `kernels` dependent launches of a one-line kernel over `threads` threads."""
    x = wp.zeros(threads, dtype=float)
    with wp.ScopedCapture() as cap:
        for _ in range(kernels):
            wp.launch(_tiny, dim=threads, inputs=[x])
    ms = replay_ms(cap.graph, repeats)
    return {
        "kernels": kernels,
        "threads": threads,
        "graph_ms": ms,
        "us_per_kernel": ms / kernels * 1e3,
    }


def model_and_data(spec, batch: int, seed: int = 0, disableflags: int = 0, identical=False):
    """mjw Model and Data of `batch` worlds at the home state, with a random constant command
    per world (`identical`: one command for every world)."""
    mjm = creature.build_model(spec)
    mjm.opt.disableflags |= disableflags
    mjd = mujoco.MjData(mjm)
    mjd.qpos[:] = physics.home_qpos(mjm)
    mujoco.mj_forward(mjm, mjd)
    m = mjw.put_model(mjm)
    d = mjw.put_data(mjm, mjd, nworld=batch, **mjx_warp.warp_sizes(batch))
    rows = 1 if identical else batch
    ctrl = np.random.default_rng(seed).uniform(-spec.max_speed, spec.max_speed, (rows, mjm.nu))
    d.ctrl.assign(np.broadcast_to(ctrl, (batch, mjm.nu)).astype(np.float32))
    return m, d


def kernel_times(m, d, steps: int) -> dict:
    """Per-kernel GPU time of `steps` eager steps (after warm-up steps already ran)."""
    per = defaultdict(lambda: [0, 0.0])
    wp.synchronize()
    t0 = time.perf_counter()
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    for _ in range(steps):
        mjw.step(m, d)
    results = wp.timing_end()
    wall = (time.perf_counter() - t0) / steps * 1e3
    for r in results:
        per[r.name][0] += 1
        per[r.name][1] += r.elapsed
    rows = sorted(
        (
            {"kernel": k, "per_step": c / steps, "ms_per_step": t / steps}
            for k, (c, t) in per.items()
        ),
        key=lambda r: -r["ms_per_step"],
    )
    return {
        "launches_per_step": len(results) / steps,
        "gpu_ms_per_step": sum(r["ms_per_step"] for r in rows),
        "eager_wall_ms_per_step": wall,
        "rows": rows,
    }


def solver_iterations(m, d, steps: int) -> dict:
    counts = []
    for _ in range(steps):
        mjw.step(m, d)
        counts.append(d.solver_niter.numpy().copy())
    c = np.stack(counts)
    return {
        "mean": float(c.mean()),
        "max": int(c.max()),
        "mean_of_slowest_world": float(c.max(axis=1).mean()),
        "histogram": np.bincount(c.ravel()).tolist(),
    }


def step_graph(m, d, steps: int):
    with wp.ScopedCapture() as cap:
        for _ in range(steps):
            mjw.step(m, d)
    return cap.graph


def graphs(m, d, substeps: int, repeats: int) -> dict:
    out = {}
    for name, n in (("step", 1), ("control_step", substeps), ("five_control_steps", 5 * substeps)):
        ms = replay_ms(step_graph(m, d, n), max(repeats // n, 10))
        out[name] = {"physics_steps": n, "graph_ms": ms, "ms_per_physics_step": ms / n}
    return out


def concurrent_groups(spec, batch: int, groups: int, repeats: int) -> dict:
    """`groups` Data of batch/groups worlds, each control-step graph on its own stream."""
    size = batch // groups
    streams = [wp.Stream() for _ in range(groups)]
    captured = []
    for k in range(groups):
        m, d = model_and_data(spec, size, seed=k)
        mjw.step(m, d)
        with wp.ScopedStream(streams[k]):
            captured.append(step_graph(m, d, spec.substeps))
    ms = replay_ms(captured, repeats, streams)
    return {"groups": groups, "worlds_per_group": size, "control_step_ms": ms}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", default="30,4800")
    parser.add_argument("--steps", type=int, default=40, help="eager steps timed per kernel")
    parser.add_argument("--repeats", type=int, default=400, help="graph replays (physics steps)")
    parser.add_argument("--groups", default="2,4,8", help="stream groups at the largest batch")
    parser.add_argument("--skip-mjx", action="store_true")
    parser.add_argument("--deterministic", action="store_true", help="Warp's RUN_TO_RUN mode")
    parser.add_argument(
        "--no-grid-stride", action="store_true", help="wp.config.default_grid_stride = False"
    )
    parser.add_argument(
        "--max-records", type=int, default=64, help="wp.config.deterministic_max_records"
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    wp.config.default_grid_stride = not args.no_grid_stride
    if args.deterministic:
        wp.config.deterministic = wp.DeterministicMode.RUN_TO_RUN
        wp.config.deterministic_max_records = args.max_records
    wp.init()
    cuda = wp.get_device().is_cuda
    result = {**header("step_breakdown"), "deterministic": str(wp.config.deterministic)}
    result["deterministic_max_records"] = wp.config.deterministic_max_records
    result["grid_stride"] = wp.config.default_grid_stride
    result.update(floor=[], batches={})

    def save():
        if args.out:
            with open(args.out, "w") as f:
                json.dump(result, f, indent=1)

    spec = creature.QuadrupedSpec()
    batches = [int(b) for b in args.batches.split(",")]
    if cuda:
        for kernels in (112, 224):
            for threads in (30, 4800):
                result["floor"].append(floor(kernels, threads))
                print(json.dumps(result["floor"][-1]), flush=True)
    for batch in batches:
        row = {}
        m, d = model_and_data(spec, batch)
        t0 = time.perf_counter()
        for _ in range(3):
            mjw.step(m, d)
        wp.synchronize()
        row["first_steps_s"] = time.perf_counter() - t0
        row["solver"] = solver_iterations(m, d, 50)
        if cuda:
            row["kernels"] = kernel_times(m, d, args.steps)
            row["graphs"] = graphs(m, d, spec.substeps, args.repeats)
            variants = {}
            for name, options, flags in (
                ("no_op_stages_off", {}, NO_OP_FLAGS),
                ("6.67ms_x3", {"timestep": 0.02 / 3, "substeps": 3}, 0),
                ("10ms_x2", {"timestep": 0.01, "substeps": 2}, 0),
            ):
                vspec = dataclasses.replace(spec, **options)
                vm, vd = model_and_data(vspec, batch, disableflags=flags)
                mjw.step(vm, vd)
                ms = replay_ms(step_graph(vm, vd, vspec.substeps), max(args.repeats // 4, 10))
                variants[name] = {"substeps": vspec.substeps, "control_step_ms": ms}
            if batch == max(batches):
                for g in [int(x) for x in args.groups.split(",") if x]:
                    variants[f"streams_{g}"] = concurrent_groups(spec, batch, g, args.repeats // 4)
            row["variants"] = variants
        result["batches"][str(batch)] = row
        print(json.dumps({"batch": batch, **{k: v for k, v in row.items() if k != "kernels"}}))
        save()
    if cuda and not args.skip_mjx:
        from benchmarks import latency

        lat = latency.main(["--variants", "warp", "--batches", args.batches, "--steps", "100"])
        result["mjx"] = lat["rows"]
    save()
    print(f"\n{result['device']}")
    for k in result["floor"]:
        us = k["us_per_kernel"]
        print(f"floor {k['kernels']:>4} kernels x {k['threads']:>5} threads: {us:.2f} us")
    for batch, row in result["batches"].items():
        if "graphs" not in row:
            continue
        ker = row["kernels"]
        print(
            f"batch {batch}: {ker['launches_per_step']:.0f} launches/step, kernels "
            f"{ker['gpu_ms_per_step']:.3f} ms, eager {ker['eager_wall_ms_per_step']:.3f} ms, graph "
            f"{row['graphs']['step']['graph_ms']:.3f} ms/step, control-step graph "
            f"{row['graphs']['control_step']['ms_per_physics_step']:.3f} ms/step, solver iters "
            f"{row['solver']['mean']:.2f} (slowest {row['solver']['mean_of_slowest_world']:.2f})"
        )
        for r in ker["rows"][:12]:
            print(f"   {r['ms_per_step'] * 1e3:8.1f} us  x{r['per_step']:5.1f}  {r['kernel'][:70]}")
        for name, v in row["variants"].items():
            print(f"   {name}: {v}")
    return result


if __name__ == "__main__":
    main()
