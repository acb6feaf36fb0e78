"""impl="c": plain MuJoCo (C) inside the jitted programs is plain MuJoCo, bit for bit.

The reference is tests.reference.c_episode, an mj_step loop written without evoloco.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import scipy.stats

from evoloco import creature, genome, physics, rollout
from evoloco.physics import mujoco_c
from tests.reference import c_distances, c_episode

STEPS, N = 60, 24
SPEC = creature.QuadrupedSpec()


@pytest.fixture(scope="module")
def model():
    return creature.build_model(SPEC)


@pytest.fixture(scope="module")
def population():
    return genome.init_population(jax.random.key(7), N)


@pytest.fixture(scope="module")
def fitness(population):
    return rollout.evaluate(population, 3, steps=STEPS, impl="c")


def test_an_episode_is_the_c_loop_bit_for_bit(model, population):
    g = jax.tree.map(lambda x: x[2], population)
    traj = rollout.simulate(g, 3, steps=STEPS, impl="c")
    ctrl = np.asarray(traj.ctrl, np.float64)  # float32 commands: exact in float64
    qpos_c, *_ = c_episode(model, None, np.zeros(15), 3, STEPS, SPEC.substeps, ctrl=ctrl)
    np.testing.assert_array_equal(np.asarray(traj.qpos), qpos_c.astype(np.float32))
    assert not traj.failed
    # the commands are the controller's on the sensed state: feet touch and the creature moves
    assert np.asarray(traj.sensors)[:, 8:].any()
    assert np.linalg.norm(qpos_c[-1, :2] - qpos_c[0, :2]) > 1e-3


def test_distances_are_the_closed_loop_c_reference(model, population, fitness):
    # the reference runs the controller in float64 (NumPy), evoloco in float32: close, not equal
    reference = c_distances(model, population, 3, STEPS, SPEC.substeps)
    distance = np.asarray(fitness.distance)
    assert scipy.stats.spearmanr(distance, reference).statistic >= 0.9
    assert np.median(np.abs(distance - reference)) < 2e-3, (distance, reference)
    assert not np.any(fitness.failed)


def test_a_genome_gets_the_same_bits_anywhere_in_any_batch(population, fitness):
    order = np.random.default_rng(0).permutation(N)
    shuffled = rollout.evaluate(
        jax.tree.map(lambda x: x[order], population), 3, steps=STEPS, impl="c", max_batch=5
    )
    np.testing.assert_array_equal(
        np.asarray(shuffled.distance), np.asarray(fitness.distance)[order]
    )


def test_thread_count_does_not_change_a_bit(model):
    home = jax.tree.map(np.asarray, mujoco_c.home(model, model.key_qpos[0]))
    states = np.tile(home.state, (40, 1))
    ctrl = np.random.default_rng(1).uniform(-5, 5, (40, model.nu)).astype(np.float32)
    one = mujoco_c.Stepper(model, 4, threads=1)(states, ctrl)
    three = mujoco_c.Stepper(model, 4, threads=3)(states, ctrl)
    for a, b in zip(one, three, strict=True):
        np.testing.assert_array_equal(a, b)
    d = mujoco.MjData(model)
    mujoco.mj_setState(model, d, states[5].view(np.float64), mujoco_c.STATE)
    d.ctrl[:] = ctrl[5]
    mujoco.mj_step(model, d, 4)
    np.testing.assert_array_equal(one[1][5], d.qpos.astype(np.float32))


def test_a_bad_state_or_command_fails_the_world(model, population, tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    home = jax.tree.map(np.asarray, mujoco_c.home(model, model.key_qpos[0]))
    state = home.state.view(np.float64).copy()
    state[1 + model.nq + 2] = np.nan  # qvel[2] (the state is time, qpos, qvel, ...)
    states = np.stack([home.state, state.view(np.uint32)])
    _, qpos, _, _, bad = mujoco_c.Stepper(model, 4, threads=1)(states, np.zeros((2, 8), np.float32))
    assert list(bad) == [False, True]
    assert np.isfinite(qpos).all()  # MuJoCo reset the bad world; the episode keeps its last state
    # MuJoCo's warning is not printed, nor logged to MUJOCO_LOG.TXT in the working directory
    assert "WARNING" not in "".join(capfd.readouterr()) and not list(tmp_path.iterdir())
    broken = population._replace(omega=population.omega.at[1].set(jnp.nan))
    fit = rollout.evaluate(broken, 3, steps=10, impl="c")
    assert bool(fit.failed[1]) and float(fit.distance[1]) == 0.0
    assert not np.any(np.delete(np.asarray(fit.failed), 1))


def test_thread_count_from_the_settings_else_the_environment(monkeypatch):
    monkeypatch.setenv("EVOLOCO_C_THREADS", "3")
    assert mujoco_c.num_threads() == 3
    given = physics.prepare(SPEC, physics.Settings(impl="c", threads=2))
    assert given.physics.model.threads == 2  # physics.threads wins
    assert physics.prepare(SPEC, physics.Settings(impl="c")).physics.model.threads == 3
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv("EVOLOCO_C_THREADS", bad)
        with pytest.raises(ValueError, match="EVOLOCO_C_THREADS must be a positive integer"):
            mujoco_c.num_threads()
