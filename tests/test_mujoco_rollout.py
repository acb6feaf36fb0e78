"""impl="rollout": MuJoCo's own mujoco.rollout inside the jitted programs is plain MuJoCo.

mujoco.rollout hands back the physics state, not the solver's warm start, so each control step's
first substep starts the constraint solver cold: bit for bit an mj_step loop that does the same
(tests.reference.c_episode, cold_start), and within the solver's tolerance of impl "c".
"""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import scipy.stats
import yaml

from evoloco import creature, genome, rollout, rundir
from evoloco.physics import mujoco_c, mujoco_rollout
from tests.reference import c_distances, c_episode

STEPS, N = 60, 24  # the shapes of tests/test_mujoco_c.py
SPEC = creature.QuadrupedSpec()


@pytest.fixture(scope="module")
def model():
    return creature.build_model(SPEC)


@pytest.fixture(scope="module")
def population():
    return genome.init_population(jax.random.key(7), N)


@pytest.fixture(scope="module")
def fitness(population):
    return rollout.evaluate(population, 3, steps=STEPS, impl="rollout")


def test_an_episode_is_the_cold_started_c_loop_bit_for_bit(model, population):
    g = jax.tree.map(lambda x: x[2], population)
    traj = rollout.simulate(g, 3, steps=STEPS, impl="rollout")
    ctrl = np.asarray(traj.ctrl, np.float64)  # float32 commands: exact in float64
    qpos_c, *_ = c_episode(
        model, None, np.zeros(15), 3, STEPS, SPEC.substeps, ctrl=ctrl, cold_start=True
    )
    np.testing.assert_array_equal(np.asarray(traj.qpos), qpos_c.astype(np.float32))
    assert not traj.failed
    assert np.asarray(traj.sensors)[:, 8:].any()  # feet touch: the solver has work to do
    # the warm start matters: the same commands with it carried (impl "c") differ, a little
    warm, *_ = c_episode(model, None, np.zeros(15), 3, STEPS, SPEC.substeps, ctrl=ctrl)
    assert not np.array_equal(warm, qpos_c)
    np.testing.assert_allclose(warm, qpos_c, atol=1e-6)


def test_distances_are_those_of_the_c_backend_within_the_solvers_tolerance(population, fitness):
    c = rollout.evaluate(population, 3, steps=STEPS, impl="c")
    got, want = np.asarray(fitness.distance), np.asarray(c.distance)
    assert scipy.stats.spearmanr(got, want).statistic >= 0.99
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-6)
    assert not np.any(fitness.failed)


def test_distances_are_the_closed_loop_c_reference(model, population, fitness):
    # the reference runs the controller in float64 (NumPy), evoloco in float32: close, not equal
    reference = c_distances(model, population, 3, STEPS, SPEC.substeps)
    distance = np.asarray(fitness.distance)
    assert scipy.stats.spearmanr(distance, reference).statistic >= 0.9
    assert np.median(np.abs(distance - reference)) < 2e-3, (distance, reference)


def test_a_genome_gets_the_same_bits_anywhere_in_any_batch(population, fitness):
    order = np.random.default_rng(0).permutation(N)
    shuffled = rollout.evaluate(
        jax.tree.map(lambda x: x[order], population), 3, steps=STEPS, impl="rollout", max_batch=5
    )
    np.testing.assert_array_equal(
        np.asarray(shuffled.distance), np.asarray(fitness.distance)[order]
    )


def _home_states(model, n):
    home = jax.tree.map(np.asarray, mujoco_c.home(model, model.key_qpos[0], mujoco_rollout.STATE))
    return np.tile(home.state, (n, 1))


def test_thread_count_does_not_change_a_bit(model):
    states = _home_states(model, 40)
    ctrl = np.random.default_rng(1).uniform(-5, 5, (40, model.nu)).astype(np.float32)
    one = mujoco_rollout.Roller(model, 4, threads=1)(states, ctrl)
    three = mujoco_rollout.Roller(model, 4, threads=3)(states, ctrl)
    for a, b in zip(one, three, strict=True):
        np.testing.assert_array_equal(a, b)
    d = mujoco.MjData(model)  # plain MuJoCo from the same state, warm start zero
    mujoco.mj_setState(model, d, states[5].view(np.float64), mujoco_rollout.STATE)
    d.ctrl[:] = ctrl[5]
    mujoco.mj_step(model, d, 4)
    np.testing.assert_array_equal(one[1][5], d.qpos.astype(np.float32))
    np.testing.assert_array_equal(one[3][5], d.sensordata.astype(np.float32))
    assert not one[4].any()


def test_a_bad_state_or_command_fails_the_world(model, population, tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    states = _home_states(model, 2)
    state = states[1].view(np.float64).copy()
    state[1 + model.nq + 2] = np.nan  # qvel[2] (the state is time, qpos, qvel, ...)
    states[1] = state.view(np.uint32)
    _, qpos, _, _, bad = mujoco_rollout.Roller(model, 4, threads=1)(
        states, np.zeros((2, 8), np.float32)
    )
    assert list(bad) == [False, True]
    assert np.isfinite(qpos).all()  # MuJoCo reset the bad world; the episode keeps its last state
    assert "WARNING" not in "".join(capfd.readouterr()) and not list(tmp_path.iterdir())
    broken = population._replace(omega=population.omega.at[1].set(jnp.nan))
    fit = rollout.evaluate(broken, 3, steps=10, impl="rollout")
    assert bool(fit.failed[1]) and float(fit.distance[1]) == 0.0
    assert not np.any(np.delete(np.asarray(fit.failed), 1))


def test_a_study_runs_on_it_from_the_command_line(tmp_path):
    tiny = [
        "--set", "physics.impl=rollout",
        "--set", "evolution.population=8",
        "--set", "evolution.steps=20",
        "--set", "evolution.generations=2",
        "--set", "study.seeds=[0]",
        "--set", "study.architectures=[NNType3]",
        "--set", "study.algorithms=[spann]",
        "--set", "run.chunk=2",
    ]  # fmt: skip
    proc = subprocess.run(
        [sys.executable, "-m", "evoloco.cli", "evolve", *tiny, "--name", "r", "--no-video",
         "--no-plots"],
        cwd=tmp_path, capture_output=True, text=True, timeout=600,
        env=dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax")),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    run = tmp_path / "runs" / "r"
    assert yaml.safe_load((run / rundir.CONFIG).read_text())["physics"]["impl"] == "rollout"
    res = rundir.load_results(run)
    assert not np.any(res.history["failed"])
    # the recorded best f1 is the best genome's own, re-simulated on the recorded backend
    g = genome.Genome(*(jnp.asarray(res.best[k][0, 0, 0])[None] for k in genome.Genome._fields))
    again = rollout.evaluate(g, 3, steps=20, impl="rollout")
    assert float(again.distance[0]) == float(res.final_best()[0, 0, 0])
    assert rundir.load_versions(run)["mujoco"] == mujoco.__version__  # what a resume checks
