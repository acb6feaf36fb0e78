"""Latency of one physics step at the thesis's batch sizes, and what moves it.

The thesis design is 4,800 worlds x 500 control steps x 4 physics steps x 1000 generations: two
million physics steps one after another, so its wall time is (physics steps) x (time of one
batched step). For each variant and batch this measures, with diverse constant commands (worlds
as different as under evaluate):
  step_ms     one vmapped mjx.step, from a lax.scan of `--steps` control steps
  control_ms  one control step (`substeps` physics steps), the same scan
and, for the defaults of each implementation, `evaluate` (sense, controller, servo targets and
bookkeeping around the same physics) per control step.

Variants: the implementation (jax, warp), Warp's CUDA-graph capture (graph_mode WARP or JAX),
Warp's early solver exit inside the graph (graph_conditional), solver iterations, a longer
timestep with fewer substeps (10 ms x 2: the same control step), and no sensors at all (the most
that computing sensors only on the substep that is read could save).

  python -m benchmarks.latency --batches 30,4800 --steps 100 --out latency.json
"""

import argparse
import json
import time
from typing import NamedTuple

import jax
import mujoco

from benchmarks.throughput import bench_evaluate, bench_mjx_step, header
from evoloco import creature, physics, rollout
from evoloco.physics import mjx_warp


class Variant(NamedTuple):
    name: str
    options: dict  # physics options (rollout.options)
    put_model: dict  # put_model keywords ("fused", "disable_sensors": this script's own)
    warp_options: dict  # MuJoCo Warp option overrides (mjx_warp.with_options)


VARIANTS = tuple(
    Variant(*row)
    for row in (
        ("jax", {"impl": "jax"}, {}, {}),
        ("jax_it4", {"impl": "jax", "iterations": 4}, {}, {}),
        ("warp", {"impl": "warp"}, {}, {}),
        ("warp_fused", {"impl": "warp"}, {"fused": True}, {}),
        # physics.deterministic (MuJoCo Warp's opt.deterministic), fused substeps as evaluate
        (
            "warp_fused_cc",
            {"impl": "warp", "deterministic": "contacts+constraint"},
            {"fused": True},
            {},
        ),  # fmt: skip
        ("warp_fused_all", {"impl": "warp", "deterministic": "all"}, {"fused": True}, {}),
        ("warp_graph_jax", {"impl": "warp"}, {"graph_mode": "JAX"}, {}),
        ("warp_no_conditional", {"impl": "warp"}, {}, {"graph_conditional": False}),
        ("warp_it4", {"impl": "warp", "iterations": 4}, {}, {}),
        ("warp_it8_ls4", {"impl": "warp", "iterations": 8, "ls_iterations": 4}, {}, {}),
        ("warp_10ms_x2", {"impl": "warp", "timestep": 0.01, "substeps": 2}, {}, {}),
        ("warp_no_sensors", {"impl": "warp"}, {"disable_sensors": True}, {}),
        ("jax_no_sensors", {"impl": "jax"}, {"disable_sensors": True}, {}),
        ("jax_10ms_x2", {"impl": "jax", "timestep": 0.01, "substeps": 2}, {}, {}),
    )
)
BY_NAME = {v.name: v for v in VARIANTS}


def make_engine(spec, settings, batch, put_kw, warp_opt):
    """physics.prepare with extra put_model keywords and MuJoCo Warp option overrides."""
    put_kw = dict(put_kw)
    put_kw.pop("fused", None)
    host = creature.build_model(spec)
    if put_kw.pop("disable_sensors", False):  # the bound on computing sensors only when read
        host.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
    if "graph_mode" in put_kw:
        import warp as wp

        put_kw = {"graph_mode": getattr(wp.JaxCallableGraphMode, put_kw["graph_mode"])}
    engine = physics.prepare(spec, settings, batch, host=host, put_options=put_kw)
    if warp_opt:
        engine = physics.with_model(engine, mjx_warp.with_options(engine.physics.model, **warp_opt))
    return engine


def bench_plain(engine, batch, steps, fused=False):
    """Vmapped mjx.step with a random constant command per world: seconds per control step."""
    out = bench_mjx_step(engine, batch, steps, diverse=True, repeats=3, fused=fused)
    out["control_ms"] = out["run_s"] / steps * 1e3
    out["step_ms"] = out["run_s"] / (steps * engine.spec.substeps) * 1e3
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", default="30,4800")
    parser.add_argument("--steps", type=int, default=100, help="control steps per timed scan")
    parser.add_argument("--variants", default=",".join(BY_NAME))
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    result = {**header("latency"), "steps": args.steps, "rows": []}

    def save():
        if args.out:
            with open(args.out, "w") as f:
                json.dump(result, f, indent=1)

    for name in args.variants.split(","):
        _, options, put_kw, warp_opt = BY_NAME[name]
        spec, settings = rollout.options(**options)
        for batch in [int(b) for b in args.batches.split(",")]:
            row = {
                "variant": name,
                "batch": batch,
                "options": options,
                "put_model": put_kw,
                "warp_options": warp_opt,
                "substeps": spec.substeps,
            }
            t0 = time.perf_counter()
            try:
                engine = make_engine(spec, settings, batch, put_kw, warp_opt)
                row["plain"] = bench_plain(engine, batch, args.steps, put_kw.get("fused", False))
                if not put_kw and not warp_opt and len(options) == 1:
                    ev = bench_evaluate(engine, batch, args.steps, jax.random.key(0))
                    ev["control_ms"] = ev["run_s"] / args.steps * 1e3
                    row["evaluate"] = ev
                    row["ratio_evaluate_plain"] = row["plain"]["control_ms"] / ev["control_ms"]
            except Exception as err:
                row["error"] = f"{type(err).__name__}: {str(err)[:400]}"
            row["wall_s"] = time.perf_counter() - t0
            result["rows"].append(row)
            print(json.dumps(row), flush=True)
            save()
            engine = None  # this batch's worlds freed before the next's
    print(f"\n{result['device']}  {args.steps} control steps per scan")
    print(
        f"{'variant':>20} {'batch':>6} {'step ms':>8} {'ctrl ms':>8} {'eval ms':>8} {'first s':>8}"
    )
    nan = float("nan")
    for row in result["rows"]:
        p, e = row.get("plain", {}), row.get("evaluate", {})
        print(
            f"{row['variant']:>20} {row['batch']:>6} {p.get('step_ms', nan):>8.3f} "
            f"{p.get('control_ms', nan):>8.3f} {e.get('control_ms', nan):>8.3f} "
            f"{p.get('compile_and_first_s', nan):>8.1f}"
            + (f"  {row['error'][:70]}" if "error" in row else "")
        )
    return result


if __name__ == "__main__":
    main()
