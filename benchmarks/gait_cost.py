"""What a population's gaits cost the C physics: genomes of a run's checkpoints simulated one at a
time (rollout.trajectory, the run's physics), then their recorded controls replayed open loop in
a plain C MuJoCo loop (mj_step, `substeps` a control step), which must pass through the recorded
states. Per genome: the seconds of that C loop, and per physics step the contacts (ncon) and the
constraint solver's iterations (solver_niter), the work that differs between gaits.

Made to explain why later generations of the thesis run cost more than early ones
(benchmarks/NOTES.md, "Slower since"): the same program, the same number of steps, other genomes.

  git show 4d3677f:benchmarks/results/thesis_c/checkpoint.npz >g10.npz
  python -m benchmarks.gait_cost --from g10.npz,g80.npz --genomes 0,15 \\
      --out benchmarks/results/gait_cost_c_cpu.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from benchmarks.throughput import emit, header
from evoloco import controllers, creature, rollout, rundir, study
from evoloco.genome import Genome
from evoloco.physics import base


def experiment_architectures(config) -> list[str]:
    """The architecture of each experiment, in the order of study.populations (E = A x T x S)."""
    s = config.study
    return [arch for _ in s.algorithms for arch in s.architectures for _ in s.seeds]


def replay_in_c(model: mujoco.MjModel, spec, traj) -> tuple[float, float, float, float]:
    """The trajectory's controls replayed from home in a plain mj_step loop: (C seconds, mean
    ncon, mean solver iterations, largest |qpos - recorded qpos|) over its physics steps."""
    data = mujoco.MjData(model)
    data.qpos[:] = base.home_qpos(model)
    mujoco.mj_forward(model, data)
    ctrl = np.asarray(traj.ctrl, np.float64)
    recorded = np.asarray(traj.qpos, np.float64)
    ncon = np.zeros((len(ctrl), spec.substeps))
    niter = np.zeros_like(ncon)
    worst, seconds = 0.0, 0.0
    for t, u in enumerate(ctrl):
        data.ctrl[:] = u
        t0 = time.perf_counter()
        for k in range(spec.substeps):
            mujoco.mj_step(model, data)
            ncon[t, k], niter[t, k] = data.ncon, data.solver_niter[0]
        seconds += time.perf_counter() - t0
        worst = max(worst, float(np.max(np.abs(data.qpos.astype(np.float32) - recorded[t + 1]))))
    return seconds, float(ncon.mean()), float(niter.mean()), worst


def measure(checkpoint: Path, run_dir: Path, genomes: list[int]) -> dict:
    config = rundir.load_run_config(run_dir)
    s = study.make_study(config, max_batch=1)
    state, _ = rundir.load_checkpoint(checkpoint, jax.eval_shape(s.init), config)
    pops = jax.device_get(study.populations(state))  # (E, N, ...)
    archs = experiment_architectures(config)
    engine = rollout.engine(config.creature, config.physics, 1)
    steps = config.evolution.steps
    program = jax.jit(rollout.trajectory, static_argnums=(3,))
    model = creature.build_model(config.creature)
    seconds, ncon, niter, distance, worst, program_seconds = [], [], [], [], 0.0, []
    for e, arch_name in enumerate(archs):
        arch = jnp.asarray(int(controllers.NNType[f"TYPE{arch_name[-1]}"]), jnp.int32)
        for n in genomes:
            g = Genome(*(jnp.asarray(x[e, n]) for x in pops))
            if not program_seconds:  # the compile outside the timing
                jax.block_until_ready(program(engine, g, arch, steps))
            t0 = time.perf_counter()
            traj = jax.block_until_ready(program(engine, g, arch, steps))
            program_seconds.append(time.perf_counter() - t0)
            c_seconds, c_ncon, c_niter, off = replay_in_c(model, config.creature, traj)
            seconds.append(c_seconds)
            ncon.append(c_ncon)
            niter.append(c_niter)
            worst = max(worst, off)
            qpos = np.asarray(traj.qpos, np.float64)
            distance.append(float(np.linalg.norm(qpos[-1, :2] - qpos[0, :2])))
    row = {
        "checkpoint": str(checkpoint),
        "generation": int(jax.device_get(state.generation).max()),
        "genomes_simulated": len(seconds),
        "c_seconds_per_genome": float(np.mean(seconds)),
        # the run's own program for one genome (controller, C physics through its callback)
        "program_seconds_per_genome": float(np.mean(program_seconds)),
        "contacts_per_step": float(np.mean(ncon)),
        "solver_iterations_per_step": float(np.mean(niter)),
        "distance_mean_m": float(np.mean(distance)),
        "replay_max_qpos_difference": worst,  # 0: the C loop passed through the recorded states
        "c_seconds_vs_iterations_corr": float(np.corrcoef(seconds, niter)[0, 1]),
        "c_seconds_vs_contacts_corr": float(np.corrcoef(seconds, ncon)[0, 1]),
    }
    print(
        f"generation {row['generation']}: {row['c_seconds_per_genome'] * 1e3:.1f} ms of C a "
        f"genome ({row['program_seconds_per_genome'] * 1e3:.1f} ms in the run's program), "
        f"{row['contacts_per_step']:.2f} contacts and "
        f"{row['solver_iterations_per_step']:.2f} solver iterations a step, "
        f"{row['distance_mean_m']:.3f} m; replay off by {worst:.2g}",
        flush=True,
    )
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--from", dest="checkpoints", required=True, help="checkpoints, commas")
    parser.add_argument("--run", type=Path, default=Path("benchmarks/results/thesis_c"))
    parser.add_argument("--genomes", default="0,15", help="population indices per experiment")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    genomes = [int(x) for x in args.genomes.split(",")]
    result = {**header("gait_cost"), "run": args.run.name, "genomes": genomes}
    result["rows"] = [measure(Path(p), args.run, genomes) for p in args.checkpoints.split(",")]
    emit(result, args.out)
    return result


if __name__ == "__main__":
    main()
