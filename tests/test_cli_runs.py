"""The `evoloco` command's runs over time, as subprocesses on tiny settings: stopped
(run.stop_after, Ctrl-C, SIGTERM) and resumed to the uninterrupted reference run of
tests/cli_helpers.py bit for bit, resumes refused (a held lock, a corrupt or changed checkpoint, a
changed experiment), finished and stopped runs extended, file modes under a umask, and the study
command and its sweeps.
"""

import fcntl
import json
import os
import pty
import shutil
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from evoloco import programs
from tests import cli_helpers
from tests.cli_helpers import (
    GENERATIONS,
    HISTORY_FIELDS,
    NO_GL,
    ONE_EVALUATION,
    TINY,
    load_npz,
    ok,
    read_metrics,
    tree_digest,
)
from tests.cli_process import evoloco

pytestmark = cli_helpers.MARKS
env, work, reference = cli_helpers.env, cli_helpers.work, cli_helpers.reference  # fixtures


# ----------------------------------------------------------------------------- stop and resume


def assert_same_results(run, ref):
    h, r = load_npz(run / "history.npz"), load_npz(ref / "history.npz")
    assert sorted(h) == sorted(r)
    for k in r:
        np.testing.assert_array_equal(h[k], r[k], err_msg=k)
    b, rb = load_npz(run / "best_genomes.npz"), load_npz(ref / "best_genomes.npz")
    for k in rb:
        np.testing.assert_array_equal(b[k], rb[k], err_msg=k)
    assert json.loads((run / "fronts.json").read_text()) == json.loads(
        (ref / "fronts.json").read_text()
    )


def _run_on_pty(args, env, cwd):
    """Run with stderr on a pseudo-terminal (as in a shell); return (exit code, stderr text)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 24 x 100
    proc = subprocess.Popen(
        [sys.executable, "-m", "evoloco.cli", *map(str, args)],
        env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=slave, text=True,
    )  # fmt: skip
    os.close(slave)
    chunks = []

    def drain():
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    proc.communicate(timeout=900)
    reader.join(timeout=10)
    os.close(master)
    return proc.returncode, b"".join(chunks).decode(errors="replace")


@pytest.fixture(scope="module")
def stopped(reference, env, work):
    """A run stopped by run.stop_after=4, and pristine copies of it for the refusal tests."""
    proc = ok(evoloco(["evolve", *TINY, "--name", "stopped", "--set", "run.stop_after=4"],
                      env, work))  # fmt: skip
    run = work / "runs" / "stopped"
    copies = work / "stopped_copies"
    copies.mkdir()
    shutil.copytree(run, copies / "pristine")
    return run, proc, copies


def test_stop_after_leaves_a_checkpoint_only(stopped):
    run, proc, _ = stopped
    assert "generation 4" in proc.stderr and f"--resume {Path('runs') / 'stopped'}" in proc.stderr
    assert (run / "checkpoint.npz").is_file() and not (run / "history.npz").exists()
    ck = load_npz(run / "checkpoint.npz")
    assert list(ck["history/generation"]) == [1, 2, 3, 4]


def test_resume_equals_one_uninterrupted_run_and_shows_progress(stopped, reference, env, work):
    run, _, _ = stopped
    code, tty = _run_on_pty(["evolve", "--resume", run, "--no-video"], env, work)
    assert code == 0, tty
    assert_same_results(run, reference[0])
    # the progress bar, on a terminal: generation count, best f1 and time left
    assert f"{GENERATIONS}/{GENERATIONS}" in tty and "best f1" in tty and "<" in tty, tty


def test_thinned_fronts_resumed_equal_the_unbroken_runs_at_their_generations(reference, env, work):
    # run.fronts_every=3 keeps the fronts of generations 3, 6 and the last (8); stopped at 4 and
    # resumed, the run is the unbroken reference bit for bit, fronts included where they are kept
    thin = [*TINY, "--set", "run.fronts_every=3", "--no-video", "--no-plots"]
    ok(evoloco(["evolve", *thin, "--name", "thin", "--set", "run.stop_after=4"], env, work))
    run = work / "runs" / "thin"
    assert list(load_npz(run / "checkpoint.npz")["history/front_generation"]) == [3, 4]
    ok(evoloco(["evolve", "--resume", run, "--no-video", "--no-plots"], env, work))
    h, r = load_npz(run / "history.npz"), load_npz(reference[0] / "history.npz")
    assert list(h["front_generation"]) == [3, 6, 8]
    kept = np.searchsorted(r["generation"], [3, 6, 8])
    for k in r:
        want = r[k][kept] if k.startswith("front_") else r[k]
        np.testing.assert_array_equal(h[k], want, err_msg=k)
    assert json.loads((run / "fronts.json").read_text()) == json.loads(
        (reference[0] / "fronts.json").read_text()
    )


def test_programs_compile_in_sight(reference, stopped):
    """Each program is named with its shapes as it starts compiling, then comes its time and what
    the compile cache does with it: nothing, for programs that call C MuJoCo (the CPU's physics);
    JAX's cache itself is checked in tests/test_runner.py."""
    first, again = reference[1].stderr.splitlines(), stopped[1].stderr.splitlines()
    assert "evoloco: compiling generation 0 (evaluate 64 creatures x 20 steps)" in first, first
    assert "evoloco: compiling the replay (1 creature x 20 steps, recorded)" in first, first

    def compiled(lines, name):
        return next(ln for ln in lines if ln.startswith(f"evoloco: compiled {name} in "))

    for lines, names in (
        (first, ("generation 0", "2 generations", "the replay")),
        (again, ("generation 0", "2 generations")),
    ):
        for name in names:
            assert compiled(lines, name).endswith(programs.HOST_NOTE), lines


def _signal_after_first_checkpoint(name, signum, env, work):
    """Start a tiny run, send `signum` once its first checkpoint exists: (run dir, exit, stderr)."""
    run = work / "runs" / name
    proc = subprocess.Popen(
        [sys.executable, "-m", "evoloco.cli", "evolve", *TINY, "--name", name, "--no-video",
         "--no-plots"],
        env=env, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.time() + 600
    while not (run / "checkpoint.npz").exists() and proc.poll() is None:
        assert time.time() < deadline, "no checkpoint appeared"
        time.sleep(0.05)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=600)
    if proc.returncode == 0:
        pytest.skip(f"the run finished before {signal.Signals(signum).name} arrived")
    return run, proc.returncode, err


def test_ctrl_c_writes_a_checkpoint_and_resume_completes(reference, env, work):
    run, code, err = _signal_after_first_checkpoint("sigint", signal.SIGINT, env, work)
    assert code == 130, err
    assert "Traceback" not in err and "interrupted at generation" in err and "--resume" in err
    gen = load_npz(run / "checkpoint.npz")["history/generation"]
    assert 2 <= len(gen) < GENERATIONS and not (run / "history.npz").exists()
    # resume, now with a video but no usable OpenGL: the run completes and warns
    no_gl = NO_GL(env)
    proc = ok(evoloco(["evolve", "--resume", run, "--set", "run.video=true"], no_gl, work))
    assert "warning: no video" in proc.stderr and "apt-get install" in proc.stderr
    assert f"`evoloco render {run}` makes it later" in proc.stderr
    assert not list(run.glob("*.mp4")) and not list(run.glob("*.gif"))
    assert_same_results(run, reference[0])


def test_sigterm_stops_like_ctrl_c(reference, env, work):
    run, code, err = _signal_after_first_checkpoint("sigterm", signal.SIGTERM, env, work)
    assert code == 143, err
    assert "Traceback" not in err and "interrupted at generation" in err and "SIGTERM" in err
    assert f"--resume {Path('runs') / 'sigterm'}" in err
    gen = load_npz(run / "checkpoint.npz")["history/generation"]
    assert 2 <= len(gen) < GENERATIONS and not (run / "history.npz").exists()


def test_ctrl_c_while_compiling_stops_at_once(env, work):
    # steps=13: a program the compile cache has never finished, so compiling takes a while
    args = ["evolve", *TINY, "--set", "evolution.steps=13", "--name", "compiling"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "evoloco.cli", *args],
        env=env, cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if "compiling" in line:
            break
    assert "compiling" in "".join(lines), lines
    time.sleep(1.0)
    sent = time.time()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert time.time() - sent < 15, "Ctrl-C waited for the compile"
    assert "Traceback" not in err and "stopped at once" in err
    assert not (work / "runs" / "compiling").exists()


def test_one_writer_per_run_directory(stopped, env, work):
    _, _, copies = stopped
    run = copies / "locked"
    shutil.copytree(copies / "pristine", run)
    held = os.open(run, os.O_RDONLY)  # what a running `evoloco --resume` holds
    try:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        _refused(env, work, run, ["in use by another evoloco process"])
    finally:
        os.close(held)


def _refused(env, work, run, words, code=1, extra=()):
    before = tree_digest(run)
    proc = evoloco(["evolve", "--resume", run, *extra], env, work, timeout=600)
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in proc.stderr, proc.stderr
    assert tree_digest(run) == before, "a refused resume changed the run directory"


def test_corrupt_checkpoint_is_refused(stopped, env, work):
    _, _, copies = stopped
    run = copies / "corrupt"
    shutil.copytree(copies / "pristine", run)
    data = (run / "checkpoint.npz").read_bytes()
    (run / "checkpoint.npz").write_bytes(data[: len(data) // 2])
    _refused(env, work, run, ["refusing checkpoint", "corrupt", "Nothing was changed"])


def test_checkpoint_of_another_config_is_refused(stopped, env, work):
    _, _, copies = stopped
    run = copies / "otherconfig"
    shutil.copytree(copies / "pristine", run)
    text = (run / "config.yaml").read_text()
    assert "steps: 20" in text
    (run / "config.yaml").write_text(text.replace("steps: 20", "steps: 21"))
    # found by rundir.verify_setup before anything compiles (issue 41), against setup.json and,
    # in a run older than setup.json, against the checkpoint
    words = ["config.yaml was changed after the run", "evolution.steps is 21 there, 20 in the run"]
    _refused(env, work, run, [*words, "setup.json's"])
    (run / "setup.json").unlink()
    _refused(env, work, run, [*words, "checkpoint.npz's"])


def test_checkpoint_with_wrong_shapes_is_refused(stopped, env, work):
    _, _, copies = stopped
    run = copies / "shapes"
    shutil.copytree(copies / "pristine", run)
    ck = load_npz(run / "checkpoint.npz")
    key = max((k for k in ck if k.startswith("state/")), key=lambda k: ck[k].size)
    ck[key] = ck[key][..., :-1]  # a state leaf of the wrong shape, metadata untouched
    with open(run / "checkpoint.npz", "wb") as f:
        np.savez(f, **ck)
    _refused(env, work, run, ["refusing checkpoint", "state leaf"])


def test_resume_may_not_change_the_experiment(stopped, env, work):
    _, _, copies = stopped
    run = copies / "pristine"
    _refused(env, work, run, ["only run.*", "evolution.steps"], code=2,
             extra=["--set", "evolution.steps=5"])  # fmt: skip


# ----------------------------------------------------------------------------- extend


def without_seconds(lines):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in lines]


def _modes(run):
    return {str(p.relative_to(run)): p.stat().st_mode & 0o777 for p in sorted(run.rglob("*"))}


@pytest.fixture(scope="module")
def extended(reference, env, work):
    """A finished run of 4 generations extended to the reference's 8, all under umask 077."""
    four = [a if a != f"evolution.generations={GENERATIONS}" else "evolution.generations=4"
            for a in TINY]  # fmt: skip
    ok(evoloco(["evolve", *four, "--name", "ext"], env, work, umask=0o077))
    run = work / "runs" / "ext"
    assert list(load_npz(run / "history.npz")["generation"]) == [1, 2, 3, 4]
    proc = ok(evoloco(["evolve", "--resume", run, "--generations", GENERATIONS], env, work,
                      umask=0o077))  # fmt: skip
    return run, proc


def test_extending_a_finished_run_equals_an_unbroken_one(extended, reference):
    run, proc = extended
    assert f"extending {run} from 4 to {GENERATIONS} generations" in proc.stderr
    assert_same_results(run, reference[0])
    assert yaml.safe_load((run / "config.yaml").read_text())["evolution"]["generations"] == 8
    assert f"{GENERATIONS} generations" in (run / "summary.md").read_text()
    assert "Partial" not in (run / "summary.md").read_text()
    assert without_seconds(read_metrics(run)) == without_seconds(read_metrics(reference[0]))


def test_files_get_the_mode_the_umask_gives(extended, reference):
    """Every file of a run directory (video included) is 0666 and every folder 0777, less the
    umask, whatever wrote it (run files used to be 0600: a temporary file's mode)."""
    for run, umask in ((reference[0], 0o022), (extended[0], 0o077)):
        modes = _modes(run)
        assert "best_gait.mp4" in modes and "plots/f1.png" in modes and "metrics.jsonl" in modes
        for name, mode in modes.items():
            want = (0o777 if (run / name).is_dir() else 0o666) & ~umask
            assert mode == want, f"{run.name}/{name}: {oct(mode)}, umask {oct(umask)}"


@pytest.fixture(scope="module")
def stopped_short(reference, env, work):
    """A run of 6 generations stopped at 4, from a config that takes the rest from its base."""
    _write_tiny_config(work / "tiny_base.yaml", GENERATIONS)
    (work / "tiny6.yaml").write_text(
        "base: tiny_base.yaml\nevolution: {generations: 6}\nrun: {stop_after: 4}\n"
    )
    proc = ok(evoloco(["study", "tiny6.yaml", "--name", "short6", "--no-plots"], env, work))
    run = work / "runs" / "short6"
    assert not (run / "history.npz").exists()
    copies = work / "short6_copies"
    copies.mkdir()
    shutil.copytree(run, copies / "pristine")
    return run, proc, copies


def test_a_run_says_which_defaults_its_base_gave(stopped_short):
    run, proc, _ = stopped_short
    (line,) = [ln for ln in proc.stderr.splitlines() if ln.startswith("evoloco: config: ")]
    assert "tiny6.yaml gives evolution.generations, run.stop_after" in line, line
    assert "its base tiny_base.yaml gives evolution.population" in line and "study" in line, line
    saved = yaml.safe_load((run / "config.yaml").read_text())  # the whole merged config
    assert saved["evolution"] == {
        "population": 8, "generations": 6, "steps": 20, "num_hidden": 15, **ONE_EVALUATION
    }  # fmt: skip
    assert saved["study"]["algorithms"] == ["spann", "pde"] and "base" not in saved


def test_report_of_a_stopped_run_is_marked_partial(stopped_short, env, work):
    _, _, copies = stopped_short
    run = copies / "report"
    shutil.copytree(copies / "pristine", run)
    proc = ok(evoloco(["report", run], env, work))
    ck = load_npz(run / "checkpoint.npz")
    assert list(ck["history/generation"]) == [1, 2, 3, 4]
    for name in ("summary.md", "comparisons.md"):
        text = (run / name).read_text()
        assert text.startswith("**Partial run**") and "generation 4 of 6" in text, name
    assert "**Partial run**" in proc.stdout
    # the table holds what the checkpoint holds: the best f1 of generation 4
    final = ck["history/best_distance"][-1]
    row = next(ln for ln in (run / "summary.md").read_text().splitlines()
               if ln.startswith("| pde | NNType3 |"))  # fmt: skip
    assert f"| {final[1, 1].max():.4f} |" in row, row
    # and the best genomes it kept, replayed
    replayed = json.loads((run / "replayed.json").read_text())
    assert [r["recorded"] for r in replayed] == [float(x) for x in final.ravel()]
    assert (run / "plots" / "f1.png").is_file() and (run / "gait.npz").is_file()
    assert not (run / "history.npz").exists()


def test_extending_a_stopped_run_equals_an_unbroken_one(stopped_short, reference, env, work):
    _, _, copies = stopped_short
    run = copies / "extend"
    shutil.copytree(copies / "pristine", run)
    # a line the checkpoint does not cover, as a run killed after chunk 6 but before its
    # checkpoint leaves it: the resume runs chunk 6 again and must not write it twice
    lines = read_metrics(run)
    assert [r["generation"] for r in lines] == [2, 4]
    with open(run / "metrics.jsonl", "a") as f:
        f.write(json.dumps({**lines[-1], "generation": 6}) + "\n")
    ok(evoloco(["study", "--resume", run, "--generations", GENERATIONS, "--no-video",
                "--no-plots"], env, work))  # fmt: skip
    assert_same_results(run, reference[0])
    assert without_seconds(read_metrics(run)) == without_seconds(read_metrics(reference[0]))


def test_every_other_change_of_an_extended_run_is_refused(stopped_short, env, work):
    _, _, copies = stopped_short
    run = copies / "pristine"
    _refused(env, work, run, ["can only be extended", "evolution.generations = 6"], code=2,
             extra=["--generations", "5"])  # fmt: skip
    _refused(env, work, run, ["only run.*", "evolution.population"], code=2,
             extra=["--generations", "8", "--set", "evolution.population=9"])  # fmt: skip


# ----------------------------------------------------------------------------- studies and sweeps


def _write_tiny_config(path, generations, sweep=None):
    c = {
        "evolution": {"population": 8, "steps": 20, "generations": generations},
        "study": {"seeds": [0, 1], "architectures": ["NNType0", "NNType3"],
                  "algorithms": ["spann", "pde"]},
        "run": {"chunk": 2, "checkpoint_every": 2, "video": False},
    }  # fmt: skip
    if sweep:
        c["sweep"] = sweep
    path.write_text(yaml.safe_dump(c))
    return path


def test_study_command_matches_the_first_generations(reference, env, work):
    config = _write_tiny_config(work / "tiny2.yaml", 2)
    ok(evoloco(["study", config, "--name", "study2", "--no-plots"], env, work))
    h = load_npz(work / "runs" / "study2" / "history.npz")
    r = load_npz(reference[0] / "history.npz")
    for k in HISTORY_FIELDS:
        np.testing.assert_array_equal(h[k], r[k][:2], err_msg=k)


def test_sweep_study(reference, env, work):
    config = _write_tiny_config(work / "sweep.yaml", 2, sweep={"evolution.generations": [2, 4]})
    ok(evoloco(["study", config, "--no-plots"], env, work))
    parent = work / "runs" / "sweep"
    assert json.loads((parent / "sweep.json").read_text())["points"] == [
        "generations=2", "generations=4"
    ]  # fmt: skip
    for g in (2, 4):
        h = load_npz(parent / f"generations={g}" / "history.npz")
        assert list(h["generation"]) == list(range(1, g + 1))
