"""How far one genome's distance moves with its position in a batch, and where it starts (issue 20).

spread   each best genome of a run directory (best_genomes.npz: 160 for the thesis design) sits at
         `--positions` random positions of one batch (positions x genomes worlds: 4,800 for 30
         positions and 160 genomes) evaluated with rollout.evaluate; per genome the relative spread
         (max - min) / median over its positions, and whether every position gave one value. The
         same batch again (run to run), and `--alone` genomes evaluated alone (a batch of 1).
stages   `--stage-worlds` identical worlds (same state, same command) stepped eagerly with MuJoCo
         Warp called directly: per step, how many worlds hold their contacts in another order
         than world 0, another contact set, another qacc or another qpos (bitwise). The first
         stage at which identical worlds part is the source.

`--settings` lists physics.deterministic settings (MuJoCo Warp's opt.deterministic: none,
contacts, constraint, atomics, all or names joined by "+"): the spread is measured under each.
With --warp-global, Warp's own global deterministic mode (wp.config.deterministic = RUN_TO_RUN)
is on for every kernel of the process as well.

  python -m benchmarks.batch_spread --run benchmarks/results/thesis_warp_h200_150gen \
    --out spread.json
"""

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import warp as wp
from mujoco.mjx.third_party import mujoco_warp as mjw

from benchmarks.step_breakdown import model_and_data
from benchmarks.throughput import header
from evoloco import creature, rollout
from evoloco.genome import Genome


def load_bests(run: Path) -> tuple[Genome, np.ndarray, np.ndarray]:
    """The run's best genomes flattened to (G,) with their architecture codes and recorded f1."""
    z = np.load(run / "best_genomes.npz")
    lead = z["rho"].shape[:-1]
    flat = lambda x: x.reshape((-1,) + x.shape[len(lead) :])  # noqa: E731
    g = Genome(*(jnp.asarray(flat(z[k])) for k in Genome._fields))
    names = list(z["axis_architectures"])
    arch = np.broadcast_to(np.array([int(a[-1]) for a in names])[None, :, None], lead).reshape(-1)
    return g, arch.astype(np.int32), flat(z["distance"])


def spread(run: Path, positions: int, steps: int, alone: int, seed: int, setting: str) -> dict:
    g, arch, recorded = load_bests(run)
    n = arch.shape[0]
    order = np.random.default_rng(seed).permutation(n * positions)
    genome_of = np.tile(np.arange(n), positions)[order]  # genome at each batch position
    batch = jax.tree.map(lambda x: x[genome_of], g)
    t0 = time.perf_counter()
    physics = dict(impl="warp", deterministic=setting)
    first = rollout.evaluate(batch, arch[genome_of], steps=steps, **physics)
    first_d = np.asarray(first.distance)
    t1 = time.perf_counter()
    again = np.asarray(rollout.evaluate(batch, arch[genome_of], steps=steps, **physics).distance)
    t2 = time.perf_counter()
    per = np.stack([first_d[genome_of == i] for i in range(n)])  # (n, positions)
    med = np.median(per, axis=1)
    rel = (per.max(1) - per.min(1)) / np.maximum(np.abs(med), 1e-12)
    out = {
        "deterministic": setting,
        "genomes": n,
        "positions": positions,
        "batch": n * positions,
        "steps": steps,
        "first_call_s": t1 - t0,
        "second_call_s": t2 - t1,
        "share_spread_over_1pct": float((rel > 0.01).mean()),
        "share_spread_over_10pct": float((rel > 0.10).mean()),
        "share_one_value": float((per.max(1) == per.min(1)).mean()),
        "max_relative_spread": float(rel.max()),
        "median_relative_spread": float(np.median(rel)),
        "run_to_run_identical": bool((first_d == again).all()),
        "run_to_run_share_differing": float((first_d != again).mean()),
        "mean_distance": float(first_d.mean()),
        "failed": int(np.asarray(first.failed).sum()),
        "recorded_f1": recorded.tolist(),
        "median_f1": med.tolist(),
        "min_f1": per.min(1).tolist(),
        "max_f1": per.max(1).tolist(),
    }
    if alone:
        # the first `alone` genomes, each in a batch of one world
        solo = []
        for i in range(alone):
            one = jax.tree.map(lambda x, i=i: x[i : i + 1], g)
            solo.append(
                float(rollout.evaluate(one, arch[i : i + 1], steps=steps, **physics).distance[0])
            )
        solo = np.array(solo)
        out["alone_f1"] = solo.tolist()
        out["alone_in_batch_range"] = [
            bool(per[i].min() <= solo[i] <= per[i].max()) for i in range(alone)
        ]
        out["alone_equals_every_position"] = [bool((per[i] == solo[i]).all()) for i in range(alone)]
    return out


def stages(worlds: int, steps: int, seed: int) -> dict:
    """Identical worlds stepped eagerly: where they first part, stage by stage."""
    spec = creature.QuadrupedSpec()
    m, d = model_and_data(spec, worlds, seed, identical=True)
    rows = []
    for step in range(steps):
        mjw.step(m, d)
        nacon = int(d.nacon.numpy()[0])
        wid = d.contact.worldid.numpy()[:nacon]
        geom = d.contact.geom.numpy()[:nacon]
        dist = d.contact.dist.numpy()[:nacon]
        seqs = [geom[wid == w].tolist() for w in range(worlds)]
        sets = [sorted(map(tuple, geom[wid == w].tolist())) for w in range(worlds)]
        dists = [np.sort(dist[wid == w]) for w in range(worlds)]
        qacc, qpos = d.qacc.numpy(), d.qpos.numpy()
        nefc = d.nefc.numpy()
        rows.append(
            {
                "step": step,
                "contacts_world0": len(seqs[0]),
                "worlds_other_contact_order": sum(s != seqs[0] for s in seqs),
                "worlds_other_contact_set": sum(s != sets[0] for s in sets),
                "worlds_other_contact_dist": sum(
                    len(x) != len(dists[0]) or bool((x != dists[0]).any()) for x in dists
                ),
                "worlds_other_nefc": int((nefc != nefc[0]).sum()),
                "worlds_other_qacc": int((qacc != qacc[0]).any(axis=1).sum()),
                "worlds_other_qpos": int((qpos != qpos[0]).any(axis=1).sum()),
            }
        )
    first = next((r for r in rows if r["worlds_other_qpos"]), None)
    return {"worlds": worlds, "steps": steps, "first_parting": first, "rows": rows}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", default="benchmarks/results/thesis_warp_h200_150gen")
    parser.add_argument("--positions", type=int, default=30)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--alone", type=int, default=8)
    parser.add_argument("--stage-worlds", type=int, default=64)
    parser.add_argument("--stage-steps", type=int, default=100)
    parser.add_argument("--settings", default="none", help="physics.deterministic, a,b")
    parser.add_argument("--warp-global", action="store_true", help="Warp's RUN_TO_RUN mode too")
    parser.add_argument(
        "--max-records", type=int, default=64, help="wp.config.deterministic_max_records"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.warp_global:
        wp.config.deterministic = wp.DeterministicMode.RUN_TO_RUN
        wp.config.deterministic_max_records = args.max_records
    wp.init()
    result = {**header("batch_spread"), "warp_global": str(wp.config.deterministic)}
    result["deterministic_max_records"] = wp.config.deterministic_max_records

    def save():
        if args.out:
            Path(args.out).write_text(json.dumps(result, indent=1))

    if args.stage_worlds:
        result["stages"] = stages(args.stage_worlds, args.stage_steps, args.seed)
        print(json.dumps({"first_parting": result["stages"]["first_parting"]}), flush=True)
        save()
    if args.positions:
        result["spreads"] = []
        for setting in args.settings.split(","):
            s = spread(Path(args.run), args.positions, args.steps, args.alone, args.seed, setting)
            result["spreads"].append(s)
            print(
                json.dumps({k: v for k, v in s.items() if not k.endswith("f1") or k == "alone_f1"}),
                flush=True,
            )
            save()
    return result


if __name__ == "__main__":
    main()
