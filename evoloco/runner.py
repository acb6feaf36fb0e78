"""Run a study into a run directory: compile, check memory, chunks on device, progress, live
metrics (a metrics.jsonl line per chunk), checkpoints, resume. The directory's format is
evoloco.rundir's; tables, plots and video are evoloco.report's and evoloco.render's (the CLI
chains them after `run`).

A run is resumable to the bit: the study derives its random keys from (seed, generation), so
running in chunks and resuming from a checkpoint give the same history as one uninterrupted run;
for the same reason a resume with more evolution.generations extends a finished or stopped run
to what an unbroken run of that length gives.

Before anything runs, the study's programs are compiled ahead of time and XLA's memory analysis of
them (arguments + outputs + temporaries, less donated buffers) is compared with the memory the
device has free (GPU: memory_stats(); CPU: MemAvailable of /proc/meminfo, capped by the cgroup's
memory.max; EVOLOCO_MEMORY_LIMIT, bytes, caps both): a study that cannot fit is refused with what it
needs, what there is and what to change, instead of running out of memory or swapping for hours.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.metadata
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils

from evoloco import config as config_mod
from evoloco import devices, environ, physics, programs, provenance, rollout, rundir
from evoloco import study as study_mod
from evoloco.chunks import (
    SIGNAL_EXIT,
    Point,
    Stopped,
    StopRequest,
    chunk_name,
    chunk_plan,
    history_to_numpy,
    run_chunks,
)
from evoloco.config import Config
from evoloco.logs import Callback, log, warn
from evoloco.memory import RunError, check_memory

# the names a caller of `run` meets (its arguments, errors and stops), whichever module holds them
__all__ = [
    "SIGNAL_EXIT",
    "Point",
    "RunError",
    "StopRequest",
    "Stopped",
    "check_physics_versions",
    "chunk_name",
    "finished",
    "forget_programs",
    "run",
    "run_group",
    "sweep_groups",
    "versions",
]


def versions() -> dict[str, Any]:
    """Versions of everything that determines the numbers, and the device."""
    out: dict[str, Any] = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in rundir.VERSIONED:
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    devices = jax.devices()
    out["device"] = {
        "platform": devices[0].platform,
        "kind": getattr(devices[0], "device_kind", str(devices[0])),
        "count": len(devices),
    }
    out["evoloco_commit"] = provenance.commit()  # -dirty counts untracked sources too
    out["environment"] = environ.environment().model_dump()
    return out


def check_physics_versions(recorded: dict[str, Any], engine: physics.Engine) -> list[str]:
    """The library versions a run's physics (`engine`) depends on, as `recorded` in its
    versions.json, against this machine's: RunError where a major or minor version differs (the
    run would go on under other physics), the warnings to log where only a patch version does.
    A library the record lacks (an older run directory) is not checked."""
    now, warnings, impl = versions(), [], engine.impl
    for dist in engine.backend.libraries:
        then, here = recorded.get(dist), now.get(dist)
        if then is None or then == here:
            continue
        if here is None or then.split(".")[:2] != here.split(".")[:2]:
            raise RunError(
                f"this run's physics ({impl}) was made with {dist} {then} and this machine has "
                f"{dist} {here or 'not installed'}: a resume would change its physics; resume it "
                f"with {dist}=={then}, or start a new run"
            )
        warnings.append(f"{dist} was {then} when this run started and is {here} here (a patch)")
    return warnings


# ----------------------------------------------------------------------------- the run


def run(
    config: Config,
    run_dir: str | os.PathLike | None = None,
    resume: bool = False,
    stop: StopRequest | None = None,
    callbacks: Sequence[Callback] = (),
) -> Path:
    """Run (or resume) a study to the end and save its results into a run directory.

    Args:
      config: a validated Config.
      run_dir: the directory to write (default: a new one under run.out_dir); with resume=True,
        the directory of the stopped run (whose config.yaml `config` must come from, see
        rundir.load_run_config).
      resume: continue from run_dir/checkpoint.npz.
      stop: a StopRequest set by the caller's signal handlers (the CLI's); None: Ctrl-C and
        SIGTERM are caught here while chunks run (main thread only).
      callbacks: metrics callbacks (evoloco.logs): each called with one logs.Progress per
        generation, in order, as each chunk of generations arrives (after its metrics.jsonl
        line). A callback that raises stops the run with a checkpoint, and its error goes on.
    Returns:
      The run directory, with history, best genomes and fronts saved (rundir.save_results).
    Raises:
      rundir.RunDirError: the directory or checkpoint cannot be used (nothing is overwritten).
      RunError: the study does not fit in memory (nothing is written).
      Stopped: a signal or run.stop_after stopped the run after writing a checkpoint.

    Across hosts (after `devices.init_distributed()`), every process calls `run` alike; only
    process 0 writes (or reads) the run directory, the others make the same device calls.
    """
    try:
        on = devices.select(config.run.devices)
    except ValueError as err:
        raise config_mod.ConfigError(str(err)) from None
    if not devices.is_primary():
        engine = study_mod.prepare(config, config.run.max_batch, on)
        if not resume:
            config = config_mod.replace(config, physics={"impl": engine.impl})
        _follow(config, engine, on)
        return Path(run_dir) if run_dir is not None else Path(config.run.out_dir)
    log(devices.describe(on))
    if resume:
        if run_dir is None:
            raise rundir.RunDirError("resume needs the run directory")
        run_dir = Path(run_dir)
        if not (run_dir / rundir.CONFIG).is_file():
            raise rundir.RunDirError(f"{run_dir} is not a run directory: it has no {rundir.CONFIG}")
        rundir.check_writable(run_dir)  # before compiling, as a corrupt metrics log:
        rundir.read_metrics(run_dir)
        with rundir.lock(run_dir):
            engine = study_mod.prepare(config, config.run.max_batch, on)
            return _run(config, engine, run_dir, resume, stop, on, callbacks)
    # the physics, resolved and built once; a run records the implementation "auto" chose here,
    # so that its resume anywhere runs the same physics (or says why it cannot)
    engine = study_mod.prepare(config, config.run.max_batch, on)
    config = config_mod.replace(config, physics={"impl": engine.impl})
    # a named run's directory is refused now if it exists; an unnamed one takes its timestamp
    # when it is made (rundir.create), so that runs started together get one each
    named = run_dir is not None or config.run.name
    path = (Path(run_dir) if run_dir is not None else rundir.new_run_dir(config)) if named else None
    rundir.check_writable(path or Path(config.run.out_dir))  # before compiling
    check_memory({}, config, config.run.max_batch, before=True)
    return _run(config, engine, path, resume, stop, on, callbacks)


def finished(point: Point) -> bool:
    """Whether the point's run directory holds its results to the config's last generation."""
    return rundir.finished_generations(point.run_dir) >= point.config.evolution.generations


def sweep_groups(points: Sequence[Point]) -> list[list[Point]]:
    """The unfinished sweep points `points` (run directories rundir.create_sweep made; `finished`
    ones are left out), grouped into programs: points of one shape (study.shape_key: they differ
    only in the algorithms' runtime options) at one generation go together; in the order of their
    first points."""
    groups: dict[tuple, list[Point]] = {}
    for point in points:
        if finished(point):
            continue
        checkpoint = point.run_dir / rundir.CHECKPOINT
        at = rundir.checkpoint_generation(checkpoint) if checkpoint.exists() else 0
        alone = jax.process_count() > 1  # other processes follow one study at a time
        key = (study_mod.shape_key(point.config), at) if not alone else (id(point),)
        groups.setdefault(key, []).append(point)
    return list(groups.values())


def run_group(
    group: Sequence[Point],
    stop: StopRequest | None = None,
    callbacks: Sequence[Callback] = (),
) -> list[Path]:
    """Resume the sweep points of one `sweep_groups` group side by side in one compiled program,
    one more experiment axis (a group of one: `run`). Each keeps its run directory, checkpoints
    and metrics, and its results are bit for bit those of the point run alone wherever batch
    position changes no bits (the CPU's C physics). Returns their run directories."""
    if len(group) == 1:
        config, run_dir = group[0]
        return [run(config, run_dir, resume=True, stop=stop, callbacks=callbacks)]
    config = group[0].config
    try:
        on = devices.select(config.run.devices)
    except ValueError as err:
        raise config_mod.ConfigError(str(err)) from None
    log(f"{len(group)} sweep points of one shape side by side in one program")
    with contextlib.ExitStack() as locks:
        for point in group:
            rundir.check_writable(point.run_dir)
            rundir.read_metrics(point.run_dir)
            locks.enter_context(rundir.lock(point.run_dir))
        engine = study_mod.prepare(config, config.run.max_batch, on, points=len(group))
        return _run_points(group, engine, True, stop, on, callbacks)


_COMPILED: dict[tuple, Any] = {}
_COMPILED_MOST = 8  # programs kept (the oldest goes first)


def forget_programs() -> None:
    """Drop the compiled programs this process keeps: the next run compiles its own."""
    _COMPILED.clear()


def _program_key(config: Config, engine: physics.Engine, on: tuple, points: int, *what) -> tuple:
    """What a compiled program depends on: the study's shape, its engine and devices, the sweep
    points side by side and `what` (its chunk, masking, compile options)."""
    what = tuple(tuple(sorted(w.items())) if isinstance(w, dict) else w for w in what)
    return (study_mod.shape_key(config), engine.impl, engine.batch, points, on, *what)


def _compile(todo: list[tuple[tuple, programs.Program]]) -> dict[str, Any]:
    """{name: compiled} of the programs `todo` ((key, Program) pairs): those this process has
    compiled before (same key) reused, with a line saying so; the others compiled at once."""
    out, fresh = {}, []
    for key, program in todo:
        if key in _COMPILED:
            log(f"reusing {program.name} ({program.shapes}), compiled earlier in this process")
            out[program.name] = _COMPILED[key]
        else:
            fresh.append((key, program))
    made = programs.compile_programs([program for _, program in fresh])
    for key, program in fresh:
        _COMPILED[key] = out[program.name] = made[program.name]
        while len(_COMPILED) > _COMPILED_MOST:
            _COMPILED.pop(next(iter(_COMPILED)))
    return out


def _run(
    config: Config,
    engine: physics.Engine,
    run_dir: Path | None,
    resume: bool,
    stop: StopRequest | None,
    on: tuple,
    callbacks: Sequence[Callback] = (),
) -> Path:
    return _run_points([Point(config, run_dir)], engine, resume, stop, on, callbacks)[0]


def _run_points(
    points: Sequence[Point],
    engine: physics.Engine,
    resume: bool,
    stop: StopRequest | None,
    on: tuple,
    callbacks: Sequence[Callback] = (),
) -> list[Path]:
    """Run the studies `points` (one, or sweep points of one shape at one generation, all resumed)
    side by side in one program; their run directories."""
    own_signals = stop is None
    stop = stop or StopRequest()
    config, num_p = points[0].config, len(points)
    study = study_mod.make_study(
        config, max_batch=config.run.max_batch, on=on, engine=engine, points=num_p
    )
    params = study.params_of([p.config for p in points])
    abstract = jax.eval_shape(study.init, params)
    one = jax.eval_shape(lambda s: study_mod.point_state(s, 0, num_p), abstract)
    histories: list[dict[str, np.ndarray]] = [{} for _ in points]
    states: list[Any] = [None] * num_p
    if resume:
        for point in points:
            for warning in check_physics_versions(rundir.checked_versions(point.run_dir), engine):
                warn(f"warning: {warning}")
            path = point.run_dir / rundir.CHECKPOINT
            if path.exists():
                i = points.index(point)
                states[i], histories[i] = rundir.load_checkpoint(path, one, point.config)
    if any(s is None for s in states) and any(s is not None for s in states):
        raise ValueError("sweep points with and without checkpoints cannot share a program")
    state = None if states[0] is None else study_mod.join_points(states)
    if jax.process_count() > 1:
        state = _shared_start(state, abstract, on)
    start = int(np.asarray(state.generation)) if state is not None else 0
    total = config.evolution.generations
    run_dir = points[0].run_dir
    if num_p == 1 and resume and start >= total and rundir.finished_generations(run_dir) >= total:
        log(
            f"{run_dir} is already complete ({start} generations); nothing to do "
            f"(`evoloco report {run_dir}` and `evoloco render {run_dir}` remake its tables, "
            "plots and video)"
        )
        rundir.save_config(run_dir, config)
        return [run_dir]
    plan = chunk_plan(start, _stop_at(config, start), config.run.chunk)

    e, s = config.evolution, config.study
    creatures = num_p * len(s.algorithms) * len(s.architectures) * len(s.seeds) * e.population
    side = f" x {num_p} sweep points" if num_p > 1 else ""
    log(
        f"compiling: {len(s.algorithms)} algorithm(s) x {len(s.architectures)} architecture(s) x "
        f"{len(s.seeds)} seed(s){side} x {e.population} genomes, {e.steps} steps"
    )
    episodes = f"{creatures} creatures x {e.steps} steps"
    # one program of the longest chunk serves a shorter last one (its other generations masked)
    masked = len(set(plan)) > 1
    options = _compile_options(config, engine, plan, num_p, masked)
    calls_host = engine.backend.calls_host
    todo = []
    if state is None:
        program = programs.Program(
            "generation 0",
            f"evaluate {episodes}",
            functools.partial(study.init.lower, params),
            options[0],
            calls_host,
        )
        todo.append((_program_key(config, engine, on, num_p, 0, options[0]), program))
    for n in sorted(set(plan), reverse=True)[:1] if masked else set(plan):
        active = (jax.ShapeDtypeStruct((), np.int32),) if masked else ()
        what = f"a scan of propose, evaluate {episodes}, accept"
        program = programs.Program(
            chunk_name(n),
            what + (" (any shorter chunk: its other generations masked)" if masked else ""),
            functools.partial(study.advance.lower, abstract, n, params, *active),
            options[n],
            calls_host,
        )
        todo.append((_program_key(config, engine, on, num_p, n, masked, options[n]), program))
    compiled = _compile(todo)
    max_batch = config.run.max_batch or rollout.default_max_batch()
    check_memory(compiled, config, max_batch)
    longest = max(plan, default=0)

    def advance(n: int, state: Any) -> tuple[Any, dict[str, np.ndarray]]:
        """n generations from `state` -> (state, history chunk as NumPy, n rows)."""
        if not masked:
            state, h = compiled[chunk_name(n)](state, params)
            return state, history_to_numpy(h)
        state, h = compiled[chunk_name(longest)](state, params, np.int32(n))
        return state, {k: v[:n] for k, v in history_to_numpy(h).items()}

    with contextlib.ExitStack() as held:
        if resume:  # run() or run_sweep() holds the locks already
            for point in points:
                point_dir = point.run_dir
                log(
                    f"resuming {point_dir} from generation {start}"
                    if state is not None
                    else f"no checkpoint in {point_dir}: starting it from generation 0"
                )
                if state is not None and rundir.is_finished(point_dir) and start < total:
                    log(f"extending {point_dir} from {start} to {total} generations")
                    rundir.unfinish(point_dir)  # until the extension's results are saved
                rundir.save_config(point_dir, point.config)  # run.*, generations may have changed
        else:
            run_dir = rundir.create(config, versions(), run_dir)
            held.enter_context(rundir.lock(run_dir))
            log(f"run directory {run_dir}")
            points = [Point(config, run_dir)]
        if state is None:
            log("evaluating generation 0")
            try:
                state = compiled["generation 0"](params)
            except Exception:  # out of device memory, ...: no half-made run directory is left
                if not resume:
                    rundir.discard_new(run_dir)
                raise
        elif start >= total:
            log(f"{run_dir} has all {start} generations; writing its results")
        return run_chunks(
            points, study, advance, state, histories, plan, stop, own_signals, callbacks
        )


def _compile_options(
    config: Config, engine: physics.Engine, plan: list[int], points: int = 1, masked: bool = False
) -> dict[int, Any]:
    """{0: generation 0's, n: the n-generation chunk's} compile options, by the creature-steps
    each simulates in this invocation (programs.cpu_options), `points` sweep points side by side;
    masked: one program of the longest chunk runs every chunk."""
    e, s = config.evolution, config.study
    experiments = points * len(s.algorithms) * len(s.architectures) * len(s.seeds)
    per_generation = experiments * e.population * e.steps
    if masked:
        options = {max(plan): programs.cpu_options(per_generation * sum(plan), engine)}
    else:
        options = {
            n: programs.cpu_options(per_generation * n * plan.count(n), engine) for n in set(plan)
        }
    return {**options, 0: programs.cpu_options(per_generation, engine)}


def _stop_at(config: Config, start: int) -> int:
    """The generation this invocation runs to: the end, or run.stop_after if it lies ahead."""
    total, stop_after = config.evolution.generations, config.run.stop_after
    return stop_after if stop_after is not None and start < stop_after < total else total


def _shared_start(state: Any, abstract: Any, on: tuple) -> Any:
    """Multi-host: every process starts from process 0's state (its checkpoint; None: init),
    replicated over the devices `on` of all processes."""
    if not multihost_utils.broadcast_one_to_all(np.int32(state is not None)):
        return None
    if state is None:  # not process 0: any values of the right shapes, process 0's arrive
        state = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), abstract)
    return devices.place(jax.device_get(state), devices.make_mesh(on))


def _follow(config: Config, engine: physics.Engine, on: tuple) -> None:
    """A process other than 0 of a multi-host run: the same device calls as process 0, no files.

    Its config must be process 0's (the same command; on a resume the run's config.yaml)."""
    study = study_mod.make_study(config, max_batch=config.run.max_batch, on=on, engine=engine)
    params = study.params_of([config])
    abstract = jax.eval_shape(study.init, params)
    state = _shared_start(None, abstract, on)
    start = int(np.asarray(state.generation)) if state is not None else 0
    plan = chunk_plan(start, _stop_at(config, start), config.run.chunk)
    masked = len(set(plan)) > 1
    options = _compile_options(config, engine, plan, 1, masked)  # process 0's programs exactly
    if state is None:
        state = study.init.lower(params).compile(options[0])(params)
    if masked:
        n = max(plan)
        active = jax.ShapeDtypeStruct((), np.int32)
        program = study.advance.lower(abstract, n, params, active).compile(options[n])
        for k in plan:
            state, _ = program(state, params, np.int32(k))
    else:
        advance = {n: study.advance.lower(abstract, n, params).compile(options[n]) for n in plan}
        for n in plan:
            state, _ = advance[n](state, params)
    jax.block_until_ready(state)
