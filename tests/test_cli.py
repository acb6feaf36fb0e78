"""The `evoloco` command as a user calls it, its basics: subprocesses on tiny settings. Help, bad
input refused in one message, the files of one run (the reference run of tests/cli_helpers.py),
render, report, config and bench; runs stopped, resumed and extended, and studies and sweeps, are
tests/test_cli_runs.py's.
"""

import importlib.metadata
import json
import math
import shutil
import sys

import matplotlib.image as mpimg
import numpy as np
import pytest
import yaml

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


# ----------------------------------------------------------------------------- look at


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


# ----------------------------------------------------------------------------- other commands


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
