"""MJX's Warp implementation (impl="warp") is the same physics as plain MuJoCo in C.

Warp runs its kernels on the CPU too (through its LLVM backend), so the Warp code path of
rollout and study is checked here without a GPU. Skipped where warp-lang is not installed.
"""

import dataclasses
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from mujoco import mjx

from evoloco import creature, genome, physics, rollout, study
from evoloco.physics import mjx_warp
from tests.reference import c_distances, c_episode

pytestmark = pytest.mark.slow  # MJX-Warp on the CPU (slow to compile)

pytest.importorskip("warp")

STEPS, N = 100, 16
SPEC = creature.QuadrupedSpec()
WARP = physics.Settings(impl="warp")


@pytest.fixture(scope="module")
def model():
    return creature.build_model(SPEC)


@pytest.fixture(scope="module")
def population():
    return genome.init_population(jax.random.key(1), N)


@pytest.fixture(scope="module")
def warp_fitness(population):
    return rollout.evaluate(population, 3, steps=STEPS, impl="warp")


def test_warp_distances_rank_like_c(model, population, warp_fitness):
    c_distance = c_distances(model, population, 3, STEPS, SPEC.substeps)
    rho = scipy.stats.spearmanr(warp_fitness.distance, c_distance).statistic
    assert rho >= 0.9, (rho, warp_fitness.distance, c_distance)
    assert not np.any(warp_fitness.failed)


def test_a_warp_engine_holds_its_batch_and_refuses_another():
    engine = physics.prepare(SPEC, WARP, batch=3)
    assert engine.batch == 3 and engine.physics.home.qpos.shape[0] == 3
    pop = genome.init_population(jax.random.key(0), 4)
    with pytest.raises(ValueError, match="holds 3 worlds, the batch has 4"):
        rollout.episode_batch(engine, pop, np.zeros(4, np.int32), 5)
    with pytest.raises(ValueError, match="needs the batch size"):
        physics.prepare(SPEC, WARP)
    assert physics.holds_batch(WARP) and rollout.engine(SPEC, WARP, 2).batch == 2


def test_warp_matches_c_before_contact(model, population):
    qpos0 = model.key_qpos[0].copy()
    qpos0[2] = 25.0  # 2 s of free fall, never touching the floor
    engine = rollout.engine(SPEC, WARP, 1)
    phys = engine.physics
    with jax.numpy_dtype_promotion("standard"):
        start = phys.home.replace(qpos=jnp.asarray(qpos0, jnp.float32)[None])
        home = jax.jit(jax.vmap(mjx.forward, in_axes=(None, 0)))(phys.model, start)
    g = jax.tree.map(lambda x: x[3], population)
    engine = dataclasses.replace(engine, physics=physics.Physics(phys.model, home))
    traj = rollout.trajectory(engine, g, jnp.int32(3), STEPS)
    assert not np.any(np.asarray(traj.sensors)[:, 8:])
    qpos_c, *_ = c_episode(
        model, None, np.zeros(15), 3, STEPS, 4, qpos0=qpos0, ctrl=np.asarray(traj.ctrl, float)
    )
    np.testing.assert_allclose(np.asarray(traj.qpos)[:, 7:], qpos_c[:, 7:], atol=1e-4)
    assert np.ptp(qpos_c[:, 7:]) > 0.5


def test_warp_failure_is_counted_and_contained(population, warp_fitness):
    poisoned = population.omega.at[2, 0, 15:].set(jnp.nan)
    fit = rollout.evaluate(population._replace(omega=poisoned), 3, steps=STEPS, impl="warp")
    assert bool(fit.failed[2]) and int(fit.failed.sum()) == 1
    assert float(fit.distance[2]) == 0.0
    others = np.arange(N) != 2
    np.testing.assert_allclose(fit.distance[others], warp_fitness.distance[others], rtol=1e-5)


def test_warp_batches_equal_whole(population, warp_fitness):
    # Warp simulates each world on its own: unlike MJX-JAX, batching does not change the numbers
    batched = rollout.evaluate(population, 3, steps=STEPS, impl="warp", max_batch=6)
    np.testing.assert_allclose(batched.distance, warp_fitness.distance, rtol=1e-5, atol=1e-8)


def test_warp_distance_is_the_same_at_every_batch_position(population, warp_fitness):
    # a batch of the same size (the same program) holding 4 of the genomes 4 times each, at
    # scattered positions: MJX-Warp promises one value per genome wherever it sits (bit for bit),
    # and that value is the one the genome got at its own position in the first batch
    picks = np.random.default_rng(0).permutation(np.repeat(np.array([0, 5, 9, 14]), N // 4))
    shuffled = jax.tree.map(lambda x: x[picks], population)
    fit = rollout.evaluate(shuffled, 3, steps=STEPS, impl="warp")
    got = np.asarray(fit.distance)
    want = np.asarray(warp_fitness.distance)[picks]
    assert np.array_equal(got, want), np.stack([picks, got, want])
    assert len(np.unique(got)) == 4


def test_warp_substeps_in_one_call_are_the_substeps_one_by_one():
    # mjx_warp.warp_steps runs a control step's substeps in one foreign call (one CUDA graph on a
    # GPU): the same kernels in the same order as mjx.step called substeps times, bit for bit
    phys = rollout.engine(SPEC, WARP, 4).physics
    ctrl = jax.random.uniform(jax.random.key(2), (4, 8), minval=-5.0, maxval=5.0)
    start = phys.home.replace(ctrl=ctrl)
    one = jax.vmap(mjx.step, in_axes=(None, 0))
    fused = jax.vmap(mjx_warp.warp_steps(SPEC.substeps), in_axes=(None, 0))

    @jax.jit
    def run(model, d):
        with jax.numpy_dtype_promotion("standard"):
            by_one, together = d, d
            for _ in range(10):
                for _ in range(SPEC.substeps):
                    by_one = one(model, by_one)
                together = fused(model, together)
        return by_one, together

    by_one, together = run(phys.model, start)
    assert np.ptp(np.asarray(by_one.qpos[:, 7:])) > 0.1  # the legs moved
    for name in ("qpos", "qvel", "sensordata", "act"):
        assert np.array_equal(getattr(by_one, name), getattr(together, name)), name


def test_warp_study_runs_the_flat_population():
    config = types.SimpleNamespace(
        creature=SPEC,
        physics=WARP,
        evolution=types.SimpleNamespace(population=8, generations=2, steps=20, num_hidden=15),
        study=types.SimpleNamespace(
            seeds=(0, 1), architectures=("NNType0", "NNType3"), algorithms=("spann",)
        ),
        algorithms={},
    )
    s = study.make_study(config)
    state, hist = s.advance(s.init(), 2)
    assert hist.best_distance.shape == (2, 1, 2, 2)
    assert not np.any(np.asarray(hist.failed))
    # the stored objectives are the creatures' own: re-evaluate the final populations directly
    pops = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), study.populations(state))
    arch = np.repeat(np.asarray(state.arch), 8)
    direct = rollout.evaluate(pops, arch, steps=20, impl="warp")
    np.testing.assert_allclose(
        -np.asarray(study.objectives(state)[..., 0]).ravel(), direct.distance, rtol=1e-4, atol=1e-7
    )


@pytest.mark.parametrize("setting", mjx_warp.DETERMINISM)
def test_each_determinism_setting_is_batch_and_run_invariant_and_is_the_physics(model, setting):
    # physics.deterministic reaches MuJoCo Warp's opt.deterministic bitmask; under every setting
    # a genome gets one value at every batch position (bit for bit) and the same value again on
    # a second call, and the physics is still plain MuJoCo's (ranked like C)
    steps, n = 30, 8
    population = genome.init_population(jax.random.key(3), 4)
    picks = np.random.default_rng(1).permutation(np.repeat(np.arange(4), n // 4))
    shuffled = jax.tree.map(lambda x: x[picks], population)
    settings = physics.Settings(impl="warp", deterministic=setting)
    phys = physics.prepare(SPEC, settings, n).physics
    assert phys.model.opt._impl.deterministic == mjx_warp.determinism_flags(setting)
    first = np.asarray(rollout.evaluate(shuffled, 3, steps=steps, **_options(settings)).distance)
    again = np.asarray(rollout.evaluate(shuffled, 3, steps=steps, **_options(settings)).distance)
    assert np.array_equal(first, again)
    for i in range(4):
        assert len(np.unique(first[picks == i])) == 1, (i, first[picks == i])
    by_genome = np.array([first[picks == i][0] for i in range(4)])
    want = c_distances(model, population, 3, steps, SPEC.substeps)
    np.testing.assert_allclose(by_genome, want, rtol=2e-2, atol=2e-4)


def _options(settings: physics.Settings) -> dict:
    return dict(impl=settings.impl, deterministic=settings.deterministic)


def test_determinism_flags_are_mujoco_warps_bitmask():
    from mujoco.mjx.third_party.mujoco_warp import DeterminismType as D

    assert mjx_warp.determinism_flags("none") == D.NONE
    assert mjx_warp.determinism_flags("all") == D.ALL == D.CONTACTS | D.CONSTRAINT | D.ATOMICS
    assert mjx_warp.determinism_flags("contacts+constraint") == D.CONTACTS | D.CONSTRAINT
    assert mjx_warp.determinism_flags("atomics") == D.ATOMICS
    with pytest.raises(ValueError, match="deterministic must be one of"):
        physics.Settings(deterministic="fast")
    with pytest.raises(ValueError, match="deterministic must be one of"):
        physics.Settings(deterministic="none+all")
