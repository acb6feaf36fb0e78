"""Bad input and faults, tried as a user meets them (issue 31): the `evoloco` command in a
subprocess on tiny settings. Each case ends in one line that names the cause, a non-zero exit, no
traceback, and leaves every file as it was (nothing made, no good file replaced); each silently
wrong case is made right or refused.

One tiny finished run (`finished`: 24 generations, a checkpoint after each) is made once and
copied for every case that needs a run directory; most cases fail before anything compiles. The
fault-injection cases run tiny runs under a tmpfs too small for the checkpoint, a read-only run
directory, SIGKILL at seeded random moments, and two processes on one run directory.
"""

import errno
import fcntl
import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from evoloco import config as cfg
from evoloco import report, rundir, study
from tests import cli_process

pytestmark = pytest.mark.slow  # faults of the evoloco command, as subprocesses

GENERATIONS = 24  # each a chunk with a checkpoint: a SIGKILL at random lands in one or the other
TINY = [
    "--set", "evolution.population=8",
    "--set", "evolution.steps=10",
    "--set", f"evolution.generations={GENERATIONS}",
    "--set", "study.seeds=[0]",
    "--set", "study.architectures=[NNType0]",
    "--set", "run.chunk=1",
    "--set", "run.checkpoint_every=1",
    "--no-video",
]  # fmt: skip
TINY_YAML = """\
evolution: {population: 8, steps: 10, generations: 24}
study: {seeds: [0], architectures: [NNType0], algorithms: [spann]}
run: {chunk: 1, checkpoint_every: 1, video: false}
"""


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = os.environ.get("EVOLOCO_TEST_CACHE") or str(tmp_path_factory.mktemp("jax_cache"))
    e = dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=cache)
    e.update(PYTHONUNBUFFERED="1", EVOLOCO_C_THREADS="1")
    e.pop("MUJOCO_GL", None)
    e.pop("EVOLOCO_MEMORY_LIMIT", None)
    return e


def evoloco(args, env, cwd, timeout=600, **kw):
    return cli_process.evoloco(args, env, cwd, timeout=timeout, **kw)


def ok(proc):
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


def tree_digest(path: Path) -> dict[str, str]:
    """{relative path: sha256} of every file and folder under `path`."""
    out = {}
    for p in sorted(Path(path).rglob("*")):
        rel = str(p.relative_to(path))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def one_line(proc, code, words=()) -> str:
    """The one error line of a refused command; asserts the exit code and no traceback."""
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("evoloco: error:")]
    assert len(lines) == 1, proc.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def finished(env, tmp_path_factory):
    """A finished tiny run (runs/done) and its stderr."""
    work = tmp_path_factory.mktemp("faults")
    proc = ok(evoloco(["evolve", *TINY, "--name", "done"], env, work))
    return work / "runs" / "done", proc.stderr


def copy_run(finished, tmp_path, name="run") -> Path:
    run = tmp_path / name
    shutil.copytree(finished[0], run)
    return run


# ----------------------------------------------------------------------------- refused at once


def _setup(tmp_path: Path, finished) -> dict[str, str]:
    """The files the REFUSED cases name, made fresh in tmp_path."""
    (tmp_path / "afile").write_text("not a folder\n")
    (tmp_path / "tiny.yaml").write_text(TINY_YAML)
    (tmp_path / "dup.yaml").write_text(TINY_YAML + "sweep: {evolution.population: [8, 8]}\n")
    (tmp_path / "dup2.yaml").write_text(TINY_YAML + "sweep: {creature.friction: [0.5, 0.50]}\n")
    run = copy_run(finished, tmp_path)
    edited = copy_run(finished, tmp_path, "edited")
    text = (edited / "config.yaml").read_text()
    (edited / "config.yaml").write_text(text.replace("NNType0", "NNType3"))
    stopped = tmp_path / "stopped"
    stopped.mkdir()
    for name in ("config.yaml", "versions.json", "checkpoint.npz", "metrics.jsonl"):
        shutil.copy(run / name, stopped / name)
    bad_metrics = tmp_path / "bad_metrics"
    shutil.copytree(stopped, bad_metrics)
    with open(bad_metrics / "metrics.jsonl", "a") as f:
        f.write('{"generation": 25, "sec\n')
    random_ckpt = tmp_path / "random_ckpt"
    shutil.copytree(stopped, random_ckpt)
    (random_ckpt / "checkpoint.npz").write_bytes(random.Random(0).randbytes(4096))
    bad_config = tmp_path / "bad_config"
    shutil.copytree(stopped, bad_config)
    (bad_config / "config.yaml").write_text("evolution: {population: 8\nstudy: [\n")
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    shutil.copytree(stopped, sweep / "population=8")
    (sweep / "sweep.json").write_text('{"points": ["population=8"')
    # issue 41
    no_ckpt = copy_run(finished, tmp_path, "edited_no_ckpt")
    (no_ckpt / "checkpoint.npz").unlink()
    (no_ckpt / "config.yaml").write_text(text.replace("NNType0", "NNType3"))
    bad_versions = tmp_path / "bad_versions"
    shutil.copytree(stopped, bad_versions)
    (bad_versions / "versions.json").write_text("{garbage")
    no_versions = tmp_path / "no_versions"
    shutil.copytree(stopped, no_versions)
    (no_versions / "versions.json").unlink()
    outside = tmp_path / "outside_sweep"
    outside.mkdir()
    shutil.copytree(stopped, outside / "p")
    (outside / "sweep.json").write_text('{"points": ["p", "../outside"]}')
    return {
        "AFILE": "afile",
        "TINY": "tiny.yaml",
        "DUP": "dup.yaml",
        "DUP2": "dup2.yaml",
        "RUN": str(run),
        "EDITED": str(edited),
        "BAD_METRICS": str(bad_metrics),
        "RANDOM_CKPT": str(random_ckpt),
        "BAD_CONFIG": str(bad_config),
        "SWEEP": str(sweep),
        "LONG": "y" * 300,
        "EDITED_NO_CKPT": str(no_ckpt),
        "BAD_VERSIONS": str(bad_versions),
        "NO_VERSIONS": str(no_versions),
        "OUTSIDE": str(outside),
    }


REFUSED = [
    # (case, arguments, environment, exit code, words the one line must contain)
    ("2c out-dir is a file", ["evolve", *TINY, "--out-dir", "AFILE"], {}, 1,
     ["afile", "ENOTDIR", "--out-dir"]),
    ("2d out-dir under /proc", ["evolve", *TINY, "--out-dir", "/proc/evoloco"], {}, 1,
     ["/proc", "nothing can be written in it"]),
    ("2e over-long out-dir", ["evolve", *TINY, "--out-dir", "LONG"], {}, 1,
     ["ENAMETOOLONG", "shorter"]),
    ("2e over-long name", ["evolve", *TINY, "--name", "LONG"], {}, 2,
     ["run.name", "255 bytes"]),
    ("2f NUL in a name", ["evolve", *TINY, "--set", 'run.name="a\\0b"'], {}, 2,
     ["run.name", "NUL"]),
    ("3 population 10^9", ["evolve", *TINY, "--set", "evolution.population=1000000000"], {}, 1,
     ["its genomes", "GiB", "fewer creatures in all"]),
    ("4a report of an edited config", ["report", "EDITED"], {}, 1,
     ["config.yaml was changed after the run", "study.architectures", "NNType3"]),
    ("4b render of an edited config", ["render", "EDITED"], {}, 1,
     ["config.yaml was changed after the run"]),
    ("5a substeps 2^31", ["evolve", *TINY, "--set", "creature.substeps=2147483648"], {}, 2,
     ["creature.substeps", "< 2^31"]),
    ("5b iterations 2^31", ["evolve", *TINY, "--set", "creature.iterations=2147483648"], {}, 2,
     ["creature.iterations", "< 2^31"]),
    ("5c ls_iterations 2^40", ["evolve", *TINY, "--set", "creature.ls_iterations=1099511627776"],
     {}, 2, ["creature.ls_iterations", "< 2^31"]),
    ("6a C threads in evolve", ["evolve", *TINY], {"EVOLOCO_C_THREADS": "two"}, 2,
     ["EVOLOCO_C_THREADS", ">= 1", "'two'"]),
    ("6b C threads in report", ["report", "RUN"], {"EVOLOCO_C_THREADS": "0"}, 2,
     ["EVOLOCO_C_THREADS", ">= 1"]),
    ("6c memory limit inf", ["evolve", *TINY], {"EVOLOCO_MEMORY_LIMIT": "inf"}, 2,
     ["EVOLOCO_MEMORY_LIMIT", "8G"]),
    ("6d memory limit -5G", ["evolve", *TINY], {"EVOLOCO_MEMORY_LIMIT": "-5G"}, 2,
     ["EVOLOCO_MEMORY_LIMIT", "-5G"]),
    ("8a sweep [8, 8]", ["study", "DUP"], {}, 2, ["dup.yaml", "same label", "population=8"]),
    ("8b sweep [0.5, 0.50]", ["study", "DUP2"], {}, 2, ["same label", "friction=0.5"]),
    ("10a corrupt metrics.jsonl", ["evolve", "--resume", "BAD_METRICS"], {}, 1,
     [f"metrics.jsonl line {GENERATIONS + 1}", "remove it"]),
    ("10b corrupt sweep.json", ["study", "--resume", "SWEEP"], {}, 1,
     ["sweep.json is corrupt", '{"points"']),
    ("10c corrupt config.yaml", ["evolve", "--resume", "BAD_CONFIG"], {}, 2,
     ["config.yaml", "not valid YAML"]),
    ("10d random checkpoint.npz", ["evolve", "--resume", "RANDOM_CKPT"], {}, 1,
     ["refusing checkpoint", "not an .npz"]),
    ("10d report of a random checkpoint", ["report", "RANDOM_CKPT"], {}, 1,
     ["checkpoint cannot be read", "not an .npz"]),
    ("11a render --width -16", ["render", "RUN", "--width", "-16"], {}, 2,
     ["--width must be", "got -16"]),
    ("11b render --output in a missing folder", ["render", "RUN", "--output", "no/x.mp4"], {}, 2,
     ["--output no/x.mp4", "does not exist"]),
    ("11c render --width 0", ["render", "RUN", "--width", "0"], {}, 2, ["--width", "got 0"]),
    ("11d render --fps 0", ["render", "RUN", "--fps", "0"], {}, 2, ["--fps", "got 0"]),
    ("11e render --fps -5", ["render", "RUN", "--fps", "-5"], {}, 2, ["--fps", "got -5"]),
    ("11 render --height 100", ["render", "RUN", "--height", "100"], {}, 2,
     ["--height", "multiple of 16"]),
    ("12c report of a file", ["report", "/etc/hostname"], {}, 1, ["/etc/hostname is a file"]),
    ("12d weights [0, 0]", ["evolve", *TINY, "--set", "study.algorithms=[weighted_sum]",
     "--set", "algorithms.weighted_sum.weights=[0, 0]"], {}, 2,
     ["algorithms.weighted_sum.weights", "at least one of them > 0"]),
    # issue 41 (the numbers are its items): the cases that need the command itself; the rest
    # (bounds, values, names, out-dirs, render outputs) are in test_faults_fast.py, in process
    ("41-2b report of an edited config without its checkpoint", ["report", "EDITED_NO_CKPT"], {},
     1, ["config.yaml was changed after the run", "setup.json", "NNType3"]),
    ("41-2b render of an edited config without its checkpoint", ["render", "EDITED_NO_CKPT"], {},
     1, ["config.yaml was changed after the run"]),
    ("41-2c resume with a corrupt versions.json", ["evolve", "--resume", "BAD_VERSIONS"], {}, 1,
     ["versions.json", "corrupt", "a resume checks"]),
    ("41-2c resume without versions.json", ["evolve", "--resume", "NO_VERSIONS"], {}, 1,
     ["versions.json: it is missing"]),
    ("41-4 a sweep point ../outside", ["study", "--resume", "OUTSIDE"], {}, 1,
     ["'../outside' is not a folder inside the sweep"]),
    ("41-7d --config on a resume", ["evolve", "--resume", "RUN", "--config", "thesis"], {}, 2,
     ["--config thesis", "keeps the config it was started with", "drop --config"]),
    ("41-8b MUJOCO_GL=bogus", ["render", "RUN"], {"MUJOCO_GL": "bogus"}, 2,
     ["MUJOCO_GL must be one of egl, osmesa, glfw", "'bogus'"]),
    ("41-8e memory limit 10 bytes", ["evolve", *TINY], {"EVOLOCO_MEMORY_LIMIT": "10"}, 1,
     ["10 bytes", "KiB", "raise EVOLOCO_MEMORY_LIMIT"]),
]  # fmt: skip


@pytest.mark.parametrize(("case", "args", "extra", "code", "words"), REFUSED, ids=lambda x: None)
def test_refused_in_one_line_before_compiling(
    env, finished, tmp_path, case, args, extra, code, words
):  # noqa: E501
    names = _setup(tmp_path, finished)
    args = [names.get(a, a) for a in args]
    before = tree_digest(tmp_path)
    proc = evoloco(args, {**env, **extra}, tmp_path)
    one_line(proc, code, words)
    assert "compiling" not in proc.stderr, f"{case}: refused only after compiling"
    assert tree_digest(tmp_path) == before, f"{case}: files changed"


def test_refused_cases_cover_every_item():
    items = {case.split()[0].rstrip("abcdef") for case, *_ in REFUSED}
    assert items >= {"2", "3", "4", "5", "6", "8", "10", "11", "12"}
    assert {"41-2", "41-4", "41-7", "41-8"} <= items


# ----------------------------------------------------------------------------- made right


def test_a_null_section_inherits_from_its_base(env, tmp_path):
    # 1a-1c: `evolution:` holding only a comment, and an empty `study:`, are null in YAML
    (tmp_path / "base.yaml").write_text(TINY_YAML)
    (tmp_path / "child.yaml").write_text(
        "base: base.yaml\nevolution:\n  # nothing here yet\nstudy:\ncreature: {friction: 0.8}\n"
    )
    proc = ok(evoloco(["config", "child.yaml"], env, tmp_path))
    note, *body = proc.stdout.splitlines()
    printed = yaml.safe_load("\n".join(body))
    assert printed["evolution"]["generations"] == 24 and printed["evolution"]["steps"] == 10
    assert printed["study"] == {"seeds": [0], "architectures": ["NNType0"], "algorithms": ["spann"]}
    assert printed["creature"]["friction"] == 0.8
    assert note.startswith("# child.yaml gives creature; its base base.yaml gives evolution, ")


def test_yaml_12_floats_and_the_environment_recorded(env, finished, tmp_path):
    # 12a: 2e-4 is a number; 6: the run records the environment variables it ran under
    proc = ok(evoloco(["config", "quick", "--set", "creature.servo_gain=3e-4"], env, tmp_path))
    assert "servo_gain: 0.0003" in proc.stdout
    versions = json.loads((finished[0] / "versions.json").read_text())
    assert versions["environment"] == {"EVOLOCO_C_THREADS": 1, "EVOLOCO_MEMORY_LIMIT": None}


def test_replay_sentence_names_the_cause_by_the_physics():
    # 4c: a C run's replay differs for no batch reason; only MJX-JAX rounds by batch position
    def sentence(impl):
        res = rundir.RunResults(
            run_dir=Path("r"),
            config=cfg.load_config("quick", [f"physics.impl={impl}"]),
            history={"best_distance": np.ones((1, 1, 1, 1))},
            algorithms=["spann"],
            architectures=["NNType0"],
            seeds=[0],
            best={"distance": np.ones((1, 1, 1))},
        )
        return report.replay_sentence(res, np.full((1, 1, 1), 1.5))

    assert "batch is not the cause" in sentence("c") and "MJX-JAX" not in sentence("c")
    assert "MJX-JAX rounds differently at different positions" in sentence("jax")
    assert "MJX-JAX" not in sentence("warp") and "deterministic" in sentence("warp")


def test_device_built_positions_invert_each_other():
    # 3: the repeated-evaluation positions are built in the program, not as host arrays
    for size, k in ((4, 3), (30, 2), (7, 7)):
        pos = study.repeated_positions(size, k)
        np.testing.assert_array_equal(study.copy_places(size, k), np.argsort(pos, axis=1))


def test_two_unnamed_runs_started_together_get_two_directories(env, finished, tmp_path):
    # 7: same-second starts; each run takes its directory when it makes it (stopped after 2
    # generations: the report is not what this is about)
    args = ["evolve", *TINY, "--set", "run.stop_after=2"]
    procs = [_start(args, env, tmp_path) for _ in range(2)]
    for p in procs:
        err = p.communicate(timeout=600)[1]
        assert p.returncode == 0, err
    made = sorted((tmp_path / "runs").iterdir())
    assert len(made) == 2, made
    want = rundir.read_npz(finished[0] / "history.npz")["best_distance"][:2]
    for run in made:
        got = rundir.read_npz(run / rundir.CHECKPOINT)["history/best_distance"]
        np.testing.assert_array_equal(got, want)


def test_extending_removes_the_old_videos_and_plots(env, finished, tmp_path):
    # 9a, 9b: --no-video --no-plots on an extension leaves no plot or video of the old results
    run = copy_run(finished, tmp_path)
    (run / "best_gait.mp4").write_bytes(b"an old video")
    (run / "gait_spann_NNType0_seed0.gif").write_bytes(b"an old one")
    assert list((run / "plots").glob("*.png"))
    more = GENERATIONS + 1
    ok(evoloco(["evolve", "--resume", run, "--generations", more, "--no-plots"], env, tmp_path))
    assert not list((run / "plots").glob("*.png"))
    assert not list(run.glob("best_gait.*")) and not list(run.glob("gait_*"))
    assert rundir.finished_generations(run) == more


# ----------------------------------------------------------------------------- fault injection


@pytest.fixture
def tmpfs(tmp_path):
    """A mount point for a tmpfs of the test's size (root only); skips where mounting is refused."""
    mounts = []

    def mount(size: str, options: str = "") -> Path:
        where = tmp_path / f"mnt{len(mounts)}"
        where.mkdir()
        opts = f"size={size}" + (f",{options}" if options else "")
        proc = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], capture_output=True
        )
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.decode().strip()})")
        mounts.append(where)
        return where

    yield mount
    for where in reversed(mounts):
        subprocess.run(["umount", "-l", str(where)], check=False)


def test_a_tmpfs_too_small_for_the_checkpoint(env, finished, tmp_path, tmpfs):
    # 2a: a full disk when the extension's checkpoint is written: one line, the old one stands
    disk = tmpfs("4m")
    run = copy_run(finished, disk)
    rundir.unfinish(run)  # a run stopped at its last generation (its results removed)
    for name in list(run.iterdir()):
        if name.name not in ("config.yaml", "versions.json", "checkpoint.npz", "metrics.jsonl"):
            shutil.rmtree(name) if name.is_dir() else name.unlink()
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    (disk / "filler").write_bytes(b"\0" * (free - 16 * 1024))  # room for config.yaml, not more
    before = tree_digest(run)
    proc = evoloco(["evolve", "--resume", run, "--generations", GENERATIONS + 2], env, tmp_path)
    one_line(proc, 1, ["checkpoint.npz", "ENOSPC"])
    after = tree_digest(run)
    assert after["checkpoint.npz"] == before["checkpoint.npz"]
    assert not [p for p in run.iterdir() if p.name.endswith(".tmp")]


def test_a_read_only_run_directory(env, finished, tmp_path, tmpfs):
    # 2b: root writes through file modes, so the folder is a tmpfs remounted read-only
    disk = tmpfs("4m")
    run = copy_run(finished, disk)
    stopped = copy_run(finished, disk, "stopped")
    (stopped / "history.npz").unlink()
    proc = subprocess.run(["mount", "-o", "remount,ro", str(disk)], capture_output=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot remount read-only ({proc.stderr.decode().strip()})")
    before = tree_digest(disk)
    line = one_line(evoloco(["report", run], env, tmp_path), 1, ["EROFS", "read-only"])
    assert "--out-dir" not in line  # 41-8j: a report has no --out-dir
    # 41-1: render on a read-only disk exited 0 and printed the path of no video
    proc = evoloco(["render", run], env, tmp_path)
    line = one_line(proc, 1, ["EROFS", "read-only", "--output"])
    assert proc.stdout == "" and "--out-dir" not in line
    proc = evoloco(["evolve", "--resume", stopped, "--generations", GENERATIONS + 2], env, tmp_path)
    one_line(proc, 1, ["EROFS", "read-only"])
    assert "compiling" not in proc.stderr
    assert tree_digest(disk) == before


def _start(args, env, cwd):
    return subprocess.Popen(
        [sys.executable, "-m", "evoloco.cli", *map(str, args)],
        env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _when_said(proc, words) -> threading.Event:
    """An event set once proc's stderr has a line with one of `words` (stderr kept in .lines)."""
    said, proc.lines = threading.Event(), []

    def watch():
        for line in proc.stderr:
            proc.lines.append(line)
            if any(w in line for w in words):
                said.set()

    threading.Thread(target=watch, daemon=True).start()
    return said


def _kill_at_random(args, env, cwd, rng, most: float) -> None:
    """Run `evoloco args`; SIGKILL it a seeded random time (at most `most` s) after its first
    generation starts (or let it end, if it is done before)."""
    proc = _start(args, env, cwd)
    started = _when_said(proc, ["evaluating generation 0", "resuming", "already complete"])
    while not started.wait(0.05):
        assert proc.poll() is None, "".join(proc.lines)
    time.sleep(rng.uniform(0.0, most))
    proc.send_signal(signal.SIGKILL)
    proc.wait(60)


def _whole_checkpoint(run: Path) -> None:
    """The checkpoint a kill left is absent or a whole archive."""
    if (run / rundir.CHECKPOINT).exists():
        meta = json.loads(str(rundir.read_npz(run / rundir.CHECKPOINT)["meta"]))
        assert 1 <= meta["generation"] <= GENERATIONS


def _same_history(run: Path, ref: Path) -> None:
    ours, theirs = rundir.read_npz(run / "history.npz"), rundir.read_npz(ref / "history.npz")
    assert sorted(ours) == sorted(theirs)
    for k in theirs:
        np.testing.assert_array_equal(ours[k], theirs[k], err_msg=k)


def test_sigkill_at_random_then_two_processes_then_resume_bit_for_bit(env, finished, tmp_path):
    # SIGKILL at a seeded random moment, inside a chunk or a checkpoint write (one after every
    # generation): the checkpoint left is whole. Then a resume, and a second one while the first
    # holds the run: refused in one line, nothing changed. The first ends as the unbroken run.
    rng = random.Random(31)
    run = tmp_path / "runs" / "killed"
    evolving = float(re.search(r"evolved \d+ generations in ([0-9.]+) s", finished[1])[1])
    args = ["evolve", *TINY, "--no-plots", "--name", "killed"]
    _kill_at_random(args, env, tmp_path, rng, evolving)  # while generations run
    assert run.is_dir() and not rundir.is_finished(run)
    _whole_checkpoint(run)
    first = _start(["evolve", "--resume", run, "--no-plots"], env, tmp_path)
    compiling = _when_said(first, ["compiling:"])
    assert compiling.wait(300), "".join(first.lines)
    first.send_signal(signal.SIGSTOP)  # holds the lock, writes nothing meanwhile
    try:
        before = tree_digest(run)
        second = evoloco(["evolve", "--resume", run, "--no-plots"], env, tmp_path)
        one_line(second, 1, ["in use by another evoloco process"])
        assert tree_digest(run) == before
    finally:
        first.send_signal(signal.SIGCONT)
    assert first.wait(600) == 0, "".join(first.lines)
    _same_history(run, finished[0])


def test_a_report_waits_for_the_run_lock(tmp_path):
    # 9c: the report of a run is made under its lock, after a racing writer is done
    order = []
    held = os.open(tmp_path, os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX)

    def report_writer():
        with rundir.lock(tmp_path, wait=True):
            order.append("report")

    t = threading.Thread(target=report_writer)
    t.start()
    time.sleep(0.3)
    order.append("other writer done")
    os.close(held)
    t.join(10)
    assert order == ["other writer done", "report"]


def test_a_failed_sweep_leaves_no_half_made_directory(tmp_path, monkeypatch):
    # 8c, 8d: the sweep's folder is made whole (with sweep.json) or not at all
    points = cfg.load_sweep("quick", ["sweep.evolution.population=[8,9,10]"])
    calls = []

    def create(config, versions, path):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        path.mkdir()
        (path / "config.yaml").write_text(cfg.to_yaml(config))

    monkeypatch.setattr(rundir, "create", create)
    with pytest.raises(OSError):
        rundir.create_sweep(tmp_path / "sw", points, {})
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    rundir.create_sweep(tmp_path / "sw", points, {})
    assert rundir.sweep_points(tmp_path / "sw") == [label for label, _ in points]


# ----------------------------------------------------------------------------- issue 41


def _workers(run: Path) -> list[str]:
    """Command lines of live render workers of `run`'s videos."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            text = cmdline.read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if "evoloco.render_worker" in text and str(run) in text:
            found.append(text)
    return found


def test_a_video_on_a_full_disk_is_refused_and_the_old_one_kept(env, finished, tmp_path, tmpfs):
    # 41-1: a full disk left an unplayable MP4 ("moov atom not found") announced with exit 0
    disk = tmpfs("4m")
    run = copy_run(finished, disk)
    for name in ("plots", "tables", "checkpoint.npz", "metrics.jsonl"):
        shutil.rmtree(run / name) if (run / name).is_dir() else (run / name).unlink()
    (run / "best_gait.mp4").write_bytes(b"the video made before")
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    (disk / "filler").write_bytes(b"\0" * (free - 24 * 1024))
    before = tree_digest(disk)
    proc = evoloco(["render", run, "--width", "320", "--height", "240"], env, tmp_path)
    if "offscreen rendering failed" in proc.stderr:
        pytest.skip("no offscreen OpenGL on this machine")
    one_line(proc, 1, ["best_gait.mp4", "ENOSPC"])
    assert proc.stdout == "" and tree_digest(disk) == before


def test_a_killed_render_leaves_no_worker_and_no_temporary_folder(env, finished, tmp_path):
    # 41-1: SIGKILL of `render` left a worker that wrote the video 10 s later, and a folder
    run = copy_run(finished, tmp_path)
    before = tree_digest(run)
    proc = subprocess.Popen(
        [sys.executable, "-m", "evoloco.cli", "render", str(run), "--width", "1024", "--height",
         "768"], env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not _workers(run):
        assert proc.poll() is None and time.monotonic() < deadline, "no render worker started"
        time.sleep(0.05)
    time.sleep(random.Random(41).uniform(0.0, 3.0))  # while it imports, renders or encodes
    proc.send_signal(signal.SIGKILL)
    proc.wait(60)
    deadline = time.monotonic() + 30
    while _workers(run) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _workers(run)
    time.sleep(2)  # a worker that survived would write its video by now
    assert tree_digest(run) == before


@pytest.mark.parametrize("command", ["report", "render"])
def test_report_and_render_refuse_while_the_run_holds_its_lock(env, finished, tmp_path, command):
    # 41-5: a summary made mid-run said "the run stopped ... --resume"; a video of generation
    # 255 was left in a finished --no-video run
    run = copy_run(finished, tmp_path)
    held = os.open(run, os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX)  # as a running `evolve` holds it
    try:
        before = tree_digest(run)
        doing = {"report": "reporting it", "render": "rendering it"}[command]
        one_line(evoloco([command, run], env, tmp_path), 1, ["in use by another", doing])
        assert tree_digest(run) == before
    finally:
        os.close(held)


def test_a_reader_that_closes_stdout_and_a_full_stdout(env, tmp_path):
    # 41-8h: `evoloco config thesis | head -1` ended with "error: Broken pipe", exit 1
    proc = subprocess.Popen(
        [sys.executable, "-m", "evoloco.cli", "config", "thesis", "--set",
         f"study.seeds={list(range(20000))}"], env=env, cwd=tmp_path,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    first = proc.stdout.readline()
    proc.stdout.close()  # what head -1 does
    err = proc.stderr.read().decode()
    assert proc.wait(120) == 0 and first.startswith(b"creature:"), err
    assert err == "", err
    # 41-8i: stdout to /dev/full said "choose another --out-dir"
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "evoloco.cli", "config", "quick"], env=env, cwd=tmp_path,
            stdout=full, stderr=subprocess.PIPE, text=True, timeout=120,
        )  # fmt: skip
    line = one_line(proc, 1, ["standard output", "ENOSPC"])
    assert "--out-dir" not in line
