"""The `evoloco` commands (evolve, study, report, render, bench, config) on a parsed command line
(evoloco.cli parses it and sets up the environment before this module, and with it JAX and
MuJoCo, is imported). Exit codes and signals: evoloco.cli.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from evoloco import api, chunks, devices, environ, logs, render, report, rundir, runner
from evoloco import config as config_mod
from evoloco.config import ConfigError
from evoloco.findings import page as findings_page
from evoloco.findings import runs as findings_runs
from evoloco.findings import sweep as findings_sweep
from evoloco.rundir import log

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130  # SIGTERM: 143

# ----------------------------------------------------------------------------- commands


def _error(message: str) -> None:
    print(f"evoloco: error: {message}", file=sys.stderr)


class OutputError(Exception):
    """Standard output could not be written (a full disk behind > FILE, /dev/full)."""


class _ReaderGone(Exception):
    """The reader of standard output closed it (`evoloco config thesis | head -1`)."""


def say(text: str = "") -> None:
    """print(text) to standard output, flushed; its faults as OutputError or _ReaderGone."""
    try:
        print(text)
        sys.stdout.flush()
    except BrokenPipeError:
        raise _ReaderGone from None
    except OSError as err:
        raise OutputError(
            f"cannot write to standard output: {err.strerror or err} "
            f"({errno.errorcode.get(err.errno, err.errno)}); send it to another file or disk"
        ) from None


def _drop_stdout() -> None:
    """Point standard output at /dev/null, so that the interpreter's last flush is quiet."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


# the fix for a filesystem fault, by errno; {place} is what to change: a run's --out-dir, or for
# report and render (which write into an existing run) where the run is
OS_FIXES = {
    errno.ENOSPC: "free some space there or {elsewhere}",
    errno.EDQUOT: "free some space there or {elsewhere}",
    errno.EROFS: "it is read-only: {elsewhere}",
    errno.EACCES: "make it writable or {elsewhere}",
    errno.EPERM: "make it writable or {elsewhere}",
    errno.ENOTDIR: "a file stands where a folder must be: {elsewhere}",
    errno.EEXIST: "a file stands where a folder must be: {elsewhere}",
    errno.ENOENT: "{elsewhere}",
    errno.ELOOP: "symbolic links there point at each other: {elsewhere}",
    errno.ENAMETOOLONG: "choose a shorter --name or --out-dir",
    errno.ENOTEMPTY: "it exists already: choose another --name",
}
ELSEWHERE = {
    "report": "copy the run to a writable disk and report it there",
    "render": "give --output on a writable disk (or copy the run there)",
}
RUN_ELSEWHERE = "choose another --out-dir"


def os_error_line(err: OSError, command: str = "evolve") -> str:
    """One line for a filesystem fault: the path, the system's words, the errno and a fix (the
    fix of `command`: a run moves with --out-dir, a report or video with the run)."""
    where = f"{err.filename}: " if err.filename is not None else ""
    code = errno.errorcode.get(err.errno, str(err.errno)) if err.errno else type(err).__name__
    fix = OS_FIXES.get(err.errno)
    if fix:
        fix = fix.format(elsewhere=ELSEWHERE.get(command, RUN_ELSEWHERE))
        if command in ELSEWHERE and "--name" in fix:
            fix = None
    return f"{where}{err.strerror or err} ({code}){f'; {fix}' if fix else ''}"


def _device_memory(err: BaseException) -> str | None:
    """The line for XLA running out of device memory (RESOURCE_EXHAUSTED); None for others."""
    text = str(err)
    if "RESOURCE_EXHAUSTED" not in text:
        return None
    first = next((ln for ln in text.splitlines() if "RESOURCE_EXHAUSTED" in ln), text)
    return (
        f"out of memory on the device ({config_mod.clip(first.strip(), 160)}): simulate fewer "
        "creatures at once (run.max_batch) or fewer in all (evolution.population, seeds, "
        "architectures, algorithms)"
    )


def _run_overrides(args: argparse.Namespace) -> list[str]:
    out = []
    if args.name is not None:
        out.append(f"run.name={json.dumps(args.name)}")
    if args.out_dir is not None:
        out.append(f"run.out_dir={json.dumps(args.out_dir)}")
    if args.no_video:
        out.append("run.video=false")
    if args.no_plots:
        out.append("run.plots=false")
    if args.no_progress:
        out.append("run.progress=false")
    return out + list(args.overrides)


# `evolve` flags that set a key of the experiment (refused on --resume, like --set of the key)
EXPERIMENT_FLAGS = {
    "algorithm": "study.algorithms",
    "arch": "study.architectures",
    "seeds": "study.seeds",
    "population": "evolution.population",
    "generations": "evolution.generations",
    "steps": "evolution.steps",
}


RUN_PLACE = ("run.name", "run.out_dir")  # where a new run goes: fixed for a resumed one


def _given(args: argparse.Namespace, flags: list[str]) -> list[tuple[str, object]]:
    """(flag, value) of the flags given on the command line, in order."""
    return [(f, getattr(args, f)) for f in flags if getattr(args, f, None) is not None]


def _flag_text(flag: str, value: object) -> str:
    shown = " ".join(map(str, value)) if isinstance(value, list) else value
    return f"--{flag.replace('_', '-')} {shown}"


def _resume(args: argparse.Namespace, stop: runner.StopRequest) -> int:
    run_dir = Path(args.resume)
    if getattr(args, "config", None):
        raise config_mod.ConfigError(
            f"--config {config_mod.clip(args.config)}: a resumed run keeps the config it was "
            f"started with ({run_dir / rundir.CONFIG}); drop --config"
        )
    fixed = _given(args, [f for f in EXPERIMENT_FLAGS if f != "generations"])
    if fixed:
        raise config_mod.ConfigError(
            f"{_flag_text(*fixed[0])}: only run.* settings may change when resuming "
            f"({run_dir} keeps the config it was started with)"
        )
    moved = [_flag_text(f, v) for f, v in _given(args, ["name", "out_dir"])] + [
        f"--set {o}" for o in args.overrides if o.partition("=")[0].strip() in RUN_PLACE
    ]
    if moved:
        raise config_mod.ConfigError(
            f"{moved[0]}: a resumed run stays in {run_dir} (run.name and run.out_dir place a "
            "new run)"
        )
    overrides = _generations_override(args) + _run_overrides(args)
    if rundir.is_sweep(run_dir):
        _no_tensorboard_for_a_sweep(args)
        return _run_sweep_dir(run_dir, overrides, stop)
    config = rundir.load_run_config(run_dir, overrides)
    with contextlib.ExitStack() as stack:
        _run_and_report(config, stop, run_dir, resume=True, callbacks=_callbacks(args, stack))
    return EXIT_OK


def _callbacks(args: argparse.Namespace, stack: contextlib.ExitStack) -> tuple[logs.Callback, ...]:
    """The metrics callbacks the command line asks for, closed with `stack`: --tensorboard [DIR]'s
    event files (logs.tensorboard_callbacks, as evoloco.run(tensorboard=...)). Made before the
    run compiles anything: without tensorboardX, a one-line usage error."""
    try:
        return stack.enter_context(logs.tensorboard_callbacks(args.tensorboard))
    except ModuleNotFoundError as err:
        raise ConfigError(f"--tensorboard: {err}") from None


def _no_tensorboard_for_a_sweep(args: argparse.Namespace) -> None:
    if args.tensorboard:
        raise ConfigError(
            "--tensorboard: not for a sweep (yet); run one of its points as a study of its own "
            "to watch it, or read each point's metrics.jsonl"
        )


def _generations_override(args: argparse.Namespace) -> list[str]:
    return [] if args.generations is None else [f"evolution.generations={args.generations}"]


def _log_base(config: str) -> None:
    """Say which file gave what, for a config that names a `base`."""
    note = config_mod.base_note(config)
    if note:
        log(f"config: {note}")


def _run_and_report(
    config: config_mod.Config,
    stop: runner.StopRequest,
    run_dir: Path | None = None,
    resume: bool = False,
    callbacks: Sequence[logs.Callback] = (),
) -> Path:
    """run -> report -> video -> summary on stdout (a resume of a finished run: nothing)."""
    finished = resume and rundir.finished_generations(run_dir) >= config.evolution.generations
    run_dir = runner.run(config, run_dir, resume=resume, stop=stop, callbacks=callbacks)
    if not finished:
        _report_run(config, run_dir)
    return run_dir


def _report_run(config: config_mod.Config, run_dir: Path) -> None:
    """The report, video and summary of a run that has just run."""
    api.write_report_and_video(run_dir, config, lambda err: os_error_line(err, "render"))
    say(report.summary_text(run_dir))


def cmd_evolve(args: argparse.Namespace, stop: runner.StopRequest) -> int:
    if args.resume:
        return _resume(args, stop)
    given = _given(args, list(EXPERIMENT_FLAGS))
    shortcuts = [f"{EXPERIMENT_FLAGS[flag]}={json.dumps(value)}" for flag, value in given]
    name = args.config or "quick"
    config = config_mod.load_config(name, shortcuts + _run_overrides(args))
    _log_base(name)
    with contextlib.ExitStack() as stack:
        _run_and_report(config, stop, callbacks=_callbacks(args, stack))
    return EXIT_OK


def cmd_study(args: argparse.Namespace, stop: runner.StopRequest) -> int:
    if args.resume:
        if args.config:
            raise ConfigError(
                "give either CONFIG or --resume RUN_DIR, not both (a resumed run keeps its config)"
            )
        return _resume(args, stop)
    if not args.config:
        raise ConfigError("study needs a CONFIG (e.g. thesis) or --resume RUN_DIR")
    points = config_mod.load_sweep(args.config, _generations_override(args) + _run_overrides(args))
    _log_base(args.config)
    if len(points) == 1 and points[0][0] == "":
        with contextlib.ExitStack() as stack:
            _run_and_report(points[0][1], stop, callbacks=_callbacks(args, stack))
        return EXIT_OK
    _no_tensorboard_for_a_sweep(args)
    # A sweep: runs/<name>/<label>/ per point; every directory is made before the first runs.
    first = points[0][1]
    parent_cfg = config_mod.replace(first, run={"name": first.run.name or Path(args.config).stem})
    parent = rundir.new_run_dir(parent_cfg)
    points = [
        (label, config_mod.replace(cfg, run={"out_dir": str(parent), "name": label}))
        for label, cfg in points
    ]
    rundir.create_sweep(parent, points, runner.versions())
    log(f"sweep of {len(points)} studies in {parent}")
    return _run_sweep_dir(parent, [], stop)


def _run_sweep_dir(parent: Path, overrides: list[str], stop: runner.StopRequest) -> int:
    """Every point of the sweep in `parent`: those of one shape side by side in one program
    (runner.sweep_groups, runner.run_group), then the report of each."""
    labels = rundir.sweep_points(parent)
    dirs = [parent / label for label in labels]
    points = [runner.Point(rundir.load_run_config(d, overrides), d) for d in dirs]
    for i, (label, point) in enumerate(zip(labels, points, strict=True)):
        state = "complete" if runner.finished(point) else "to run"
        log(f"[{i + 1}/{len(labels)}] {label}: {state}")
    for group in runner.sweep_groups(points):
        try:
            runner.run_group(group, stop)
        except runner.Stopped as stopped:
            stopped.run_dir = parent
            raise
        for point in group:
            _report_run(point.config, point.run_dir)
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    if rundir.is_sweep(Path(args.run_dir)):
        for path in findings_sweep.write_report(Path(args.run_dir), plots=not args.no_plots):
            say(str(path))
        return EXIT_OK
    with rundir.reading(args.run_dir, "reporting it"):
        written = report.write_report(args.run_dir, plots=not args.no_plots)
        summary = report.summary_text(args.run_dir)
    for path in written:
        say(str(path))
    say()
    say(summary)
    return EXIT_OK


def reproduce_command(args: argparse.Namespace) -> str:
    """The command that makes the page, as the page names it."""
    words = ["evoloco reproduce", str(args.run)] + [f"--beside {p}" for p in args.beside]
    if args.population_sweep:
        words.append(f"--population-sweep {args.population_sweep}")
    words += [f"--also {p}" for p in args.also] + (["--mix-versions"] if args.mix_versions else [])
    words += [f"--replay-c {p}" for p in args.replay_c]
    return " ".join(words + ([f"--out {args.out}"] if args.out else []))


def reproduce_text(args: argparse.Namespace) -> str:
    """The generated block of `evoloco reproduce`'s page for its parsed command line."""
    main = [findings_runs.load_run(p) for p in [args.run, *args.beside]]
    sweep = findings_runs.load_sweep(args.population_sweep) if args.population_sweep else []
    older = [findings_runs.load_run(p) for p in args.also]
    findings_runs.check_versions(main, False, "Runs set side by side must be of one version")
    findings_runs.check_versions(
        [main[0], *sweep], False, "A population sweep must be of the run's version"
    )
    hint = "Pass --mix-versions to report them together, each older run in its own section"
    findings_runs.check_versions([main[0], *older], args.mix_versions, hint)
    replay_c = [findings_runs.load_replay_c(p) for p in args.replay_c]
    for replay in replay_c:
        if replay.run not in [r.path for r in (*main, *older)]:
            raise findings_runs.FindingsError(
                f"{replay.path} replays {replay.run}, which is not given"
            )
    return findings_page.document(main, sweep, older, replay_c, reproduce_command(args))


def cmd_reproduce(args: argparse.Namespace) -> int:
    """`evoloco reproduce`: the page on stdout, or into --out (between its markers)."""
    text = reproduce_text(args)
    if args.out is None:
        say(text)
    else:
        findings_page.write(Path(args.out), text)
    return EXIT_OK


def cmd_render(args: argparse.Namespace) -> int:
    common = dict(width=args.width, height=args.height, fps=args.fps, fmt=args.format)
    if args.each_arch and (args.arch or args.output):
        raise ConfigError("--each-arch writes one file per architecture: drop --arch and --output")
    render.output_path(args.output, args.format)  # a bad --output refused before anything
    with rundir.reading(args.run_dir, "rendering it"):
        if not args.each_arch:
            path = render.render_run(
                args.run_dir,
                algorithm=args.algorithm,
                architecture=args.arch,
                seed=args.seed,
                out=args.output,
                **common,
            )
            say(str(path))
            return EXIT_OK
        res = rundir.load_results(args.run_dir)
        for arch in res.architectures:
            path = render.render_run(
                args.run_dir,
                res.config,
                algorithm=args.algorithm,
                architecture=arch,
                seed=args.seed,
                **common,
            )
            say(str(path))
    return EXIT_OK


def benchmark_dirs() -> list[Path]:
    """Where `evoloco bench` looks: the benchmarks/ folder of the checkout in the current
    directory, then of the checkout this package is installed from (editable installs)."""
    here = Path(__file__).resolve().parent
    return [Path.cwd() / "benchmarks", here.parent / "benchmarks"]


def cmd_bench(args: argparse.Namespace) -> int:
    """Run benchmarks/NAME.py of a source checkout as `python -m benchmarks.NAME ARGS...`.

    Benchmarks belong to the repository (their results are committed beside them), so they run
    from a checkout, not from an installed wheel.
    """
    scripts: dict[str, Path] = {}
    for folder in reversed(benchmark_dirs()):
        if folder.is_dir():
            scripts.update({p.stem: p for p in folder.glob("*.py") if not p.name.startswith("_")})
    if not args.name:
        if not scripts:
            _error(
                "no benchmark scripts found in "
                + " or ".join(map(str, benchmark_dirs()))
                + "; benchmarks run from a source checkout of evoloco (cd into it)"
            )
            return EXIT_FAILED
        say("benchmarks (evoloco bench NAME [ARGS...]):")
        for name, path in sorted(scripts.items()):
            say(f"  {name:20s} {path}")
        return EXIT_OK
    name = args.name[:-3] if args.name.endswith(".py") else args.name
    if name not in scripts:
        known = ", ".join(sorted(scripts)) or "(none: run from a source checkout of evoloco)"
        _error(f"unknown benchmark '{args.name}'; known: {known}")
        return EXIT_USAGE
    root = scripts[name].parent.parent
    try:
        command = [sys.executable, "-m", f"benchmarks.{name}", *args.args]
        return subprocess.call(command, cwd=root)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


def cmd_config(args: argparse.Namespace) -> int:
    if args.list:
        for name in config_mod.available_configs():
            say(name)
        return EXIT_OK
    points = config_mod.load_sweep(args.config, args.overrides)
    note = config_mod.base_note(args.config)
    lines = [f"# {note}"] if note else []
    for label, cfg in points:
        if label:
            lines.append(f"# sweep point {label}")
        lines.append(config_mod.to_yaml(cfg).rstrip("\n"))
        lines.append(f"# config hash {config_mod.config_hash(cfg)}")
    say("\n".join(lines))
    return EXIT_OK


COMMANDS = {
    "evolve": cmd_evolve,
    "study": cmd_study,
    "report": cmd_report,
    "reproduce": cmd_reproduce,
    "render": cmd_render,
    "bench": cmd_bench,
    "config": cmd_config,
}
RUNS = ("evolve", "study")  # the commands that take a StopRequest


def _in_worker(command: Callable[[], int], stop: runner.StopRequest) -> int:
    """Run `command` in a worker thread; the main thread handles SIGINT and SIGTERM meanwhile.

    A first signal while generations run requests a stop after the chunk (`stop`); any other
    signal exits at once with 130 (SIGINT) or 143 (SIGTERM).
    """
    outcome: dict[str, object] = {}

    def work() -> None:
        try:
            outcome["code"] = command()
        except BaseException as err:  # handed to the main thread
            outcome["error"] = err

    def on_signal(signum: int, frame: object) -> None:
        name = chunks.signal_name(signum)
        if stop.stoppable and stop.signum is None:
            stop.request(signum)
            log(f"{name}: stopping after this chunk and writing a checkpoint ({name} again: now)")
            return
        log(f"{name}: stopped at once; files already written are whole, the last checkpoint stands")
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(runner.SIGNAL_EXIT[signum])

    previous = {sig: signal.signal(sig, on_signal) for sig in runner.SIGNAL_EXIT}
    worker = threading.Thread(target=work, name="evoloco-command", daemon=True)
    try:
        worker.start()
        while worker.is_alive():
            worker.join(0.1)
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
    if "error" in outcome:
        raise outcome["error"]
    return int(outcome["code"])


def run(args: argparse.Namespace) -> int:
    """Run the parsed command line (evoloco.cli parses it); returns the exit code."""
    try:
        environ.environment()  # EVOLOCO_* variables, refused before anything runs
    except ConfigError as err:
        _error(str(err))
        return EXIT_USAGE
    try:
        devices.init_distributed()  # a multi-host run (JAX_COORDINATOR_ADDRESS): before JAX starts
    except ValueError as err:
        _error(str(err))
        return EXIT_USAGE
    stop = runner.StopRequest()
    fn = COMMANDS[args.command]
    try:
        return _in_worker(
            (lambda: fn(args, stop)) if args.command in RUNS else (lambda: fn(args)), stop
        )
    except ConfigError as err:
        _error(str(err))
        return EXIT_USAGE
    except (_ReaderGone, BrokenPipeError):  # `| head`: the reader has what it wanted
        _drop_stdout()
        return EXIT_OK
    except OutputError as err:
        _drop_stdout()
        _error(str(err))
        return EXIT_FAILED
    except (rundir.RunDirError, runner.RunError, report.ReportError, render.RenderError) as err:
        _error(str(err))
        return EXIT_FAILED
    except OSError as err:  # a full disk, a read-only folder, ...: written files stay whole
        _error(os_error_line(err, args.command or "evolve"))
        return EXIT_FAILED
    except MemoryError:
        _error(
            "out of host memory: simulate fewer creatures at once (run.max_batch) or fewer in "
            "all (evolution.population, seeds, architectures, algorithms)"
        )
        return EXIT_FAILED
    except runner.Stopped as stopped:
        cmd = "study" if rundir.is_sweep(stopped.run_dir) else args.command
        cmd = cmd if cmd in RUNS else "evolve"
        log(f"{stopped}")
        log(f"continue with: evoloco {cmd} --resume {stopped.run_dir}")
        return stopped.exit_code
    except KeyboardInterrupt:
        print("\nevoloco: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except RuntimeError as err:  # XLA's RESOURCE_EXHAUSTED: the device's memory, in one line
        line = _device_memory(err)
        if line is None:
            raise
        _error(line)
        return EXIT_FAILED
