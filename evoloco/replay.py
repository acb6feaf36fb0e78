"""A run's best genomes simulated again, each alone, with the run's own physics: the one place
outside evolution that simulates a saved genome (evoloco.report writes replayed.json and gait.npz
from it; evoloco.findings only reads what it wrote).

    bests(res)               f1 of every experiment's best genome replayed, (A, T, S)
    records(res, replayed)   replayed.json's rows: algorithm, architecture, seed, recorded, replayed
    gait(res, index)         one experiment's best genome replayed: qpos, sensors, ctrl, torso_xy

One compiled program serves every replay of a report (`_program`, rollout.trajectory for one
genome). A replay that fails (non-finite state) gets f1 = 0, as in evolution.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from evoloco import controllers, physics, programs, rollout, rundir
from evoloco.genome import Genome
from evoloco.rundir import RunResults

FILE = "replayed.json"  # written by evoloco report into the run directory


def _best_genomes(res: RunResults) -> dict[str, np.ndarray]:
    if res.best is None:
        raise rundir.RunDirError(f"{res.run_dir} has no {rundir.BEST_GENOMES}: nothing to replay")
    return res.best


def bests(res: RunResults) -> np.ndarray:
    """f1 of every experiment's best genome simulated alone with the run's physics, (A, T, S);
    0 where the replay fails (as in evolution)."""
    _best_genomes(res)
    shape = res.final_best().shape
    out = np.zeros(shape, np.float64)
    for a, t, s in np.ndindex(shape):
        traj = simulate(res, (a, t, s))
        xy = np.asarray(traj.torso_xy)
        out[a, t, s] = 0.0 if bool(traj.failed) else float(np.hypot(*(xy[-1] - xy[0])))
    return out


def records(res: RunResults, replayed: np.ndarray) -> list[dict[str, Any]]:
    """[{algorithm, architecture, seed, recorded, replayed}] for every experiment."""
    recorded = res.final_best()
    return [
        {
            "algorithm": res.algorithms[a],
            "architecture": res.architectures[t],
            "seed": res.seeds[s],
            "recorded": float(recorded[a, t, s]),
            "replayed": float(replayed[a, t, s]),
        }
        for a, t, s in np.ndindex(recorded.shape)
    ]


def simulate(res: RunResults, index: tuple[int, int, int]) -> rollout.Trajectory:
    """The best genome of experiment `index` (a, t, s) simulated alone, with the run's physics
    (what rollout.simulate gives, through one compiled replay program per report)."""
    a, t, s = index
    best = _best_genomes(res)
    g = Genome(*(jnp.asarray(best[k][a, t, s]) for k in Genome._fields))
    rollout.check_genomes(g, batched=False)
    arch = jnp.asarray(int(controllers.NNType[f"TYPE{res.architectures[t][-1]}"]), jnp.int32)
    eng = engine(res)
    shapes = tuple((x.shape, x.dtype.name) for x in g)
    replays = res.final_best().size  # every experiment's best, replayed by one program
    return _program(eng, res.config.evolution.steps, shapes, replays)(eng, g, arch)


def engine(res: RunResults) -> physics.Engine:
    """The run's physics for one world (rollout.engine: prepared once per process)."""
    return rollout.engine(res.config.creature, res.config.physics, 1)


@functools.lru_cache(maxsize=4)
def _program(
    eng: physics.Engine, steps: int, genome_shapes: tuple, replays: int
) -> jax.stages.Compiled:
    """rollout.trajectory compiled for one genome of `genome_shapes` ((shape, dtype) per field),
    to be called `replays` times (its compile options: programs.cpu_options)."""
    g = Genome(*(jax.ShapeDtypeStruct(shape, dtype) for shape, dtype in genome_shapes))
    arch = jax.ShapeDtypeStruct((), jnp.int32)
    return programs.compile_program(
        "the replay",
        f"1 creature x {steps} steps, recorded",
        lambda: rollout.trajectory.lower(eng, g, arch, steps),
        programs.cpu_options(replays * steps, eng),
        calls_host=eng.backend.calls_host,
    )


def gait(res: RunResults, index: tuple[int, int, int]) -> dict[str, Any]:
    """Re-simulate the best genome of experiment `index`: the trajectory's fields (qpos, sensors,
    ctrl, torso_xy, ...), dt and the experiment's labels."""
    a, t, s = index
    spec = res.config.creature
    traj = simulate(res, index)
    out = {k: np.asarray(v) for k, v in traj._asdict().items()}
    out.update(
        dt=np.float64(spec.timestep * spec.substeps),
        algorithm=np.array(res.algorithms[a]),
        architecture=np.array(res.architectures[t]),
        seed=np.int64(res.seeds[s]),
        recorded_distance=np.float64(res.final_best()[a, t, s]),
    )
    return out
