"""The library's front door: a config's evaluation as one jittable function, and a whole study
from Python as the command line runs it (`evoloco` re-exports both).

    import evoloco
    config = evoloco.load_config("quick")
    evaluate = evoloco.make_evaluator(config, "NNType3")  # Genome (30, ...) -> (30, 2), (30,)
    results = evoloco.run(config)                          # rundir.RunResults of its run directory

docs/api.md has a whole evolution loop built on `make_evaluator`, and how to watch a run in
TensorBoard.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp

from evoloco import config as config_mod
from evoloco import devices, physics, render, report, rollout, rundir, runner, study
from evoloco.config import Config
from evoloco.controllers import ARCHITECTURES
from evoloco.genome import Genome
from evoloco.logs import Callback, log, tensorboard_callbacks, warn

Evaluate = Callable[[Genome], tuple[jax.Array, jax.Array]]
"""population (N, ...) -> (objectives (N, 2) float32, minimised: (-f1, f2); failed (N,) bool)"""


def _architecture(config: Config, architecture: str | int | None) -> int:
    """The NNType code of `architecture` (a name, an NNType or a code; None: the config's one)."""
    if architecture is None:
        names = config.study.architectures
        if len(names) != 1:
            raise ValueError(
                f"the config names {len(names)} architectures ({', '.join(names)}): choose one, "
                f"e.g. make_evaluator(config, {names[0]!r})"
            )
        architecture = names[0]
    if isinstance(architecture, str):
        return study.arch_code(architecture)
    code = int(architecture)
    if code not in range(len(ARCHITECTURES)):
        raise ValueError(
            f"unknown architecture code {code}; allowed: 0 to {len(ARCHITECTURES) - 1}"
        )
    return code


def make_evaluator(config: Config, architecture: str | int | None = None) -> Evaluate:
    """The evaluation a study of `config` gives one experiment's population, as a pure function.

    Args:
      config: a Config (`load_config`). Used: creature (the physics: its `impl` "auto" is
        resolved here), evolution.population, .steps, .evaluations and .aggregate, and
        run.max_batch (creatures simulated at once).
      architecture: "NNType3", an `controllers.NNType` or its code; None: the config's only
        architecture (ValueError where study.architectures names several).
    Returns:
      evaluate(population) -> (objectives, failed): population a Genome with leading axis
      N = evolution.population; objectives (N, 2) float32, both minimised, (-f1, f2) with f1
      the distance walked in metres (0 for a failed simulation) and f2 the active hidden units;
      failed (N,) bool, a simulation that went non-finite. With evolution.evaluations K > 1,
      each genome is simulated K times at K positions of one batch and f1 is their `aggregate`,
      as in a study. Jittable (`jax.jit(evaluate)`), and the `evaluate` that
      `algorithms.generation` takes. It runs on the default device, unsharded.
    Raises:
      ValueError: an unknown architecture, or several in the config and none chosen; from
        evaluate, a population of another size than evolution.population.
    """
    evo = config.evolution
    code = _architecture(config, architecture)
    n, k = evo.population, evo.evaluations
    max_batch = config.run.max_batch or rollout.default_max_batch()
    batch = rollout.batch_size(n * k, max_batch)
    engine = physics.prepare(config.creature, config.physics, batch)  # once, for every call
    aggregate = {"mean": jnp.mean, "min": jnp.min}[evo.aggregate]

    def evaluate(population: Genome) -> tuple[jax.Array, jax.Array]:
        size = population.rho.shape[0]
        if size != n:
            raise ValueError(
                f"this evaluator simulates populations of evolution.population = {n} genomes, "
                f"not {size}: make one from a config with evolution.population={size}"
            )
        arch = jnp.full((n * k,), code, jnp.int32)
        if k == 1:
            fit = rollout.episode_batches(engine, population, arch, evo.steps, max_batch)
            return study.objectives_of(fit), fit.failed
        # every genome k times, copy j rotated by j * n // k places (as make_study's evaluate)
        copies = jax.tree.map(lambda x: x[study.repeated_positions(n, k, jnp).ravel()], population)
        fit = rollout.episode_batches(engine, copies, arch, evo.steps, max_batch)
        copy_of = jnp.arange(k)[:, None], study.copy_places(n, k, jnp)
        per, failed = (x.reshape(k, n)[copy_of] for x in (fit.distance, fit.failed))
        failed = failed.any(0)
        fit = rollout.Fitness(
            jnp.where(failed, 0.0, aggregate(per, axis=0)), fit.hidden[:n], failed
        )
        return study.objectives_of(fit), fit.failed

    return evaluate


def run(
    config: Config | str | os.PathLike,
    run_dir: str | os.PathLike | None = None,
    *,
    resume: bool = False,
    callbacks: Sequence[Callback] = (),
    tensorboard: bool | str | os.PathLike = False,
    report_and_video: bool = True,
) -> rundir.RunResults:
    """A whole study, as `evoloco evolve` and `evoloco study CONFIG` run it: evolve into a run
    directory (checkpoints, metrics.jsonl, history, best genomes, fronts), then the report
    (tables, and plots unless run.plots is false) and the best gait's video (unless run.video is
    false; a video that cannot be made is a warning, as on the command line).

    Args:
      config: a Config, or a config file or name (`load_config`; not a sweep).
      run_dir: the directory to write (default: a new one under run.out_dir); with resume=True,
        the stopped run's, whose config.yaml `config` must come from (rundir.load_run_config).
      resume: continue run_dir from its checkpoint (or extend it to more generations).
      callbacks: metrics callbacks, each called with one `logs.Progress` per generation as
        each chunk arrives.
      tensorboard: True: TensorBoard event files in RUN_DIR/tensorboard, written as the run goes
        (`logs.TensorBoard`, the `tensorboard` extra); a path: there.
      report_and_video: False: evolve only (`evoloco report` and `evoloco render` make them later).
    Returns:
      The run directory's results (rundir.load_results; `.run_dir` is where they lie):
      `.partial` for a run that run.stop_after stopped with a checkpoint.
    Raises:
      ConfigError, rundir.RunDirError, runner.RunError: as the command line's one-line errors.
      runner.Stopped: Ctrl-C or SIGTERM stopped the run after writing a checkpoint.

    Lines go to the "evoloco" logger (`logging.basicConfig(level=logging.INFO)` shows them).
    """
    if not isinstance(config, Config):
        config = config_mod.load_config(config)
    with tensorboard_callbacks(tensorboard) as board:
        finished = (
            resume
            and run_dir is not None
            and rundir.finished_generations(Path(run_dir)) >= config.evolution.generations
        )
        # the event files first: on disk when the other callbacks run
        callbacks = (*board, *callbacks)
        try:
            done = runner.run(config, run_dir, resume=resume, callbacks=callbacks)
        except runner.Stopped as stopped:
            if stopped.interrupted:
                raise
            return rundir.load_results(stopped.run_dir)
    if report_and_video and not finished:
        write_report_and_video(done, config)
    return rundir.load_results(done)


def write_report_and_video(
    run_dir: Path, config: Config, os_error: Callable[[OSError], str] = str
) -> None:
    """The report and video of a run just made, under its lock, from what the directory holds
    then (a resume racing this one cannot leave the older results' report or video last). A
    video that cannot be made is a warning: the run stands. os_error: the words for a
    filesystem fault (the command line's name the errno and a fix)."""
    held = rundir.lock(run_dir, wait=True) if devices.is_primary() else contextlib.nullcontext()
    with held:
        log("writing the report (tables, the best genomes replayed, plots)")
        report.write_report(run_dir, plots=config.run.plots)
        if config.run.video:
            log("rendering the video of the best gait")
            try:
                log(f"video {render.render_run(run_dir)}")
            except (render.RenderError, OSError) as err:  # a full disk: the run stands
                words = os_error(err) if isinstance(err, OSError) else str(err)
                warn(f"warning: no video: {words}; `evoloco render {run_dir}` makes it later")
