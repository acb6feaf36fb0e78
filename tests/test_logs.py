"""evoloco.logs: the evoloco logger and the command line's lines, per-generation metrics against
NumPy loops over the saved history, and TensorBoard event files read back by TensorBoard's own
reader while and after a run (with a stop, a resume and a callback that fails), and the command
line's --tensorboard."""

import logging
import math
import sys

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import evoloco
from evoloco import cli, commands, logs, rundir

TINY = [
    "evolution.population=8",
    "evolution.steps=10",
    "evolution.generations=3",
    "study.seeds=[0,1]",
    "study.architectures=[NNType3]",
    "study.algorithms=[spann]",
    "physics.impl=c",
    "run.chunk=1",
    "run.checkpoint_every=0",
    "run.video=false",
    "run.progress=false",
]


def test_the_command_lines_format_once_on_the_current_stderr(capsys):
    try:
        logs.to_stderr()
        logs.to_stderr()  # installed once: one line per message
        logs.log("compiling 1 generation")
        logs.warn("warning: a patch")
        logging.getLogger("evoloco.runner").info("a child logger's line")
        assert capsys.readouterr().err == (
            "evoloco: compiling 1 generation\nevoloco: warning: a patch\n"
            "evoloco: a child logger's line\n"
        )
    finally:
        logger = logging.getLogger("evoloco")
        logger.handlers = [h for h in logger.handlers if not isinstance(h, logs._Stderr)]
        logger.propagate, logger.level = True, logging.NOTSET


def test_a_library_user_sees_the_lines_through_logging(caplog):
    with caplog.at_level(logging.INFO, logger="evoloco"):
        logs.log("evaluating generation 0")
    assert [(r.name, r.levelname, r.getMessage()) for r in caplog.records] == [
        ("evoloco", "INFO", "evaluating generation 0")
    ]


def _reference_metrics(
    hist: dict, g: int, a: int, t: int, alg: str = "spann", arch: str = "NNType3"
) -> dict[str, float]:
    """One generation's metrics of one algorithm/architecture by loops over the seeds."""
    f1, f2, hv, delta, eta, size = [], [], [], [], [], []
    for s in range(hist["best_distance"].shape[3]):
        front_d, front_h = hist["front_distance"][g, a, t, s], hist["front_hidden"][g, a, t, s]
        members = [i for i in range(len(front_d)) if not math.isnan(front_d[i])]
        top = max(members, key=lambda i: (front_d[i], -i))
        f1.append(float(hist["best_distance"][g, a, t, s]))
        f2.append(float(front_h[top]))
        hv.append(float(hist["hypervolume"][g, a, t, s]))
        delta.append(float(hist["mean_delta"][g, a, t, s]))
        eta.append(float(hist["mean_eta"][g, a, t, s]))
        size.append(len(members))
    out = {"f1": f1, "f2": f2, "hypervolume": hv, "delta": delta, "eta": eta, "front_size": size}
    out = {k: sum(v) / len(v) for k, v in out.items()}
    out["failed"] = float(sum(int(x) for x in hist["failed"][g, a, t]))
    return {f"{k}/{alg}/{arch}": v for k, v in out.items()}


def test_generation_metrics_are_the_seed_means():
    rng = np.random.default_rng(0)
    n, shape = 3, (3, 2, 2, 4)  # G, A, T, S
    front = rng.uniform(0, 1, (*shape, 6)).astype(np.float32)
    front[rng.uniform(size=front.shape) < 0.5] = np.nan
    front[..., 0] = rng.uniform(0, 1, shape)  # every front has a member
    chunk = {
        "generation": np.arange(1, n + 1),
        "best_distance": np.nanmax(front, axis=-1),
        "front_distance": front,
        "front_hidden": np.where(np.isnan(front), np.nan, rng.integers(0, 16, front.shape)),
        "hypervolume": rng.uniform(0, 5, shape).astype(np.float32),
        "mean_delta": rng.uniform(0, 1, shape).astype(np.float32),
        "mean_eta": rng.uniform(0, 1, shape).astype(np.float32),
        "failed": rng.integers(0, 3, shape).astype(np.int32),
    }
    chunk["mean_delta"][:, 1] = np.nan  # an algorithm without rates (evosax): left out
    algorithms, architectures = ["spann", "evosax.snes"], ["NNType0", "NNType3"]
    rows = logs.generation_metrics(chunk, algorithms, architectures)
    assert len(rows) == n
    for g, row in enumerate(rows):
        want = {}
        for a in range(2):
            for t in range(2):
                want.update(_reference_metrics(chunk, g, a, t, algorithms[a], architectures[t]))
        want = {k: v for k, v in want.items() if not math.isnan(v)}
        assert set(row) == set(want) and "delta/evosax.snes/NNType0" not in row
        for k, v in want.items():
            assert row[k] == pytest.approx(v, rel=1e-6), k


def _scalars(log_dir) -> dict[str, list[tuple[int, float]]]:
    """{tag: [(step, value)]} as TensorBoard reads the event files of log_dir."""
    events = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    events.Reload()
    return {
        tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
    }


@pytest.fixture(scope="module")
def tensorboard_run(tmp_path_factory):
    """A tiny run stopped after 2 generations (run.stop_after), then resumed to 3, with
    TensorBoard on: (run dir, what the callbacks saw, the scalars read at generation 1)."""
    out = tmp_path_factory.mktemp("runs")
    config = evoloco.load_config("quick", [*TINY, f"run.out_dir={out}", "run.stop_after=2"])
    seen, early = [], {}

    def watch(progress: logs.Progress) -> None:
        seen.append(progress)
        if progress.generation == 1 and not early:  # TensorBoard's callback came first
            early.update(_scalars(progress.run_dir / logs.TENSORBOARD_DIR))

    stopped = evoloco.run(config, callbacks=[watch], tensorboard=True)
    assert stopped.partial and len(stopped.history["generation"]) == 2
    resumed_config = rundir.load_run_config(stopped.run_dir, ["run.stop_after=null"])
    done = evoloco.run(
        resumed_config, stopped.run_dir, resume=True, callbacks=[watch], tensorboard=True
    )
    return done, seen, early


@pytest.mark.slow  # runs studies
def test_callbacks_get_every_generation_in_order(tensorboard_run):
    done, seen, _ = tensorboard_run
    assert [p.generation for p in seen] == [1, 2, 3]
    assert all(p.run_dir == done.run_dir for p in seen)
    assert [p.seconds for p in seen] == sorted(p.seconds for p in seen)
    for p in seen:
        assert p.metrics == pytest.approx(_reference_metrics(done.history, p.generation - 1, 0, 0))


@pytest.mark.slow  # runs studies
def test_tensorboard_reads_the_events_as_the_run_goes_and_after(tensorboard_run):
    done, _, early = tensorboard_run
    hist = done.history
    assert early and {steps[-1][0] for steps in early.values()} == {1}  # while it ran
    scalars = _scalars(done.run_dir / logs.TENSORBOARD_DIR)
    tags = {f"{k}/spann/NNType3" for k in ("f1", "f2", "hypervolume", "delta", "eta")}
    assert tags <= set(scalars) and "seconds" in scalars
    for tag, points in scalars.items():
        if tag == "seconds":
            continue
        assert [step for step, _ in points] == [1, 2, 3], tag  # the resume's events, once each
        for step, value in points:
            want = _reference_metrics(hist, step - 1, 0, 0)[tag]
            assert value == pytest.approx(want, rel=1e-6), (tag, step)
    assert hist["best_distance"][-1].max() > 0


@pytest.mark.slow  # runs studies
def test_a_callback_that_fails_stops_the_run_with_a_checkpoint(tmp_path):
    config = evoloco.load_config("quick", [*TINY, f"run.out_dir={tmp_path}", "run.name=fails"])

    def fail(progress: logs.Progress) -> None:
        if progress.generation == 2:
            raise RuntimeError("the callback's own error")

    with pytest.raises(RuntimeError, match="the callback's own error"):
        evoloco.run(config, callbacks=[fail])
    run_dir = tmp_path / "fails"
    assert rundir.checkpoint_generation(run_dir / rundir.CHECKPOINT) == 2
    assert not rundir.is_finished(run_dir)
    partial = evoloco.load_results(run_dir)
    assert partial.partial and list(partial.history["generation"]) == [1, 2]


def test_tensorboard_without_tensorboardx_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    with pytest.raises(ModuleNotFoundError, match=r"pip install .*evoloco\[tensorboard\]"):
        logs.TensorBoard()


def _command(argv: list[str]) -> int:
    """`evoloco ARGV` in this process (its exit code): evoloco.cli's parser, commands.run."""
    return commands.run(cli._build_parser().parse_args(argv))


def test_the_command_line_writes_the_events_and_a_resume_takes_the_flag(tmp_path):
    """`evoloco evolve --tensorboard` stopped after generation 1 (run.stop_after), then `evoloco
    study --resume RUN_DIR --tensorboard DIR`: generation 1's events in RUN_DIR/tensorboard,
    generation 2's in DIR, each the metrics of the history by loops over the seeds."""
    sets = [*TINY, "evolution.generations=2", "run.stop_after=1"]
    flags = [x for s in sets for x in ("--set", s)] + ["--out-dir", str(tmp_path), "--name", "tb"]
    assert _command(["evolve", *flags, "--no-plots", "--tensorboard"]) == 0
    run_dir, elsewhere = tmp_path / "tb", tmp_path / "board"
    assert rundir.checkpoint_generation(run_dir / rundir.CHECKPOINT) == 1
    resume = ["study", "--resume", str(run_dir), "--set", "run.stop_after=null"]
    assert _command([*resume, "--tensorboard", str(elsewhere)]) == 0
    hist = rundir.load_results(run_dir).history
    tags = {f"{k}/spann/NNType3" for k in ("f1", "f2", "hypervolume", "delta", "eta")}
    for log_dir, steps in ((run_dir / logs.TENSORBOARD_DIR, [1]), (elsewhere, [2])):
        scalars = _scalars(log_dir)
        assert tags <= set(scalars) and "seconds" in scalars
        for tag, points in scalars.items():
            assert [step for step, _ in points] == steps, (log_dir, tag)
            if tag != "seconds":
                want = _reference_metrics(hist, steps[0] - 1, 0, 0)[tag]
                assert points[0][1] == pytest.approx(want, rel=1e-6), (tag, steps)


def test_the_command_lines_tensorboard_is_refused_in_one_line_before_a_run(
    tmp_path, monkeypatch, capsys
):
    """Without tensorboardX, and for a sweep: a usage error (exit 2), no run directory made."""
    out = ["--out-dir", str(tmp_path), "--tensorboard"]
    assert _command(["study", "configs/sweep_large.yaml", *out]) == 2
    assert "--tensorboard: not for a sweep" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    assert _command(["study", "quick", "--set", "physics.impl=c", *out]) == 2
    err = capsys.readouterr().err
    assert "--tensorboard: TensorBoard event files need tensorboardX" in err
    assert "pip install" in err and len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())
