"""The `evoloco` command: evolve, study, report, reproduce, render, bench, config.

Exit codes: 0 done (or stopped by run.stop_after, with a checkpoint; or a reader of standard
output that closed it early, as `| head` does, which ends the command quietly), 1 the run, report
or video could not be made, 2 bad command line, config or environment variable, 130 interrupted by
Ctrl-C, 143 by SIGTERM.

Signals: a command runs in a worker thread while the main thread waits for it and handles
SIGINT (Ctrl-C) and SIGTERM, so both work at every stage. While generations run, the first one
stops the run after the chunk in progress with a checkpoint (exit 130 or 143; --resume continues
it); at any other stage (compiling, evaluating generation 0, writing results, report, video), or
on a second signal, the command stops at once: every file already written is whole (atomic
writes), and the last checkpoint stands.

Importing this module keeps OpenGL out of the process and sets up the compile cache (both must
happen before mujoco and jax are imported), so it is the program's entry point, not a library.
It parses the command line before JAX and MuJoCo load (the commands live in evoloco.commands,
which imports them: about 4 s), so --help and usage errors answer at once.
"""

from __future__ import annotations

import argparse
import functools
import importlib.metadata
import os
import platform
import sys
from pathlib import Path

import evoloco
from evoloco import logs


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
    both caches off (Warp then keeps its own default cache); any value but 0 and 1 is refused
    before a command runs (evoloco.environ.environment). An empty EVOLOCO_CACHE_DIR is unset.
    """
    if os.environ.get("EVOLOCO_COMPILE_CACHE", "1") == "0":
        return
    given = os.environ.get("EVOLOCO_CACHE_DIR", "")
    root = Path(given).expanduser() if given else Path.home() / ".cache" / "evoloco"
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(root / "jax"))
    os.environ.setdefault("WARP_CACHE_PATH", str(root / "warp"))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")


_isolate_gl()
_persistent_compile_cache()

MAIN_HELP = """\
Evolve quadruped locomotion controllers on MuJoCo MJX (Teo 2003, chapter 3, rebuilt in JAX).

examples:
  evoloco evolve                                  quick study (configs/quick.yaml), 30 s on 2 cores
  evoloco evolve --set evolution.generations=50   any config value can be overridden
  evoloco study thesis                            the thesis study (Table 3.4; GPU recommended)
  evoloco study --resume runs/thesis              continue a stopped run
  evoloco study thesis --tensorboard              watch it: tensorboard --logdir runs
  evoloco evolve --resume runs/x --generations 50 extend a run to 50 generations
  evoloco report runs/thesis                      tables and plots from saved results
  evoloco render runs/thesis --arch NNType3       video of the best NNType3 gait
  evoloco bench throughput                        run benchmarks/throughput.py
  evoloco config quick                            print a resolved config

A resumed or extended run is bit for bit the unbroken one on the CPU's plain C physics (impl c,
the CPU's default), not on a GPU, whose physics rounds with the order of its atomics (README,
"Reproducibility").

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
        help="evolution.generations; with --resume, more than the run's own extends it (on the "
        "CPU's C physics bit for bit as if asked for from the start; not on a GPU)",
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
    p.add_argument(
        "--tensorboard",
        nargs="?",
        const=True,
        metavar="DIR",
        help="write each generation's metrics as TensorBoard event files as the run goes, into "
        "DIR (default: RUN_DIR/tensorboard; a CONFIG goes before the flag: study thesis "
        "--tensorboard); needs tensorboardX (the tensorboard extra); not for a sweep",
    )


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evoloco", description=MAIN_HELP, formatter_class=_Formatter
    )
    parser.add_argument(
        "--version",
        action="store_true",
        help="print the version (and the physics stack's) and exit",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    command = functools.partial(sub.add_parser, formatter_class=_Formatter)

    p = command(
        "evolve",
        help="one run with the quick defaults",
        description="""\
Evolve controllers: one run directory holding every algorithm x architecture x seed of the config
(default: configs/quick.yaml, a SPANN study: 30 s on a 2-core CPU at load 1.1-1.3, compiling
included, docs/quick_run/README.md). Writes the config, versions, history, best genomes, Pareto
fronts, t-test tables, plots and a video of the best gait into runs/<name>; checkpoints as it goes.
Ctrl-C stops after the current chunk of generations with a checkpoint; --resume continues it.

examples:
  evoloco evolve
  evoloco evolve --generations 100 --arch NNType0 NNType1 NNType2 NNType3 --seeds 0 1 2 3 4
  evoloco evolve --config thesis --set evolution.generations=10 --name try1
  evoloco evolve --resume runs/try1
""",
    )
    p.add_argument("--config", help="config file or name in configs/ (default: quick)")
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
replayed) and five plots: plots/f1.png (best f1 per generation), plots/fronts.png (the final
Pareto fronts), plots/rates.png (the self-adapted rates), plots/hypervolume.png (per generation)
and plots/gait.png (the best gait's joint angles). A stopped run (a checkpoint, no final results)
is reported as far as its checkpoint goes, each table marked partial.

examples:
  evoloco report runs/thesis
  evoloco report runs/thesis --no-plots      tables only
""",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--no-plots", action="store_true", help="tables only")

    p = command(
        "reproduce",
        help="the thesis's setup and the related paper's claims, tested on a run",
        description="""\
Test a finished run of the thesis design against chapter 3 and Teo & Abbass 2004: the chapter's
own test (every architecture against NNType0 on f1, alpha 0.05 and 0.01), then every claim with
its source, a computed verdict, the difference's 95% interval and the smallest difference the
seeds could detect (docs/reproduction.md is this page for the committed runs).

examples:
  evoloco reproduce runs/thesis
  evoloco reproduce runs/thesis --population-sweep runs/population_sweep --out page.md
""",
    )
    p.add_argument("run", metavar="RUN", help="a run directory (finished, or stopped: partial)")
    p.add_argument(
        "--beside",
        action="append",
        default=[],
        metavar="RUN",
        help="another run of the design, its verdicts set beside RUN's (e.g. the Warp run)",
    )
    p.add_argument("--population-sweep", metavar="SWEEP", help="a sweep over evolution.population")
    p.add_argument("--also", action="append", default=[], metavar="RUN", help="an older run")
    p.add_argument(
        "--mix-versions", action="store_true", help="report runs of different algorithm versions"
    )
    p.add_argument(
        "--replay-c",
        action="append",
        default=[],
        metavar="JSON",
        help="a benchmarks/replay_c.py result: the run's best genomes replayed in plain MuJoCo "
        "(C, float64), quoted beside what evolution recorded (repeatable)",
    )
    p.add_argument("--out", help="write here (between its markers if it has them), not stdout")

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
    p.add_argument(
        "--format", choices=("mp4", "gif"), help="mp4 or gif (default: --output's suffix, or mp4)"
    )
    p.add_argument("--output", help="output file, .mp4 or .gif (default: RUN_DIR/<name>.<format>)")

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


VERSION_OF = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "warp-lang")  # the stack under the physics


def version_line() -> str:
    """'evoloco 0.1.0 (Python 3.11.7, jax 0.10.2, ...)' from the installed packages' metadata,
    without importing them (each run's versions.json has the full record)."""
    found = [f"Python {platform.python_version()}"]
    for dist in VERSION_OF:
        try:
            found.append(f"{dist} {importlib.metadata.version(dist)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    return f"evoloco {evoloco.__version__} ({', '.join(found)})"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `evoloco` console script; returns the exit code (evoloco.commands)."""
    parser = _build_parser()
    args = parser.parse_args(argv)  # --help and usage errors exit here, before JAX loads
    if args.version:
        print(version_line())
        return 0
    if not args.command:
        parser.print_help()
        return 2
    logs.to_stderr()  # the evoloco logger's lines as 'evoloco: MESSAGE' on stderr
    try:
        from evoloco import commands  # noqa: PLC0415 - JAX and MuJoCo load once parsed
    except KeyboardInterrupt:
        print("\nevoloco: interrupted", file=sys.stderr)
        return 130
    return commands.run(args)


if __name__ == "__main__":
    sys.exit(main())
