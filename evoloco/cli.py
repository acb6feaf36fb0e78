"""The `evoloco` command: evolve, study, report, render, bench, config.

Exit codes: 0 done (or stopped by run.stop_after, with a checkpoint), 1 the run, report or video
could not be made, 2 bad command line or config, 130 interrupted by Ctrl-C, 143 by SIGTERM.

Signals: a command runs in a worker thread while the main thread waits for it and handles
SIGINT (Ctrl-C) and SIGTERM, so both work at every stage. While generations run, the first one
stops the run after the chunk in progress with a checkpoint (exit 130 or 143; --resume continues
it); at any other stage (compiling, evaluating generation 0, writing results, report, video), or
on a second signal, the command stops at once: every file already written is whole (atomic
writes), and the last checkpoint stands.

Importing this module keeps OpenGL out of the process and sets up the compile cache (both must
happen before mujoco and jax are imported), so it is the program's entry point, not a library.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path


def _isolate_gl() -> None:
    """Keep OpenGL out of this process: only the render workers need it (evoloco.render).

    MuJoCo loads its GL backend when imported, and rejects an unknown MUJOCO_GL with an error;
    the backend the user asked for is passed on to the workers in EVOLOCO_MUJOCO_GL.
    """
    if "mujoco" in sys.modules:
        return
    os.environ.setdefault("EVOLOCO_MUJOCO_GL", os.environ.get("MUJOCO_GL", ""))
    os.environ["MUJOCO_GL"] = "disable"


def _persistent_compile_cache() -> None:
    """Keep compiled programs between runs under one folder, ~/.cache/evoloco (EVOLOCO_CACHE_DIR):
    JAX's persistent cache in jax/, MJX-Warp's kernels in warp/.

    JAX_COMPILATION_CACHE_DIR or WARP_CACHE_PATH, where set, win; EVOLOCO_COMPILE_CACHE=0 turns
    both caches off (Warp then keeps its own default cache).
    """
    if os.environ.get("EVOLOCO_COMPILE_CACHE", "1") == "0":
        return
    root = Path(os.environ.get("EVOLOCO_CACHE_DIR", Path.home() / ".cache" / "evoloco"))
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(root / "jax"))
    os.environ.setdefault("WARP_CACHE_PATH", str(root / "warp"))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")


_isolate_gl()
_persistent_compile_cache()

from evoloco import config as config_mod  # noqa: E402 - after the environment above
from evoloco import devices, render, report, rundir, runner  # noqa: E402
from evoloco.config import ConfigError  # noqa: E402
from evoloco.rundir import log  # noqa: E402

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130  # SIGTERM: 143

MAIN_HELP = """\
Evolve quadruped locomotion controllers on MuJoCo MJX (Teo 2003, chapter 3, rebuilt in JAX).

examples:
  evoloco evolve                                  quick study (configs/quick.yaml), a few minutes
  evoloco evolve --set evolution.generations=50   any config value can be overridden
  evoloco study thesis                            the thesis study (Table 3.4; GPU recommended)
  evoloco study --resume runs/thesis              continue a stopped run, bit for bit
  evoloco evolve --resume runs/x --generations 50 extend a run to 50 generations, bit for bit
  evoloco report runs/thesis                      tables and plots from saved results
  evoloco render runs/thesis --arch NNType3       video of the best NNType3 gait
  evoloco bench throughput                        run benchmarks/throughput.py
  evoloco config quick                            print a resolved config

Run `evoloco COMMAND --help` for each command's options.
"""

SET_HELP = (
    "override a config value, e.g. --set evolution.population=64 --set study.seeds=[0,1,2] "
    "--set creature.friction=0.8 --set algorithms.pde.crossover_rate=0.5 (value parsed as YAML; "
    "repeatable)"
)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=32, width=100)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP
    )
    p.add_argument(
        "--generations",
        type=int,
        help="evolution.generations; with --resume, more than the run's own extends it (bit for "
        "bit as if asked for from the start)",
    )
    p.add_argument("--name", help="run directory name under --out-dir (default: a timestamp)")
    p.add_argument("--out-dir", help="parent folder of run directories (default: runs)")
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue the stopped run in RUN_DIR from its checkpoint (or extend a finished "
        "one with --generations); its config.yaml is used and only run.* settings may be changed "
        "with --set",
    )
    p.add_argument("--no-video", action="store_true", help="skip the video of the best gait")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evoloco", description=MAIN_HELP, formatter_class=_Formatter
    )
    parser.add_argument("--version", action="store_true", help="print versions and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    command = functools.partial(sub.add_parser, formatter_class=_Formatter)

    p = command(
        "evolve",
        help="one run with the quick defaults",
        description="""\
Evolve controllers: one run directory holding every algorithm x architecture x seed of the config
(default: configs/quick.yaml, a SPANN study that takes a few minutes on a CPU). Writes the config,
versions, history, best genomes, Pareto fronts, t-test tables, plots and a video of the best gait
into runs/<name>; checkpoints as it goes. Ctrl-C stops after the current chunk of generations with
a checkpoint; --resume continues it.

examples:
  evoloco evolve
  evoloco evolve --generations 100 --arch NNType0 NNType1 NNType2 NNType3 --seeds 0 1 2 3 4
  evoloco evolve --config thesis --set evolution.generations=10 --name try1
  evoloco evolve --resume runs/try1
""",
    )
    p.add_argument(
        "--config", default="quick", help="config file or name in configs/ (default: quick)"
    )
    p.add_argument(
        "--algorithm",
        nargs="+",
        metavar="NAME",
        help="algorithms to run (study.algorithms), e.g. spann pde sde weighted_sum",
    )
    p.add_argument(
        "--arch",
        nargs="+",
        metavar="NNTYPE",
        help="architectures (study.architectures), e.g. NNType0 NNType3",
    )
    p.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="seeds (study.seeds)")
    p.add_argument("--population", type=int, help="evolution.population")
    p.add_argument("--steps", type=int, help="evolution.steps (control steps per evaluation)")
    _add_run_options(p)

    p = command(
        "study",
        help="a whole study (or sweep) from a config",
        description="""\
Run a whole study from a config: every algorithm x architecture x seed side by side in one compiled
program. A config with a `sweep:` section runs one study per combination of the swept values, each
in its own directory under runs/<name>/.

examples:
  evoloco study thesis
  evoloco study configs/thesis.yaml --set study.algorithms=[spann,pde] --name thesis_2alg
  evoloco study sweep_large --set sweep.evolution.population=[30,3000]
  evoloco study --resume runs/thesis
""",
    )
    p.add_argument(
        "config",
        nargs="?",
        help="config file or name in configs/ (thesis, quick, sweep_large, ...)",
    )
    _add_run_options(p)

    p = command(
        "report",
        help="tables and plots from a finished (or stopped) run",
        description="""\
(Re)write the tables and plots of a finished run from its saved results: summary.md, ttest.md,
comparisons.md and tables/*.csv (every comparison, evoloco.tables), gait.npz (the best gait,
replayed), plots/f1.png, plots/fronts.png, plots/gait.png. A stopped run (a checkpoint, no final
results) is reported as far as its checkpoint goes, each table marked partial.

examples:
  evoloco report runs/thesis
  evoloco report runs/thesis --no-plots      tables only
""",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--no-plots", action="store_true", help="tables only")

    p = command(
        "render",
        help="video of the best controllers of a run",
        description="""\
Render a video of the best gait of a run (MuJoCo offscreen: EGL or OSMesa; docs/runs.md). With
--algorithm/--arch/--seed, the best gait among the matching experiments; with --each-arch, one
video per architecture. Writes RUN_DIR/best_gait.mp4 (or a GIF without an H.264 encoder).

examples:
  evoloco render runs/thesis
  evoloco render runs/thesis --arch NNType2 --algorithm spann
  evoloco render runs/thesis --each-arch --format gif --width 320 --height 240
""",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--algorithm", help="only this algorithm's experiments")
    p.add_argument("--arch", help="only this architecture's experiments")
    p.add_argument("--seed", type=int, help="only this seed's experiments")
    p.add_argument("--each-arch", action="store_true", help="one video per architecture")
    p.add_argument("--width", type=int, help="pixels, a multiple of 16 (default: run.video_width)")
    p.add_argument(
        "--height", type=int, help="pixels, a multiple of 16 (default: run.video_height)"
    )
    p.add_argument(
        "--fps", type=int, help="target frame rate (default: run.fps); the video plays in real time"
    )
    p.add_argument("--format", choices=("mp4", "gif"), default="mp4")
    p.add_argument("--output", help="output file (default: RUN_DIR/<name>.<format>)")

    p = command(
        "bench",
        help="run a throughput benchmark script",
        description="""\
Run one of the benchmark scripts in benchmarks/ by name, passing the remaining arguments on.
Without a name, list them.

examples:
  evoloco bench
  evoloco bench throughput --help
""",
    )
    p.add_argument("name", nargs="?", help="script name in benchmarks/ (without .py)")
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the script")

    p = command(
        "config",
        help="print a resolved, validated config",
        description="""\
Print a config with every default filled in and overrides applied, after validating it.

examples:
  evoloco config quick
  evoloco config thesis --set evolution.population=300
  evoloco config --list
""",
    )
    p.add_argument(
        "config", nargs="?", default="quick", help="config file or name (default: quick)"
    )
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP
    )
    p.add_argument("--list", action="store_true", help="list the known config names")
    return parser


# ----------------------------------------------------------------------------- commands


def _error(message: str) -> None:
    print(f"evoloco: error: {message}", file=sys.stderr)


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
        return _run_sweep_dir(run_dir, overrides, stop)
    config = rundir.load_run_config(run_dir, overrides)
    _run_and_report(config, stop, run_dir, resume=True)
    return EXIT_OK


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
) -> Path:
    """run -> report -> video -> summary on stdout (a resume of a finished run: nothing)."""
    finished = resume and rundir.finished_generations(run_dir) >= config.evolution.generations
    run_dir = runner.run(config, run_dir, resume=resume, stop=stop)
    if finished:
        return run_dir
    log("writing the report (tables, the best genomes replayed, plots)")
    report.write_report(run_dir, config=config, plots=config.run.plots)
    if config.run.video:
        log("rendering the video of the best gait")
        try:
            log(f"video {render.render_run(run_dir, config=config)}")
        except render.RenderError as err:
            log(f"warning: no video: {err}; `evoloco render {run_dir}` makes it later")
    print(report.summary_text(run_dir))
    return run_dir


def cmd_evolve(args: argparse.Namespace, stop: runner.StopRequest) -> int:
    if args.resume:
        return _resume(args, stop)
    given = _given(args, list(EXPERIMENT_FLAGS))
    shortcuts = [f"{EXPERIMENT_FLAGS[flag]}={json.dumps(value)}" for flag, value in given]
    config = config_mod.load_config(args.config, shortcuts + _run_overrides(args))
    _log_base(args.config)
    _run_and_report(config, stop)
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
        _run_and_report(points[0][1], stop)
        return EXIT_OK
    # A sweep: runs/<name>/<label>/ per point; every directory is made before the first runs.
    first = points[0][1]
    parent_cfg = config_mod.replace(first, run={"name": first.run.name or Path(args.config).stem})
    parent = rundir.new_run_dir(parent_cfg)
    parent.mkdir(parents=True)
    labels = []
    info = runner.versions()
    for label, cfg in points:
        cfg = config_mod.replace(cfg, run={"out_dir": str(parent), "name": label})
        rundir.create(cfg, info, parent / label)
        labels.append(label)
    rundir.save_sweep(parent, labels)
    log(f"sweep of {len(labels)} studies in {parent}")
    return _run_sweep_dir(parent, [], stop)


def _run_sweep_dir(parent: Path, overrides: list[str], stop: runner.StopRequest) -> int:
    labels = rundir.sweep_points(parent)
    for i, label in enumerate(labels):
        run_dir = parent / label
        config = rundir.load_run_config(run_dir, overrides)
        if rundir.finished_generations(run_dir) >= config.evolution.generations:
            log(f"[{i + 1}/{len(labels)}] {label}: complete")
            continue
        log(f"[{i + 1}/{len(labels)}] {label}")
        try:
            _run_and_report(config, stop, run_dir, resume=True)
        except runner.Stopped as stopped:
            stopped.run_dir = parent
            raise
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    written = report.write_report(args.run_dir, plots=not args.no_plots)
    for path in written:
        print(path)
    print()
    print(report.summary_text(args.run_dir))
    return EXIT_OK


def cmd_render(args: argparse.Namespace) -> int:
    common = dict(width=args.width, height=args.height, fps=args.fps, fmt=args.format)
    if args.each_arch:
        if args.arch or args.output:
            raise render.RenderError(
                "--each-arch writes one file per architecture: drop --arch and --output"
            )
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
            print(path)
        return EXIT_OK
    path = render.render_run(
        args.run_dir,
        algorithm=args.algorithm,
        architecture=args.arch,
        seed=args.seed,
        out=args.output,
        **common,
    )
    print(path)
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
        print("benchmarks (evoloco bench NAME [ARGS...]):")
        for name, path in sorted(scripts.items()):
            print(f"  {name:20s} {path}")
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
            print(name)
        return EXIT_OK
    points = config_mod.load_sweep(args.config, args.overrides)
    note = config_mod.base_note(args.config)
    if note:
        print(f"# {note}")
    for label, cfg in points:
        if label:
            print(f"# sweep point {label}")
        print(config_mod.to_yaml(cfg), end="")
        print(f"# config hash {config_mod.config_hash(cfg)}")
    return EXIT_OK


def _print_versions() -> int:
    print(rundir.to_json(runner.versions()))
    return EXIT_OK


COMMANDS = {
    "evolve": cmd_evolve,
    "study": cmd_study,
    "report": cmd_report,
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
        name = runner.signal_name(signum)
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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `evoloco` console script; returns the exit code."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.version:
        return _print_versions()
    if not args.command:
        parser.print_help()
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
    except (rundir.RunDirError, runner.RunError, report.ReportError, render.RenderError) as err:
        _error(str(err))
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


if __name__ == "__main__":
    sys.exit(main())
