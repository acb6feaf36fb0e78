"""Issue 37, items 3 and 4: sweep points side by side in one compiled program, each bit for bit
the point run alone (on the CPU's C physics, where batch position changes no bits), and one
compiled program of n generations for any shorter chunk (masked generations)."""

import logging

import jax
import numpy as np
import pytest

from evoloco import config as cfg
from evoloco import programs, rundir, runner, study

GENERATIONS = 3
TINY = [
    "evolution.population=8",
    "evolution.steps=12",
    "study.seeds=[0,1]",
    "study.architectures=[NNType0,NNType3]",
    "study.algorithms=[spann,pde]",
    "physics.impl=c",
]
# two runtime values of each algorithm: one program, results that must differ
POINTS = (
    ["algorithms.spann.min_survivors=3", "algorithms.pde.crossover_rate=0.2"],
    ["algorithms.spann.min_survivors=5", "algorithms.pde.crossover_rate=0.9"],
)


# the level a run on the C physics compiles its programs at (programs.cpu_options): compiles in
# half the time of XLA's default; every comparison below is between programs of this one level
BRIEF = {programs.LEVEL: programs.BRIEF_LEVEL}


def init(s, *params):
    """s.init(*params), compiled at BRIEF."""
    return s.init.lower(*params).compile(BRIEF)(*params)


def advance(s, state, n, *rest):
    """s.advance(state, n, *rest), compiled at BRIEF."""
    return s.advance.lower(state, n, *rest).compile(BRIEF)(state, *rest)


def leaves_equal(a, b) -> bool:
    return all(
        np.asarray(x).dtype == np.asarray(y).dtype
        and np.asarray(x).shape == np.asarray(y).shape
        and np.asarray(x).tobytes() == np.asarray(y).tobytes()
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def history(h) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in jax.device_get(h._asdict()).items()}


@pytest.fixture(scope="module")
def points():
    configs = [cfg.load_config("quick", TINY + extra) for extra in POINTS]
    alone = []
    for config in configs:  # today's program: params compiled in as constants
        s = study.make_study(config)
        state, h = advance(s, init(s), GENERATIONS)
        alone.append((jax.device_get(state), history(h)))
    return configs, alone


def test_runtime_options_and_shape_key():
    config = cfg.load_config("quick", TINY)
    runtime = study.runtime_options(config)
    assert "min_survivors" in runtime["spann"] and "crossover_rate" in runtime["pde"]
    keys = {study.shape_key(cfg.load_config("quick", TINY + extra)) for extra in POINTS}
    assert len(keys) == 1  # only runtime values differ
    other = [
        ["evolution.population=10"],
        ["algorithms.spann.mutation=unit"],  # structure, not a value
        ["algorithms.spann.repair=clip"],
        ["run.max_batch=16"],
    ]
    for extra in other:
        assert study.shape_key(cfg.load_config("quick", TINY + extra)) not in keys, extra
    named = cfg.load_config("quick", TINY + ["run.name=elsewhere"])
    assert study.shape_key(named) in keys  # where a run is written is not its shape


def test_points_side_by_side_are_each_the_point_alone(points):
    configs, alone = points
    s = study.make_study(configs[0], points=len(configs))
    params = s.params_of(configs)
    state, h = advance(s, init(s, params), GENERATIONS, params)
    state, h = jax.device_get(state), history(h)
    assert h["best_distance"].shape == (GENERATIONS, 2, len(configs), 2, 2)
    for p, (want_state, want_history) in enumerate(alone):
        assert leaves_equal(study.point_state(state, p, len(configs)), want_state), p
        got = study.point_history(h, p, len(configs))
        assert got.keys() == want_history.keys()
        for k, v in want_history.items():
            np.testing.assert_array_equal(got[k], v, err_msg=k)
    # the values reached the program: the two points differ
    assert not leaves_equal(alone[0][0].alg, alone[1][0].alg)
    # and a point state joins back into the program's state
    rejoined = study.join_points([study.point_state(state, p, 2) for p in range(2)])
    assert leaves_equal(rejoined, state)


def test_params_of_refuses_another_shape(points):
    configs, _ = points
    s = study.make_study(configs[0], points=2)
    other = cfg.load_config("quick", TINY + ["algorithms.spann.repair=clip"])
    with pytest.raises(ValueError, match="other shapes"):
        s.params_of([configs[0], other])
    with pytest.raises(ValueError, match="1 configs for a study of 2 points"):
        s.params_of(configs[:1])


def test_a_masked_chunk_is_the_shorter_chunk(points):
    configs, alone = points
    s = study.make_study(configs[1])
    params = s.params_of(configs[1:])
    lowered = s.advance.lower(init(s, params), GENERATIONS + 2, params, np.int32(0))
    program = lowered.compile(BRIEF)  # one program: n generations, any number of them active
    start = init(s, params)
    state, h = program(start, params, np.int32(GENERATIONS))
    want_state, want_history = alone[1]
    assert leaves_equal(jax.device_get(state), want_state)
    h = history(h)
    for k, v in want_history.items():
        np.testing.assert_array_equal(h[k][:GENERATIONS], v, err_msg=k)
        assert not np.any(h[k][GENERATIONS:]), k  # the masked rows are zeros
    again, _ = program(state, params, np.int32(0))  # nothing active: nothing changes
    assert leaves_equal(jax.device_get(again), want_state)


# ------------------------------------------------------------------ the runner: run directories

RUN = ["evolution.generations=3", "run.chunk=2", "run.checkpoint_every=0", "run.video=false"]
SWEEP = ["sweep.algorithms.spann.min_survivors=[3,5]", "sweep.algorithms.pde.crossover_rate=[0.2]"]


def made_sweep(parent):
    """A sweep of two points of one shape, its run directories made as `evoloco study` does."""
    points = cfg.load_sweep("quick", TINY + RUN + SWEEP)
    points = [
        (label, cfg.replace(c, run={"out_dir": str(parent), "name": label})) for label, c in points
    ]
    rundir.create_sweep(parent, points, runner.versions())
    return [runner.Point(c, parent / label) for label, c in points]


def results(run_dir):
    return {
        name: dict(np.load(run_dir / name))
        for name in ("history.npz", "best_genomes.npz", "checkpoint.npz")
    }


def test_a_sweep_runs_as_one_program_and_each_point_is_the_point_alone(tmp_path, caplog):
    points = made_sweep(tmp_path / "sweep")
    groups = runner.sweep_groups(points)
    assert [len(g) for g in groups] == [2]
    with caplog.at_level(logging.INFO, logger="evoloco"):
        runner.run_group(groups[0], runner.StopRequest())
    said = [r.getMessage() for r in caplog.records]
    assert "2 sweep points of one shape side by side in one program" in said
    # plan [2, 1]: one program of 2 generations serves the last one (masked)
    assert [m for m in said if m.startswith("compiling 1 generation")] == []
    assert any(m.startswith("compiling 2 generations") and "masked" in m for m in said)
    assert runner.sweep_groups(points) == []  # all finished
    caplog.clear()
    alone = []
    for point in points:  # each point alone, in a run directory of its own
        with caplog.at_level(logging.INFO, logger="evoloco"):
            alone.append(runner.run(point.config, tmp_path / f"alone-{point.run_dir.name}"))
    said = [r.getMessage() for r in caplog.records]
    # the second point alone has the first's shape: its programs are reused, not compiled
    assert sum(m.startswith("compiling 2 generations") for m in said) == 1
    assert sum(m.startswith("reusing 2 generations") for m in said) == 1
    for point, own in zip(points, alone, strict=True):
        got, want = results(point.run_dir), results(own)
        for name, fields in want.items():
            for field, value in fields.items():
                if field == "config_hash":
                    continue
                assert got[name][field].tobytes() == value.tobytes(), (name, field)
        metrics = [m["generation"] for m in rundir.read_metrics(point.run_dir)]
        assert metrics == [2, 3]
    first, second = (results(p.run_dir)["history.npz"] for p in points)
    assert first["best_distance"].tobytes() != second["best_distance"].tobytes()


def test_sweep_points_of_other_shapes_or_generations_run_apart(tmp_path):
    points = made_sweep(tmp_path / "sweep")
    other = cfg.load_config("quick", TINY + RUN + ["algorithms.spann.repair=clip"])
    lone = runner.Point(other, tmp_path / "other")
    rundir.create(other, runner.versions(), lone.run_dir)
    assert [len(g) for g in runner.sweep_groups([points[0], lone, points[1]])] == [2, 1]
    stopped = cfg.replace(points[1].config, run={"stop_after": 2})
    with pytest.raises(runner.Stopped):
        runner.run(stopped, points[1].run_dir, resume=True)
    groups = runner.sweep_groups(points)  # one at generation 0, one at 2
    assert [[p.run_dir for p in g] for g in groups] == [[points[0].run_dir], [points[1].run_dir]]


def test_a_sweep_stopped_side_by_side_resumes_to_the_unbroken_bits(tmp_path):
    unbroken = made_sweep(tmp_path / "unbroken")
    runner.run_group(runner.sweep_groups(unbroken)[0])
    points = made_sweep(tmp_path / "stopped")
    stopping = [
        runner.Point(cfg.replace(p.config, run={"stop_after": 1}), p.run_dir) for p in points
    ]
    with pytest.raises(runner.Stopped) as stopped:
        runner.run_group(runner.sweep_groups(stopping)[0])
    assert stopped.value.generation == 1 and stopped.value.run_dir == tmp_path / "stopped"
    for point in points:  # each point's own checkpoint, at the generation the program reached
        assert rundir.checkpoint_generation(point.run_dir / rundir.CHECKPOINT) == 1
    groups = runner.sweep_groups(points)
    assert [len(g) for g in groups] == [2]  # together again
    runner.run_group(groups[0])
    for point, whole in zip(points, unbroken, strict=True):
        got, want = results(point.run_dir), results(whole.run_dir)
        for name in ("history.npz", "best_genomes.npz"):
            for field, value in want[name].items():
                assert got[name][field].tobytes() == value.tobytes(), (name, field)
        assert [m["generation"] for m in rundir.read_metrics(point.run_dir)] == [1, 3]
