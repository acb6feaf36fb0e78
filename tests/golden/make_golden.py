"""Makes the golden resume fixture (issue 35): a tiny version of the thesis study
(configs/thesis.yaml, C physics), stopped midway by the code of the commit that made it, and the
same study run unbroken. `tests/test_golden.py` resumes the stopped run with today's code and
asks for the unbroken run's bits.

Run once, never again: a fixture made anew by changed code would only compare that code with
itself. A change that must alter these bits alters the thesis run's too (benchmarks/thesis_cpu.sh):
restart that run, and say why in benchmarks/NOTES.md, before making the fixture again.

  python -m tests.golden.make_golden
"""

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).parent
STOPPED, UNBROKEN = HERE / "thesis_tiny_stopped", HERE / "thesis_tiny_unbroken"
STOP_AFTER = 3
# the thesis design's four algorithms and four architectures, tiny: 2 seeds x 12 genomes x 20 steps
OVERRIDES = [
    "creature.impl=c",
    "evolution.population=12",
    "evolution.generations=6",
    "evolution.steps=20",
    "study.seeds=[0,1]",
    "run.chunk=2",
    "run.checkpoint_every=0",
    "run.fronts_every=2",
]
FLAGS = ["--no-video", "--no-plots", "--no-progress"]


def study(cwd: Path, name: str, extra: list[str]) -> subprocess.CompletedProcess:
    """`evoloco study thesis` into cwd/runs/NAME (a relative out_dir: no path of this machine in
    the fixture's config.yaml)."""
    sets = [x for o in OVERRIDES + extra for x in ("--set", o)]
    args = ["study", "thesis", "--out-dir", "runs", "--name", name, *sets, *FLAGS]
    command = [sys.executable, "-m", "evoloco.cli", *args]
    return subprocess.run(command, capture_output=True, text=True, cwd=cwd)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "runs"
        done = study(out.parent, "unbroken", [])
        if done.returncode != 0:
            sys.exit(done.stderr)
        stopped = study(out.parent, "stopped", [f"run.stop_after={STOP_AFTER}"])
        if not (out / "stopped" / "checkpoint.npz").is_file():
            sys.exit(stopped.stderr)
        for dest in (STOPPED, UNBROKEN):
            shutil.rmtree(dest, ignore_errors=True)
        shutil.copytree(out / "stopped", STOPPED)
        UNBROKEN.mkdir()
        for name in ("history.npz", "best_genomes.npz"):
            shutil.copy(out / "unbroken" / name, UNBROKEN / name)
    print(sorted(p.name for p in STOPPED.iterdir()), sorted(p.name for p in UNBROKEN.iterdir()))


if __name__ == "__main__":
    main()
