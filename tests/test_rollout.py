"""evaluate against simulate, mixed architectures, failures, and no recompilation."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evoloco import genome, rollout

STEPS, N = 100, 16  # same shapes as test_physics: the compiled functions are shared


@pytest.fixture(scope="module")
def population():
    return genome.init_population(jax.random.key(11), N)


def test_evaluate_matches_simulate(population):
    arch = jnp.arange(N, dtype=jnp.int32) % 4
    fit = rollout.evaluate(population, arch, steps=STEPS)
    for k in (0, 5, 10):
        g = jax.tree.map(lambda x, k=k: x[k], population)
        traj = rollout.simulate(g, arch[k], steps=STEPS)
        assert traj.torso_xy.shape == (STEPS + 1, 2)
        assert traj.sensors.shape == (STEPS + 1, 12)
        assert traj.ctrl.shape == (STEPS, 8)
        d = np.linalg.norm(traj.torso_xy[-1] - traj.torso_xy[0])
        np.testing.assert_allclose(fit.distance[k], d, rtol=1e-4, atol=1e-6)
        assert set(np.unique(traj.sensors[:, 8:])) <= {0.0, 1.0}
        assert np.all(np.abs(traj.ctrl) <= 5.0)
    np.testing.assert_array_equal(fit.hidden, np.asarray(population.rho).sum(-1))


def test_mixed_architectures_equal_per_architecture_batches(population):
    arch = jnp.asarray(np.random.default_rng(0).integers(0, 4, N), jnp.int32)
    mixed = rollout.evaluate(population, arch, steps=STEPS)
    for a in range(4):
        single = rollout.evaluate(population, a, steps=STEPS)
        sel = np.asarray(arch) == a
        np.testing.assert_allclose(mixed.distance[sel], single.distance[sel], rtol=1e-5)


def test_nonfinite_simulation_is_counted_and_contained(population):
    poisoned = population.omega.at[2, 0, 15:].set(jnp.nan)  # output biases -> NaN targets
    fit = rollout.evaluate(population._replace(omega=poisoned), 3, steps=STEPS)
    clean = rollout.evaluate(population, 3, steps=STEPS)
    assert bool(fit.failed[2]) and int(fit.failed.sum()) == 1
    assert float(fit.distance[2]) == 0.0  # worst f1
    others = np.arange(N) != 2
    chex.assert_trees_all_close(fit.distance[others], clean.distance[others], rtol=1e-6)


def test_second_call_does_not_recompile(population):
    rollout.evaluate(population, 1, steps=STEPS)
    size = rollout._evaluate_jit._cache_size()
    other = genome.init_population(jax.random.key(99), N)
    rollout.evaluate(other, jnp.arange(N) % 4, steps=STEPS)
    assert rollout._evaluate_jit._cache_size() == size


def test_bad_physics_option_is_rejected(population):
    with pytest.raises(TypeError, match="unknown physics options"):
        rollout.evaluate(population, 0, steps=STEPS, substep=3)
    with pytest.raises(ValueError, match="iterations"):
        rollout.evaluate(population, 0, steps=STEPS, iterations=0)


def test_batched_evaluation_equals_its_batches_evaluated_alone(population):
    # Each batch is compared with the same individuals evaluated as one batch of their own: MJX's
    # vmapped solver makes float rounding depend on the batch, and contact dynamics amplify it
    # (up to ~1% in f1 over 100 steps), so only equal batches give equal numbers. 16 in batches
    # of 6: 6 + 6 + (4 + the last individual twice as padding).
    batched = rollout.evaluate(population, 3, steps=STEPS, max_batch=6)
    assert batched.distance.shape == (N,)
    for start in (0, 6, 12):
        idx = np.minimum(np.arange(start, start + 6), N - 1)
        part = jax.tree.map(lambda x, idx=idx: x[idx], population)
        alone = rollout.evaluate(part, 3, steps=STEPS)
        keep = slice(0, min(6, N - start))
        np.testing.assert_allclose(
            batched.distance[start : start + 6], alone.distance[keep], rtol=1e-6, atol=1e-9
        )
    with pytest.raises(ValueError, match="max_batch"):
        rollout.evaluate(population, 3, steps=STEPS, max_batch=0)
