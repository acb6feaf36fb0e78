"""Tables, plots and video files from saved results (evoloco.report, evoloco.render), on
synthetic run directories: no evolution needed, so every expected number is known here."""

import math
import re

import matplotlib.image as mpimg
import numpy as np
import pytest

from evoloco import config as cfg
from evoloco import render, report, rundir

# imageio starts ffmpeg with fork+exec, which JAX (imported here) warns about needlessly
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
ALGS = ("spann", "pde")
ARCHS = ("NNType0", "NNType1", "NNType3")
SEEDS = (0, 1, 2, 3, 4)
G, N = 6, 8


def _history(rng):
    A, T, S = len(ALGS), len(ARCHS), len(SEEDS)
    best = np.cumsum(rng.uniform(0, 0.01, (G, A, T, S)), axis=0).astype(np.float32)
    front_d = np.full((G, A, T, S, N), np.nan, np.float32)
    front_h = np.full((G, A, T, S, N), np.nan, np.float32)
    for k in range(3):  # a 3-point front per experiment, its best point = best_distance
        front_d[..., k] = best * (1 - 0.2 * k)
        front_h[..., k] = 6 - 2 * k
    return {
        "generation": np.arange(1, G + 1, dtype=np.int32),
        "best_distance": best,
        "front_distance": front_d,
        "front_hidden": front_h,
        "mean_delta": rng.uniform(0, 1, (G, A, T, S)).astype(np.float32),
        "mean_eta": rng.uniform(0, 1, (G, A, T, S)).astype(np.float32),
        "num_survivors": np.full((G, A, T, S), 3, np.int32),
        "failed": rng.integers(0, 2, (G, A, T, S)).astype(np.int32),
        **_rate_shares(),
    }


def _rate_shares():
    """spann NNType1 seed 2: delta collapses at generation 4; eta never does anywhere."""
    shape = (G, len(ALGS), len(ARCHS), len(SEEDS))
    low_delta = np.zeros(shape, np.float32)
    low_delta[3:, 0, 1, 2] = 1.0
    low_eta = np.full(shape, 0.5, np.float32)
    return {
        "bound_delta": low_delta,
        "low_delta": low_delta,
        "bound_eta": low_eta,
        "low_eta": low_eta,
    }


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("run")
    config = cfg.load_config(
        "quick",
        [
            f"study.algorithms=[{','.join(ALGS)}]",
            f"study.architectures=[{','.join(ARCHS)}]",
            f"study.seeds=[{','.join(map(str, SEEDS))}]",
            f"evolution.generations={G}",
            f"evolution.population={N}",
        ],
    )
    (path / "config.yaml").write_text(cfg.to_yaml(config))
    hist = _history(np.random.default_rng(0))
    np.savez(
        path / "history.npz",
        **hist,
        axis_algorithms=np.array(ALGS),
        axis_architectures=np.array(ARCHS),
        axis_seeds=np.array(SEEDS),
    )
    report.write_report(path, replay=False)
    return path, hist


def test_summary_table_numbers(run_dir):
    path, hist = run_dir
    text = (path / "summary.md").read_text()
    final = hist["best_distance"][-1].astype(np.float64)
    for a, alg in enumerate(ALGS):
        for t, arch in enumerate(ARCHS):
            x = final[a, t]
            mean = x.sum() / len(x)
            sd = math.sqrt(((x - mean) ** 2).sum() / (len(x) - 1))
            failed = int(hist["failed"][:, a, t].sum())
            row = f"| {alg} | {arch} | {mean:.4f} | {sd:.4f} | {x.max():.4f} | {failed} |"
            assert row in text, (row, text)


def test_ttest_table_matches_equation_3_3(run_dir):
    path, hist = run_dir
    text = (path / "ttest.md").read_text()
    final = hist["best_distance"][-1].astype(np.float64)
    for a, alg in enumerate(ALGS):
        for t, arch in enumerate(ARCHS[1:], start=1):
            d = final[a, 0] - final[a, t]  # D = X1 - X2, X1 = NNType0
            n = len(d)
            tval = d.mean() / math.sqrt((np.sum(d**2) - d.sum() ** 2 / n) / (n * (n - 1)))
            shown = f"({abs(tval):.2f})" if tval > 0 else f"{abs(tval):.2f}"
            rows = [ln for ln in text.splitlines() if ln.startswith(f"| {alg} | {arch} |")]
            assert len(rows) == 1 and shown in rows[0], (shown, rows)


def _image(path):
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    return img


def _has_colour(img, hex_colour, tol=0.08):
    rgb = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    return bool((np.abs(img[..., :3] - rgb).max(axis=-1) < tol).any())


def test_rates_table_gives_the_collapse(run_dir, tmp_path):
    path, hist = run_dir
    rows = (path / "tables" / "rates.csv").read_text().splitlines()
    assert rows[0] == "algorithm,architecture,seed,delta_collapsed_at,eta_collapsed_at"
    assert "spann,NNType1,2,4,0" in rows and "spann,NNType1,1,0,0" in rows  # 0: never
    assert len(rows) == 1 + len(ALGS) * len(ARCHS) * len(SEEDS)
    assert "### Self-adapted rates" in (path / "comparisons.md").read_text()
    # a run directory from before the shares were recorded still reports, without that table
    old = {k: v for k, v in hist.items() if not k.startswith(("bound_", "low_"))}
    (tmp_path / "config.yaml").write_text((path / "config.yaml").read_text())
    np.savez(tmp_path / "history.npz", **old, axis_algorithms=np.array(ALGS),
             axis_architectures=np.array(ARCHS), axis_seeds=np.array(SEEDS))  # fmt: skip
    report.write_report(tmp_path, replay=False, plots=False)
    assert "Self-adapted rates" not in (tmp_path / "comparisons.md").read_text()
    assert (tmp_path / "summary.md").is_file() and not (tmp_path / "tables" / "rates.csv").exists()


def test_plots_are_real_images_of_the_documented_size(run_dir):
    path, _ = run_dir
    # 100 dpi; 4.8 x 3.6 in per algorithm panel
    for name in ("f1", "fronts", "rates"):
        img = _image(path / "plots" / f"{name}.png")
        assert img.shape[:2] == (360, 480 * len(ALGS))
        assert img[..., :3].std() > 0.05
        # one line per architecture in tab10's first colours
        for colour in ("#1f77b4", "#ff7f0e", "#2ca02c"):
            assert _has_colour(img, colour), (name, colour)
    assert report.figure_pixels("f1", len(ALGS)) == (360, 960)


def test_gait_plot(tmp_path):
    T = 100
    t = np.arange(T + 1) * 0.02
    sensors = np.zeros((T + 1, 12), np.float32)
    sensors[:, :8] = 0.7 + 0.6 * np.sin(2 * np.pi * t[:, None] + np.arange(8))
    sensors[:, 8:] = (np.sin(2 * np.pi * t[:, None] + np.arange(4)) > 0).astype(np.float32)
    gait = {
        "sensors": sensors,
        "torso_xy": np.stack([t * 0.1, 0 * t], -1),
        "dt": np.float64(0.02),
        "algorithm": np.array("spann"),
        "architecture": np.array("NNType2"),
        "seed": np.int64(3),
    }
    img = _image(report.plot_gait(gait, tmp_path / "gait.png"))
    assert img.shape[:2] == (640, 960)
    assert _has_colour(img, "#1f77b4") and _has_colour(img, "#d62728")  # back left, front right
    fig = report.gait_figure(gait)
    angles, contacts = fig.axes
    legend = angles.get_legend()
    assert [x.get_text() for x in legend.get_texts()] == [
        "UBL upper back left (hip)", "UFL upper front left (hip)",
        "UBR upper back right (hip)", "UFR upper front right (hip)",
        "LBL lower back left (knee)", "LFL lower front left (knee)",
        "LBR lower back right (knee)", "LFR lower front right (knee)",
    ]  # fmt: skip
    assert [x.get_text() for x in contacts.get_yticklabels()] == [
        "back left foot (LBL)", "front left foot (LFL)",
        "back right foot (LBR)", "front right foot (LFR)",
    ]  # fmt: skip
    # the legend sits beside the curves' axes, not over them
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box, area = legend.get_window_extent(renderer), angles.get_window_extent(renderer)
    assert box.x0 >= area.x1 and not box.overlaps(area)
    # every angle trace is the sensor column of the joint its label names
    for line, j in zip(angles.get_lines(), range(8), strict=True):
        np.testing.assert_array_equal(line.get_ydata(), sensors[:, j])


def _dominated_brute_force(f1, f2):
    """For each point (f1 maximised, f2 minimised), is some other point at least as good in
    both and better in one?"""
    return np.array([
        any(f1[j] >= f1[i] and f2[j] <= f2[i] and (f1[j] > f1[i] or f2[j] < f2[i])
            for j in range(len(f1)))
        for i in range(len(f1))
    ])  # fmt: skip


@pytest.mark.parametrize("seed", range(4))
def test_front_drawn_is_exactly_the_nondominated_set(seed):
    rng = np.random.default_rng(seed)
    f2 = rng.integers(0, 8, 60).astype(np.float32)  # ties in f2, as hidden units give
    f1 = rng.choice(rng.uniform(0, 0.05, 20), 60).astype(np.float32)  # ties and duplicates
    f1[:5] = np.nan  # off a seed's front (NaN padding): never drawn
    front, dominated = report.front_split(f1, f2)
    real = ~np.isnan(f1)
    points = np.stack([f2[real], f1[real]], axis=1)
    off = _dominated_brute_force(f1[real], f2[real])
    assert 0 < (~off).sum() < len(points)
    assert [tuple(p) for p in front] == sorted(tuple(p) for p in points[~off])  # by f2, then f1
    assert sorted(tuple(p) for p in dominated) == sorted(tuple(p) for p in points[off])
    assert (np.diff(front[:, 1]) >= 0).all()  # along a front, f1 grows with f2


def test_final_fronts(run_dir):
    _, hist = run_dir
    axes = {"algorithms": np.array(ALGS), "architectures": np.array(ARCHS), "seeds": SEEDS}
    fronts = rundir.final_fronts(hist, axes)
    assert len(fronts) == len(ALGS) * len(ARCHS) * len(SEEDS)
    f = fronts[len(SEEDS) + 2]  # spann, NNType1, seed 2
    assert (f["algorithm"], f["architecture"], f["seed"]) == ("spann", "NNType1", 2)
    assert [p["hidden"] for p in f["front"]] == [2.0, 4.0, 6.0]
    assert f["front"][-1]["distance"] == pytest.approx(float(hist["best_distance"][-1, 0, 1, 2]))


def test_select_experiment(run_dir):
    path, hist = run_dir
    res = rundir.load_results(path)
    final = hist["best_distance"][-1]
    assert report.best_experiment(res) == np.unravel_index(np.argmax(final), final.shape)
    a, t, s = report.select_experiment(res, architecture="NNType3")
    assert t == 2 and final[a, t, s] == final[:, 2].max()
    assert report.select_experiment(res, "pde", "NNType1", 4) == (1, 1, 4)
    with pytest.raises(report.ReportError, match="NNType2.*NNType0, NNType1, NNType3"):
        report.select_experiment(res, architecture="NNType2")


def test_report_of_an_unfinished_run(tmp_path):
    (tmp_path / "config.yaml").write_text(cfg.to_yaml(cfg.load_config("quick")))
    (tmp_path / "checkpoint.npz").write_bytes(b"")
    with pytest.raises(rundir.RunDirError, match="--resume"):
        rundir.load_results(tmp_path)


@pytest.mark.parametrize(
    ("states", "dt", "fps"),
    [(21, 0.02, 30), (501, 0.02, 30), (11, 0.1, 30), (101, 0.01, 25), (2, 0.5, 7)],
)
def test_frames_play_at_the_rate_asked_in_real_time(states, dt, fps):
    # frame i shows the control step nearest to time i / fps, over the whole gait (issue 41:
    # the video played at 25 fps where 30 were asked)
    times = np.arange(states) * dt
    want = [int(np.argmin(np.abs(times - i / fps))) for i in range(int(times[-1] * fps + 1e-9) + 1)]
    np.testing.assert_array_equal(render.frame_steps(states, dt, fps), want)
    assert render.playback_fps(".mp4", 30) == 30 and render.playback_fps(".gif", 30) == 100 / 3


def _frames(T=12, H=96, W=128):
    frames = np.zeros((T, H, W, 3), np.uint8)
    for i in range(T):
        frames[i, 20:60, 8 * i : 8 * i + 30] = (230, 40, 40)  # a red box moving right
    return frames


def test_mp4_video_frames_and_size(tmp_path):
    import imageio.v2 as imageio

    frames = _frames()
    path = render.write_video(frames, tmp_path / "v.mp4", fps=25)
    assert path.suffix == ".mp4"
    reader = imageio.get_reader(path)
    assert reader.get_meta_data()["fps"] == pytest.approx(25)
    back = np.stack([f for f in reader])  # list(reader) asks for len(): inf
    assert back.shape == frames.shape
    # lossy, but the red box is where it was drawn
    for i in (0, len(frames) - 1):
        red = (back[i, ..., 0] > 150) & (back[i, ..., 1] < 100)
        cols = np.nonzero(red.any(axis=0))[0]
        assert abs(cols.min() - 8 * i) <= 3 and abs(cols.max() - (8 * i + 29)) <= 3


def test_gif_video(tmp_path):
    import imageio.v2 as imageio

    frames = _frames()
    path = render.write_video(frames, tmp_path / "v.gif", fps=20)
    back = np.stack([np.asarray(f)[..., :3] for f in imageio.mimread(path)])
    assert back.shape == frames.shape
    assert np.abs(back.astype(int) - frames).max() <= 16


def test_summary_mentions_settings(run_dir):
    path, _ = run_dir
    text = report.summary_text(path)
    assert re.search(rf"over {len(SEEDS)} seed\(s\); population {N}, {G} generations", text)


def test_replay_sentence_states_both_values(run_dir):
    path, hist = run_dir
    res = rundir.load_results(path)
    recorded = hist["best_distance"][-1].astype(np.float64)
    same = report.summary_markdown(res, recorded.copy())
    assert "every best genome reaches its recorded f1" in same
    replayed = recorded.copy()
    replayed[1, 2, 3] *= 0.95  # pde, NNType3, seed 3 goes 5% less far when replayed alone
    text = report.summary_markdown(res, replayed)
    assert "1 of 30 best genomes differ" in text and "pde NNType3 seed 3" in text
    assert f"recorded {recorded[1, 2, 3]:.5f} m, replayed {replayed[1, 2, 3]:.5f} m" in text
    row = next(ln for ln in text.splitlines() if ln.startswith("| pde | NNType3 |"))
    assert row.endswith(f" {replayed[1, 2].mean():.4f} | {replayed[1, 2].max():.4f} |")


def test_atomic_write_leaves_the_old_file_on_error(tmp_path):
    path = tmp_path / "x.txt"
    rundir.write_text(path, "old")

    def fail(f):
        f.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        rundir.atomic_write(path, fail)
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]
