"""The `evoloco` command as a user calls it: subprocesses on tiny settings.

One reference run (8 generations of 2 algorithms x 2 architectures x 2 seeds, population 8, 20
steps) is made once; the other runs use the same shapes and chunk size, so they reuse its
compiled program through JAX's persistent compilation cache (EVOLOCO_TEST_CACHE to keep it
between sessions).
"""

import fcntl
import hashlib
import importlib.metadata
import json
import math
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

import matplotlib.image as mpimg
import numpy as np
import pytest
import yaml

from evoloco import programs
from tests.cli_process import evoloco

# imageio starts ffmpeg with fork+exec, which JAX (imported here) warns about needlessly
pytestmark = [
    pytest.mark.slow,  # the evoloco command as subprocesses
    pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning"),
]
GENERATIONS = 8
TINY = [
    "--set", "evolution.population=8",
    "--set", "evolution.steps=20",
    "--set", f"evolution.generations={GENERATIONS}",
    "--set", "study.seeds=[0,1]",
    "--set", "study.architectures=[NNType0,NNType3]",
    "--set", "study.algorithms=[spann,pde]",
    "--set", "run.chunk=2",
    "--set", "run.checkpoint_every=2",
]  # fmt: skip
ONE_EVALUATION = {"evaluations": 1, "aggregate": "mean"}  # the defaults: the thesis's
HISTORY_FIELDS = (
    "generation best_distance front_distance front_hidden mean_delta mean_eta bound_delta "
    "low_delta bound_eta low_eta num_survivors failed"
).split()


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = os.environ.get("EVOLOCO_TEST_CACHE") or str(tmp_path_factory.mktemp("jax_cache"))
    e = dict(os.environ)
    e.update(
        JAX_PLATFORMS="cpu",
        JAX_COMPILATION_CACHE_DIR=cache,
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        PYTHONUNBUFFERED="1",
    )
    e.pop("MUJOCO_GL", None)
    return e


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


def ok(proc):
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def load_npz(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def tree_digest(path):
    """{relative path: sha256} of every file under path."""
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(Path(path).rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def reference(env, work):
    proc = evoloco(["evolve", *TINY, "--name", "ref"], env, work, umask=0o022)
    ok(proc)
    return work / "runs" / "ref", proc


# ----------------------------------------------------------------------------- help


@pytest.mark.parametrize(
    "command", [None, "evolve", "study", "report", "render", "bench", "config"]
)
def test_help_explains_with_examples(env, work, command):
    proc = ok(evoloco([command, "--help"] if command else ["--help"], env, work, timeout=120))
    assert "example" in proc.stdout
    assert f"evoloco {command or 'evolve'}" in proc.stdout


def test_no_command_prints_help(env, work):
    proc = evoloco([], env, work, timeout=120)
    assert proc.returncode == 2 and "evolve" in proc.stdout


# ----------------------------------------------------------------------------- bad input


BAD = [
    # (arguments, exit code, words the message must contain)
    (["evolve", "--set", "evolution.popsize=8"], 2, ["evolution.popsize", "population"]),
    (["evolve", "--set", "creature.torso_mass=heavy"], 2, ["creature.torso_mass", "number"]),
    (["evolve", "--set", "evolution.population=two"], 2, ["evolution.population", "integer"]),
    (["evolve", "--set", "evolution.steps=0"], 2, ["evolution.steps", ">= 1"]),
    (["evolve", "--set", "creature.friction=-0.5"], 2, ["creature.friction", "> 0"]),
    (["evolve", "--arch", "NNType7"], 2, ["study.architectures", "NNType7", "NNType0"]),
    (["evolve", "--set", "algorithms.pde.crossover_rate=x"], 2, ["algorithms.pde.crossover_rate"]),
    (["evolve", "--config", "no_such_config"], 2, ["no_such_config", "not found", "quick"]),
    (["study", "DIR"], 2, ["directory"]),
    (["study", "BADYAML"], 2, ["bad.yaml", "not valid YAML", "line"]),
    (["study", "BADKEY"], 2, ["badkey.yaml", "study.sedes", "seeds"]),
    (["evolve", "--set", "oops"], 2, ["oops", "section.key=value"]),
    (["evolve", "--set", "run.devices=64"], 2, ["run.devices = 64", "device(s)", "choose 1 to"]),
    (["evolve", "--resume", "NOTRUN"], 1, ["not a run directory"]),
    (["report", "NOTRUN"], 1, ["history.npz"]),
]


@pytest.mark.parametrize(("args", "code", "words"), BAD, ids=lambda x: None)
def test_bad_input_one_clear_message(env, tmp_path, args, code, words):
    (tmp_path / "bad.yaml").write_text("evolution: {population: 8\nstudy: [\n")
    (tmp_path / "badkey.yaml").write_text("study:\n  sedes: [0, 1]\n")
    (tmp_path / "notrun").mkdir()
    (tmp_path / "adir").mkdir()
    sub = {"DIR": "adir", "BADYAML": "bad.yaml", "BADKEY": "badkey.yaml", "NOTRUN": "notrun"}
    args = [sub.get(a, a) for a in args]
    before = tree_digest(tmp_path)
    proc = evoloco(args, env, tmp_path, timeout=300)
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    message = [ln for ln in proc.stderr.splitlines() if ln.startswith("evoloco: error:")]
    assert len(message) == 1, proc.stderr
    for word in words:
        assert word in message[0], message[0]
    assert not (tmp_path / "runs").exists(), "a run directory was created"
    assert tree_digest(tmp_path) == before


# ----------------------------------------------------------------------------- one run


def test_run_directory_layout(reference):
    run, proc = reference
    for name in (
        "config.yaml versions.json checkpoint.npz history.npz best_genomes.npz "
        "fronts.json summary.md ttest.md gait.npz plots/f1.png plots/fronts.png plots/rates.png "
        "plots/gait.png"
    ).split():
        assert (run / name).is_file(), name
    assert not list(run.glob(".*.tmp")), "a temporary file was left behind"
    # not a terminal: no progress bar
    assert "evolving" not in proc.stderr and "\r" not in proc.stderr


def test_resolved_config_and_versions(reference):
    run, _ = reference
    c = yaml.safe_load((run / "config.yaml").read_text())
    assert c["evolution"] == {
        "population": 8, "generations": 8, "steps": 20, "num_hidden": 15, **ONE_EVALUATION
    }  # fmt: skip
    assert c["study"] == {
        "seeds": [0, 1], "architectures": ["NNType0", "NNType3"], "algorithms": ["spann", "pde"]
    }  # fmt: skip
    assert c["creature"]["timestep"] > 0 and "friction" in c["creature"]
    # the default impl "auto" is recorded as what it chose on this machine (a CPU: plain C)
    assert c["physics"]["impl"] == "c" and "impl" not in c["creature"]
    v = json.loads((run / "versions.json").read_text())
    for dist in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy"):
        assert v[dist] == importlib.metadata.version(dist)
    assert v["python"] == ".".join(map(str, sys.version_info[:3]))
    assert v["device"]["platform"] == "cpu"


def test_history_shapes(reference):
    run, _ = reference
    h = load_npz(run / "history.npz")
    G, A, T, S, N = GENERATIONS, 2, 2, 2, 8
    assert list(h["generation"]) == list(range(1, G + 1))
    for k in HISTORY_FIELDS[1:]:
        assert h[k].shape == ((G, A, T, S, N) if k.startswith("front_") else (G, A, T, S)), k
    assert list(h["axis_algorithms"]) == ["spann", "pde"]
    assert list(h["axis_architectures"]) == ["NNType0", "NNType3"]
    assert list(h["axis_seeds"]) == [0, 1]
    # elitism: the best f1 never drops
    assert (np.diff(h["best_distance"], axis=0) >= 0).all()
    assert not (run / "history.json").exists()  # no second copy of the history


def test_fronts_are_nondominated_and_hold_the_best(reference):
    run, _ = reference
    h = load_npz(run / "history.npz")
    fronts = json.loads((run / "fronts.json").read_text())
    assert len(fronts) == 2 * 2 * 2
    algs, archs = ["spann", "pde"], ["NNType0", "NNType3"]
    for f in fronts:
        pts = [(p["distance"], p["hidden"]) for p in f["front"]]
        assert pts
        for d1, h1 in pts:  # no point is dominated by another (f1 maximised, f2 minimised)
            assert not any(d2 >= d1 and h2 <= h1 and (d2, h2) != (d1, h1) for d2, h2 in pts)
            assert float(h1).is_integer() and 0 <= h1 <= 15
        a, t, s = algs.index(f["algorithm"]), archs.index(f["architecture"]), f["seed"]
        assert max(d for d, _ in pts) == pytest.approx(float(h["best_distance"][-1, a, t, s]))


def test_best_genomes(reference):
    run, _ = reference
    b = load_npz(run / "best_genomes.npz")
    h = load_npz(run / "history.npz")
    assert b["omega"].shape == (2, 2, 2, 1 + 12 + 15, 15 + 8)
    assert b["rho"].shape == (2, 2, 2, 15) and set(np.unique(b["rho"])) <= {0.0, 1.0}
    np.testing.assert_array_equal(b["distance"], h["best_distance"][-1])


def test_summary_and_ttest_tables(reference):
    run, proc = reference
    h = load_npz(run / "history.npz")
    final = h["best_distance"][-1].astype(np.float64)
    for a, alg in enumerate(["spann", "pde"]):
        for t, arch in enumerate(["NNType0", "NNType3"]):
            x = final[a, t]
            sd = math.sqrt(((x - x.mean()) ** 2).sum())  # ddof 1 with 2 seeds
            assert f"| {alg} | {arch} | {x.mean():.4f} | {sd:.4f} |" in proc.stdout
    ttest = (run / "ttest.md").read_text()
    for alg in ("spann", "pde"):
        assert any(ln.startswith(f"| {alg} | NNType3 |") for ln in ttest.splitlines())
        d = final[0 if alg == "spann" else 1, 0] - final[0 if alg == "spann" else 1, 1]
        tval = d.mean() / math.sqrt((np.sum(d**2) - d.sum() ** 2 / 2) / 2)
        row = next(ln for ln in ttest.splitlines() if ln.startswith(f"| {alg} | NNType3 |"))
        assert f"{abs(tval):.2f}" in row


def test_plots_are_images_of_the_right_size(reference):
    run, _ = reference
    sizes = {"f1": (360, 960), "fronts": (360, 960), "rates": (360, 960), "gait": (640, 960)}
    for name, size in sizes.items():
        img = mpimg.imread(run / "plots" / f"{name}.png")
        assert img.shape[:2] == size, name
        assert img[..., :3].std() > 0.05, f"{name} is blank"


def test_gait_replay_reaches_the_recorded_distance(reference):
    run, _ = reference
    g = load_npz(run / "gait.npz")
    assert (
        g["qpos"].shape[0] == 21 and g["sensors"].shape == (21, 12) and g["ctrl"].shape == (20, 8)
    )
    dist = float(np.hypot(*(g["torso_xy"][-1] - g["torso_xy"][0])))
    b = load_npz(run / "best_genomes.npz")
    assert dist == pytest.approx(float(b["distance"].max()), rel=1e-3, abs=1e-5)
    assert float(g["dt"]) == pytest.approx(0.005 * 4)  # creature timestep x substeps defaults


def NO_GL(env):  # noqa: N802 - a constant's role
    """An environment without a usable OpenGL: GLFW with no display (an unknown MUJOCO_GL is
    refused before anything runs)."""
    e = dict(env, MUJOCO_GL="glfw")
    e.pop("DISPLAY", None)
    return e


def _mp4_frames(path):
    import imageio.v2 as imageio

    reader = imageio.get_reader(path)
    return reader.get_meta_data(), np.stack([f for f in reader])


def test_video_of_the_best_gait(reference):
    run, proc = reference
    video = run / "best_gait.mp4"
    if not video.exists():
        if "offscreen rendering failed" in proc.stderr:
            pytest.skip("no offscreen OpenGL on this machine: " + proc.stderr[-300:])
        pytest.fail(proc.stderr)
    meta, frames = _mp4_frames(video)
    # control dt 0.02 s over 20 steps (0.4 s), run.fps 30: frames at 0, 1/30, ... 12/30 s
    assert frames.shape == (13, 480, 640, 3)
    assert meta["fps"] == pytest.approx(30)
    for f in (frames[0], frames[-1]):  # the blue torso (0.3, 0.45, 0.7) is in view
        bluish = f[..., 2].astype(int) - f[..., 0] > 60
        assert bluish.sum() > 500
    assert np.abs(frames[-1].astype(int) - frames[0]).mean() > 1, "nothing moves"


def test_render_command(reference, env, work):
    run, _ = reference
    out = work / "nnt3.gif"
    proc = ok(evoloco(
        ["render", run, "--arch", "NNType3", "--format", "gif", "--width", 160, "--height", 128,
         "--output", out], env, work,
    ))  # fmt: skip
    if "offscreen rendering failed" in proc.stderr:
        pytest.skip("no offscreen OpenGL")
    import imageio.v2 as imageio

    frames = imageio.mimread(out)
    # a GIF's delays are whole hundredths: 30 fps asked plays at 100/3 fps, 0.4 s -> 14 frames
    assert len(frames) == 14 and np.asarray(frames[0]).shape[:2] == (128, 160)
    named = list(run.glob("gait_*_NNType3_*.npz"))
    assert len(named) == 1 and str(load_npz(named[0])["architecture"]) == "NNType3"
    bad = evoloco(["render", run, "--arch", "NNType2"], env, work, timeout=300)
    assert bad.returncode == 1 and "NNType2" in bad.stderr and "Traceback" not in bad.stderr


def test_render_without_opengl_fails_clearly(reference, env, work):
    run, _ = reference
    before = tree_digest(run)
    proc = evoloco(["render", run], NO_GL(env), work, timeout=300)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "offscreen rendering failed" in proc.stderr and "apt-get install" in proc.stderr
    assert tree_digest(run) == before


def test_report_command_rewrites_plots(reference, env, work):
    run, _ = reference
    copy = work / "report_copy"
    shutil.copytree(run, copy)
    shutil.rmtree(copy / "plots")
    (copy / "ttest.md").unlink()
    proc = ok(evoloco(["report", copy], env, work))
    assert (copy / "ttest.md").read_text() == (run / "ttest.md").read_text()
    for name in ("f1", "fronts", "gait"):
        assert (
            mpimg.imread(copy / "plots" / f"{name}.png").shape
            == mpimg.imread(run / "plots" / f"{name}.png").shape
        )
    assert "| spann | NNType0 |" in proc.stdout


def test_existing_run_name_is_refused(reference, env, work):
    run, _ = reference
    before = tree_digest(run)
    proc = evoloco(["evolve", *TINY, "--name", "ref"], env, work, timeout=300)
    assert proc.returncode == 1 and "already exists" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert tree_digest(run) == before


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


def test_a_study_that_cannot_fit_is_refused(reference, env, work):
    # the reference's shapes (their programs are in the compile cache), 1 MiB to run them in
    small = dict(env, EVOLOCO_MEMORY_LIMIT="1M")
    proc = evoloco(["evolve", *TINY, "--name", "toobig"], small, work)
    assert proc.returncode == 1, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("evoloco: error:")]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "needs" in errors[0] and "1.0 MiB is allowed by EVOLOCO_MEMORY_LIMIT" in errors[0]
    assert "run.max_batch" in errors[0] and "fewer seeds" in errors[0]
    assert not (work / "runs" / "toobig").exists()


def test_report_replays_the_best_genomes(reference):
    run, _ = reference
    rows = json.loads((run / "replayed.json").read_text())
    b, g = load_npz(run / "best_genomes.npz"), load_npz(run / "gait.npz")
    algs, archs, seeds = ["spann", "pde"], ["NNType0", "NNType3"], [0, 1]
    assert len(rows) == 8
    for r in rows:
        a, t, s = algs.index(r["algorithm"]), archs.index(r["architecture"]), seeds.index(r["seed"])
        assert r["recorded"] == float(b["distance"][a, t, s])
        assert r["replayed"] == pytest.approx(r["recorded"], rel=0.05, abs=1e-4)
        if (r["algorithm"], r["architecture"], r["seed"]) == (
            str(g["algorithm"]), str(g["architecture"]), int(g["seed"])
        ):  # fmt: skip
            # the gait is the same replay: the same program, the same numbers
            assert r["replayed"] == float(np.hypot(*(g["torso_xy"][-1] - g["torso_xy"][0])))
    assert "replayed mean" in (run / "summary.md").read_text()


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


# ----------------------------------------------------------------------------- extend, look at


def read_metrics(run):
    """metrics.jsonl line by line (pandas.read_json(path, lines=True) too, where installed)."""
    path = run / "metrics.jsonl"
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    try:
        import pandas
    except ImportError:
        return lines
    table = pandas.read_json(path, lines=True)
    assert list(table["generation"]) == [r["generation"] for r in lines]
    return lines


def without_seconds(lines):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in lines]


def test_live_metrics_one_line_per_chunk(reference):
    run, _ = reference
    lines = read_metrics(run)
    h = load_npz(run / "history.npz")
    assert [r["generation"] for r in lines] == [2, 4, 6, 8]  # run.chunk = 2
    assert all(0 < a["seconds"] <= b["seconds"] for a, b in zip(lines, lines[1:], strict=False))
    for r in lines:
        g = r["generation"] - 1  # its row in history.npz; the chunk is rows g - 1 and g
        for a, alg in enumerate(["spann", "pde"]):
            for t, arch in enumerate(["NNType0", "NNType3"]):
                group = f"{alg}/{arch}"
                assert r[f"best_f1/{group}"] == float(h["best_distance"][g, a, t].max())
                sizes = [np.count_nonzero(~np.isnan(f)) for f in h["front_distance"][g, a, t]]
                assert r[f"front_size/{group}"] == np.mean(sizes)
                assert r[f"mean_delta/{group}"] == pytest.approx(h["mean_delta"][g, a, t].mean())
                assert r[f"mean_eta/{group}"] == pytest.approx(h["mean_eta"][g, a, t].mean())
                assert r[f"failed/{group}"] == int(h["failed"][g - 1 : g + 1, a, t].sum())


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


# ----------------------------------------------------------------------------- other commands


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


def test_config_command(env, work):
    proc = ok(evoloco(["config", "thesis"], env, work, timeout=300))
    c = yaml.safe_load(proc.stdout)
    assert c["evolution"] == {
        "population": 30, "generations": 1000, "steps": 500, "num_hidden": 15, **ONE_EVALUATION
    }  # fmt: skip
    assert len(c["study"]["seeds"]) == 10


def test_bench_dispatches_to_scripts(env, tmp_path):
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "hello.py").write_text(
        "import sys\nprint('hello', sys.argv[1:])\nsys.exit(3)\n"
    )
    proc = evoloco(["bench", "hello", "--size", "7"], env, tmp_path, timeout=120)
    assert proc.returncode == 3 and "hello ['--size', '7']" in proc.stdout
    listing = ok(evoloco(["bench"], env, tmp_path, timeout=120))
    assert "hello" in listing.stdout
    bad = evoloco(["bench", "nope"], env, tmp_path, timeout=120)
    assert bad.returncode == 2 and "nope" in bad.stderr and "hello" in bad.stderr
