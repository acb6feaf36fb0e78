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
import resource
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils
from tqdm import tqdm

from evoloco import config as config_mod
from evoloco import devices, physics, programs, provenance, rollout, rundir
from evoloco import study as study_mod
from evoloco.config import Config
from evoloco.genome import NUM_INPUTS, NUM_OUTPUTS
from evoloco.logs import Callback, Progress, generation_metrics, log, warn

SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + signal number


class RunError(RuntimeError):
    """A run that cannot start: the study does not fit in memory, ..."""


class StopRequest:
    """A request, from a signal handler, to stop after the chunk in progress with a checkpoint.

    `stoppable` is True while the chunk loop runs (there is something to checkpoint); a handler
    that finds it False has nothing to wait for and may exit at once.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.stoppable = False

    def request(self, signum: int) -> None:
        self.signum = signum


class Stopped(Exception):  # a control-flow signal, not an error
    """The run stopped early with a checkpoint: by a signal (Ctrl-C, SIGTERM) or run.stop_after."""

    def __init__(self, run_dir: Path, generation: int, signum: int | None):
        self.run_dir, self.generation, self.signum = run_dir, generation, signum
        why = (
            f"interrupted at generation {generation} ({signal_name(signum)})"
            if signum
            else (f"stopped (run.stop_after) at generation {generation}")
        )
        super().__init__(f"{why}; checkpoint in {run_dir / rundir.CHECKPOINT}")

    @property
    def interrupted(self) -> bool:
        return self.signum is not None

    @property
    def exit_code(self) -> int:
        return SIGNAL_EXIT.get(self.signum, 128 + (self.signum or 0)) if self.signum else 0


def signal_name(signum: int) -> str:
    return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name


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
    out["environment"] = config_mod.environment().model_dump()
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


# ----------------------------------------------------------------------------- memory


def _gib(n: float) -> str:
    """Bytes in words: GiB, MiB, KiB or bytes, whichever shows them best."""
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size / 4:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} bytes"


def _address_space_left() -> int | None:
    """Bytes this process may still map under its address-space limit (ulimit -v, RLIMIT_AS):
    the limit less its size now (VmSize); None without a limit or where it is unknown."""
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    try:
        with open("/proc/self/status") as f:
            size = next(int(ln.split()[1]) * 1024 for ln in f if ln.startswith("VmSize:"))
    except (OSError, StopIteration, ValueError):
        return None
    return max(0, soft - size)


def _host_available() -> int | None:
    """MemAvailable, capped by the cgroup v2 limit (containers) and by the address space this
    process may still map (ulimit -v), in bytes; None if unknown."""
    found = []
    left = _address_space_left()
    if left is not None:
        found.append(left)
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    except OSError:
        pass
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = int(Path("/sys/fs/cgroup/memory.current").read_text())
        if limit != "max":
            found.append(int(limit) - used)
    except (OSError, ValueError):
        pass
    return min(found) if found else None


def available_memory(device: Any = None) -> tuple[int | None, str]:
    """(bytes free for a new program on `device` (default the first), where the number comes from).

    GPU/TPU: bytes_limit - bytes_in_use of device.memory_stats(); CPU: host MemAvailable (cgroup
    capped). EVOLOCO_MEMORY_LIMIT (e.g. 8G) caps it.
    """
    device = device or jax.devices()[0]
    free, source = None, ""
    if device.platform == "cpu":
        free, source = _host_available(), "available on the host"
    else:
        stats = device.memory_stats() or {}
        if "bytes_limit" in stats:
            free = int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
            source = f"free on {getattr(device, 'device_kind', device.platform)}"
    limit = config_mod.environment().EVOLOCO_MEMORY_LIMIT
    if limit is not None:
        if free is None or limit < free:
            free, source = limit, "allowed by EVOLOCO_MEMORY_LIMIT"
    return free, source


def program_bytes(compiled: Any) -> int:
    """Device bytes a compiled program holds while it runs: arguments + outputs + temporaries,
    less the outputs that reuse donated arguments (XLA's memory analysis)."""
    m = compiled.memory_analysis()
    if m is None:
        return 0
    return (
        m.argument_size_in_bytes
        + m.output_size_in_bytes
        + m.temp_size_in_bytes
        - m.alias_size_in_bytes
    )


def genome_bytes(config: Config) -> int:
    """Bytes of every experiment's population and its children as float32 genomes: a floor under
    any program of the study, known before compiling."""
    e, s = config.evolution, config.study
    h = e.num_hidden
    per_genome = 4 * ((1 + NUM_INPUTS + h) * (h + NUM_OUTPUTS) + h + 2)
    return 2 * len(s.algorithms) * len(s.architectures) * len(s.seeds) * e.population * per_genome


THESIS_HIDDEN = 15  # H of the thesis (and the default)


def check_memory(
    compiled: dict[str, Any], config: Config, max_batch: int | None, before: bool = False
) -> None:
    """Refuse (RunError) a study whose largest program needs more memory than is free; with
    before=True (nothing compiled yet), one whose genomes alone (genome_bytes) do not fit."""
    need = {"its genomes": genome_bytes(config)} if before else {}
    need.update({name: program_bytes(c) for name, c in compiled.items()})
    free, source = available_memory()
    if free is None or not need:
        return
    name, most = max(need.items(), key=lambda kv: kv[1])
    if most <= free:
        return
    e, s = config.evolution, config.study
    experiments = len(s.algorithms) * len(s.architectures) * len(s.seeds)
    one = genome_bytes(config) // (2 * experiments * e.population)
    if before and 2 * one > free and e.num_hidden > THESIS_HIDDEN:  # the hidden units, not how many
        raise RunError(
            f"this study needs {_gib(most)} of memory ({name}) but {_gib(free)} is {source}: "
            f"one genome with evolution.num_hidden = {e.num_hidden} hidden units takes "
            f"{_gib(one)}; use fewer hidden units (the thesis uses 15)"
        )
    batch = "all at once" if max_batch is None else f"{max_batch} at once"
    fewer = (
        "simulate fewer creatures in all"
        if before
        else f"simulate fewer creatures at once (run.max_batch, now {batch}) or fewer in all"
    )
    limit = "; or raise EVOLOCO_MEMORY_LIMIT" if "EVOLOCO_MEMORY_LIMIT" in source else ""
    raise RunError(
        f"this study needs {_gib(most)} of memory ({name}) but {_gib(free)} is {source}: "
        f"{fewer} (evolution.population {e.population} x {experiments} experiments: fewer "
        f"seeds, architectures or algorithms){limit}"
    )


# ----------------------------------------------------------------------------- the run


def chunk_plan(start: int, stop: int, chunk: int) -> list[int]:
    """Chunk sizes from generation `start` to `stop`: full chunks, then one shorter (<= 2 sizes)."""
    remaining = stop - start
    sizes = [chunk] * (remaining // chunk)
    if remaining % chunk:
        sizes.append(remaining % chunk)
    return sizes


class _SignalsToStop:
    """For `run` called from Python's main thread without a StopRequest: the first Ctrl-C or
    SIGTERM requests a stop after the chunk in progress; a second raises KeyboardInterrupt."""

    def __init__(self, stop: StopRequest) -> None:
        self.stop = stop
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.stop.signum is not None:
            raise KeyboardInterrupt
        self.stop.request(signum)
        name = signal_name(signum)
        log(f"{name}: stopping after this chunk and writing a checkpoint ({name} again: now)")

    def __enter__(self) -> _SignalsToStop:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNAL_EXIT:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _history_to_numpy(h: Any) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in jax.device_get(h._asdict()).items()}


def _join(chunks: tuple[dict[str, np.ndarray], ...]) -> dict[str, np.ndarray]:
    """History chunks concatenated along generations. A field the newest chunk has and an older
    one lacks (a checkpoint written before the field existed) is NaN for the older generations."""
    if not chunks:
        return {}
    if len(chunks) == 1:
        return chunks[0]
    newest = chunks[-1]
    if any("front_generation" in c for c in chunks):  # some fronts were thinned: name them all
        newest = {**newest, "front_generation": rundir.front_generations(newest)}

    def part(chunk: dict[str, np.ndarray], k: str) -> np.ndarray:
        if k in chunk:
            return chunk[k]
        if k == "front_generation":  # fronts of every generation
            return rundir.front_generations(chunk)
        front = k in rundir.FRONT_FIELDS
        rows = len(rundir.front_generations(chunk) if front else chunk["generation"])
        return np.full((rows,) + newest[k].shape[1:], np.nan, np.float32)

    return {k: np.concatenate([part(c, k) for c in chunks], axis=0) for k in newest}


def _joined(chunks: tuple[dict[str, np.ndarray], ...], config: Config) -> dict[str, np.ndarray]:
    """The chunks joined, their fronts thinned by run.fronts_every (rundir.thin_fronts)."""
    return rundir.thin_fronts(_join(chunks), config.run.fronts_every)


def _is_deleted(state: Any) -> bool:
    return any(
        getattr(leaf, "is_deleted", lambda: False)() for leaf in jax.tree_util.tree_leaves(state)
    )


def _best_f1(chunk: dict[str, np.ndarray]) -> float:
    best = chunk.get("best_distance")
    if best is None or not len(best):
        return float("nan")
    last = best[-1]
    return float(np.nanmax(last)) if np.isfinite(last).any() else float("nan")


def _progress_bar(config: Config, start: int) -> tqdm:
    enabled = config.run.progress and sys.stderr.isatty()
    try:
        size = os.get_terminal_size(sys.stderr.fileno())
    except (OSError, ValueError):
        size = os.terminal_size((0, 0))
    # A terminal that reports no size (a bare pty) would hide the bar: assume 100 x 24.
    shape = {"dynamic_ncols": True} if size.columns and size.lines else {"ncols": 100, "nrows": 24}
    return tqdm(
        total=config.evolution.generations,
        initial=start,
        unit="gen",
        desc="evolving",
        disable=not enabled,
        file=sys.stderr,
        **shape,
        bar_format="{desc} {n_fmt}/{total_fmt} gen |{bar}| {postfix} [{elapsed}<{remaining}]",
    )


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


def chunk_name(n: int) -> str:
    """The name of the program that runs n generations: "1 generation", "5 generations"."""
    return f"{n} generation{'' if n == 1 else 's'}"


def _run(
    config: Config,
    engine: physics.Engine,
    run_dir: Path | None,
    resume: bool,
    stop: StopRequest | None,
    on: tuple,
    callbacks: Sequence[Callback] = (),
) -> Path:
    own_signals = stop is None
    stop = stop or StopRequest()
    study = study_mod.make_study(config, max_batch=config.run.max_batch, on=on, engine=engine)
    abstract = jax.eval_shape(study.init)
    history: dict[str, np.ndarray] = {}
    state = None
    if resume:
        for warning in check_physics_versions(rundir.checked_versions(run_dir), engine):
            warn(f"warning: {warning}")
    if resume and (run_dir / rundir.CHECKPOINT).exists():
        state, history = rundir.load_checkpoint(run_dir / rundir.CHECKPOINT, abstract, config)
    if jax.process_count() > 1:
        state = _shared_start(state, abstract, on)
    start = int(np.asarray(state.generation)) if state is not None else 0
    total = config.evolution.generations
    if resume and start >= total and rundir.finished_generations(run_dir) >= total:
        log(
            f"{run_dir} is already complete ({start} generations); nothing to do "
            f"(`evoloco report {run_dir}` and `evoloco render {run_dir}` remake its tables, "
            "plots and video)"
        )
        rundir.save_config(run_dir, config)
        return run_dir
    plan = chunk_plan(start, _stop_at(config, start), config.run.chunk)

    e, s = config.evolution, config.study
    creatures = len(s.algorithms) * len(s.architectures) * len(s.seeds) * e.population
    log(
        f"compiling: {len(s.algorithms)} algorithm(s) x {len(s.architectures)} architecture(s) x "
        f"{len(s.seeds)} seed(s) x {e.population} genomes, {e.steps} steps"
    )
    episodes = f"{creatures} creatures x {e.steps} steps"
    options = _compile_options(config, engine, plan)
    calls_host = engine.backend.calls_host
    todo = []
    if state is None:
        todo.append(
            programs.Program(
                "generation 0", f"evaluate {episodes}", study.init.lower, options[0], calls_host
            )
        )
    for n in sorted(set(plan), reverse=True):
        todo.append(
            programs.Program(
                chunk_name(n),
                f"a scan of propose, evaluate {episodes}, accept",
                functools.partial(study.advance.lower, abstract, n),
                options[n],
                calls_host,
            )
        )
    compiled = programs.compile_programs(todo)
    max_batch = config.run.max_batch or rollout.default_max_batch()
    check_memory(compiled, config, max_batch)

    with contextlib.ExitStack() as held:
        if resume:  # run() holds the lock already
            log(
                f"resuming {run_dir} from generation {start}"
                if state is not None
                else f"no checkpoint in {run_dir}: starting it from generation 0"
            )
            if state is not None and rundir.is_finished(run_dir) and start < total:
                log(f"extending {run_dir} from {start} to {total} generations")
                rundir.unfinish(run_dir)  # until the extension's results are saved
            rundir.save_config(run_dir, config)  # run.*, generations may have changed
        else:
            run_dir = rundir.create(config, versions(), run_dir)
            held.enter_context(rundir.lock(run_dir))
            log(f"run directory {run_dir}")
        if state is None:
            log("evaluating generation 0")
            try:
                state = compiled["generation 0"]()
            except Exception:  # out of device memory, ...: no half-made run directory is left
                if not resume:
                    rundir.discard_new(run_dir)
                raise
        elif start >= total:
            log(f"{run_dir} has all {start} generations; writing its results")
        return _chunks(
            config, run_dir, study, compiled, state, history, plan, stop, own_signals, callbacks
        )


def _compile_options(config: Config, engine: physics.Engine, plan: list[int]) -> dict[int, Any]:
    """{0: generation 0's, n: the n-generation chunk's} compile options, by the creature-steps
    each simulates in this invocation (programs.cpu_options)."""
    e, s = config.evolution, config.study
    experiments = len(s.algorithms) * len(s.architectures) * len(s.seeds)
    per_generation = experiments * e.population * e.steps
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
    abstract = jax.eval_shape(study.init)
    state = _shared_start(None, abstract, on)
    start = int(np.asarray(state.generation)) if state is not None else 0
    plan = chunk_plan(start, _stop_at(config, start), config.run.chunk)
    options = _compile_options(config, engine, plan)  # process 0's programs exactly
    state = study.init.lower().compile(options[0])() if state is None else state
    advance = {n: study.advance.lower(abstract, n).compile(options[n]) for n in set(plan)}
    for n in plan:
        state, _ = advance[n](state)
    jax.block_until_ready(state)


def _chunks(
    config, run_dir, study, compiled, state, history, plan, stop, own_signals, callbacks
) -> Path:
    """The chunk loop, then the results. Checkpoints every run.checkpoint_every generations, when
    a stop is requested and when a callback raises."""
    total, every = config.evolution.generations, config.run.checkpoint_every
    ckpt_path = run_dir / rundir.CHECKPOINT
    start = int(np.asarray(state.generation))
    # The last consistent (state, history chunks) pair, always replaced in one assignment.
    # advance() donates its input state, so after a call starts only its result is valid.
    done: tuple[Any, tuple[dict, ...]] = (state, (history,) if history else ())
    # metrics.jsonl: the lines up to this start (later ones came from chunks run again now)
    metrics = [m for m in rundir.read_metrics(run_dir) if m["generation"] <= start]
    seconds_before = metrics[-1]["seconds"] if metrics else 0.0
    t0 = time.time()
    signals = _SignalsToStop(stop) if own_signals else None
    stop.stoppable = True
    try:
        with signals or contextlib.nullcontext(), _progress_bar(config, start) as bar:
            for n in plan:
                new_state, h = compiled[chunk_name(n)](done[0])
                chunk = _history_to_numpy(h)
                done = (new_state, (*done[1], chunk))
                gen = int(np.asarray(new_state.generation))
                bar.update(n)
                bar.set_postfix_str(f"best f1 {_best_f1(chunk):.4f} m")
                seconds = seconds_before + time.time() - t0
                metrics.append(
                    rundir.metrics_record(chunk, study.algorithms, study.architectures, seconds)
                )
                rundir.write_metrics(run_dir, metrics)
                if callbacks:
                    _call_back(callbacks, run_dir, chunk, study, seconds, done, ckpt_path, config)
                crossed = every > 0 and (gen // every) > ((gen - n) // every)
                if stop.signum is not None or (crossed and gen < total):
                    done = (done[0], (_joined(done[1], config),))
                    _checkpoint(ckpt_path, done[0], done[1][0], config)
                if stop.signum is not None:
                    raise Stopped(run_dir, gen, stop.signum)
    except KeyboardInterrupt:
        state = done[0]
        if _is_deleted(state):
            log("stopped inside a device call: the checkpoint on disk stands")
            gen = rundir.checkpoint_generation(ckpt_path)
        else:
            _checkpoint(ckpt_path, state, _joined(done[1], config), config)
            gen = int(np.asarray(state.generation))
        raise Stopped(run_dir, gen, stop.signum or signal.SIGINT) from None
    finally:
        stop.stoppable = False
    state, history = done[0], _joined(done[1], config)
    gen = int(np.asarray(state.generation))
    _checkpoint(ckpt_path, state, history, config)
    if gen < total:
        raise Stopped(run_dir, gen, None)
    log(f"evolved {gen - start} generations in {time.time() - t0:.1f} s")
    save_results(run_dir, study, state, history)
    return run_dir


def _call_back(callbacks, run_dir, chunk, study, seconds, done, ckpt_path, config) -> None:
    """Each callback with each generation of `chunk`; a callback that raises: a checkpoint of
    `done` (the state and history so far), then its error."""
    rows = generation_metrics(chunk, study.algorithms, study.architectures)
    try:
        for generation, metrics in zip(chunk["generation"].tolist(), rows, strict=True):
            progress = Progress(run_dir, int(generation), seconds, metrics)
            for callback in callbacks:
                callback(progress)
    except Exception:
        _checkpoint(ckpt_path, done[0], _joined(done[1], config), config)
        raise


def _best(state: Any) -> dict[str, np.ndarray]:
    """Best genome of every experiment: omega, rho, delta, eta (A, T, S, ...), distance (A, T, S)"""
    genomes, distances = jax.device_get(study_mod.best_genomes(state))
    best = {k: np.asarray(v) for k, v in genomes._asdict().items()}
    return {**best, "distance": np.asarray(distances)}


def _checkpoint(path: Path, state: Any, history: dict, config: Config) -> None:
    """The checkpoint, with the best genomes so far (a stopped run's report replays them)."""
    rundir.save_checkpoint(path, state, history, config, best=_best(state))


def save_results(run_dir: Path, study: study_mod.Study, state: Any, history: dict) -> None:
    """history, best genomes and final fronts of a finished study (rundir.save_results)."""
    axes = {
        "algorithms": np.array(study.algorithms),
        "architectures": np.array(study.architectures),
        "seeds": np.array(study.seeds, dtype=np.int64),
    }
    rundir.save_results(run_dir, axes, history, _best(state))
