"""evaluate against simulate, mixed architectures, failures, no recompilation, and the README's
Python snippet (which uses these tests' shapes, so it compiles nothing new here)."""

import logging
import math
import re
from pathlib import Path

import chex
import hypothesis
import hypothesis.strategies as st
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


def test_second_call_does_not_recompile(population, caplog):
    first = rollout.evaluate(population, 1, steps=STEPS)
    other = genome.init_population(jax.random.key(99), N)
    with jax.log_compiles(), caplog.at_level(logging.DEBUG):
        rollout.evaluate(other, jnp.arange(N) % 4, steps=STEPS)
        by_name = rollout.evaluate(population, "NNType1", steps=STEPS)
    assert not [r.getMessage() for r in caplog.records if "_evaluate_jit" in r.getMessage()]
    # the architecture's name is its code: same program, same inputs, same numbers
    np.testing.assert_array_equal(by_name.distance, first.distance)

    # the guard can fail: a first compile is in the log, by its function's name
    @jax.jit
    def _probe_fn(x):
        return x + 1

    with jax.log_compiles(), caplog.at_level(logging.DEBUG):
        _probe_fn(np.float32(N))
    assert any("_probe_fn" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(arch=7), "unknown architecture code 7"),
        (dict(arch=-1), "unknown architecture code -1"),
        (dict(arch="NNType4"), "unknown architecture 'NNType4'"),
        (dict(arch=np.full(N, 4)), "unknown architecture code 4"),
        (dict(arch=np.zeros(N + 1, np.int32)), "shape"),
        (dict(steps=0), "steps must be a positive integer"),
        (dict(steps=-5), "steps must be a positive integer"),
        (dict(rho=2.0), "every value must be 0 or 1, got 2.0"),
        (dict(rho=np.nan), "every value must be 0 or 1, got nan"),
        (dict(one=True), "leading axis N"),
    ],
)
def test_bad_arguments_are_refused_before_running(population, change, message):
    pop, arch, steps = population, change.get("arch", 0), change.get("steps", STEPS)
    if "rho" in change:
        pop = pop._replace(rho=pop.rho.at[3, 2].set(change["rho"]))
    if "one" in change:
        pop = jax.tree.map(lambda x: x[0], pop)
    with pytest.raises(ValueError, match=re.escape(message)):
        rollout.evaluate(pop, arch, steps=steps)


def test_simulate_checks_its_arguments(population):
    one = jax.tree.map(lambda x: x[0], population)
    with pytest.raises(ValueError, match="one genome, without a leading axis"):
        rollout.simulate(population, 0, steps=STEPS)
    with pytest.raises(ValueError, match="unknown architecture code 9"):
        rollout.simulate(one, 9, steps=STEPS)
    with pytest.raises(ValueError, match="steps must be a positive integer"):
        rollout.simulate(one, "NNType2", steps=0)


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


EXTREMES = [0.0, 1e-38, -1e-38, 1e-30, 1e4, -1e4, 1e30, -1e30, 3e38, -3e38, np.inf, -np.inf, np.nan]


@hypothesis.settings(max_examples=6, deadline=None, derandomize=True)
@hypothesis.given(
    edits=st.lists(
        st.tuples(
            st.integers(0, N - 1), st.integers(0, 27), st.integers(0, 22), st.sampled_from(EXTREMES)
        ),
        min_size=1,
        max_size=40,
    ),
    arch=st.integers(0, 3),
)
def test_extreme_weights_give_finite_fitness_or_failed(population, edits, arch):
    omega = np.array(population.omega)
    for k, i, j, value in edits:
        omega[k, i, j] = value
    fit = rollout.evaluate(population._replace(omega=jnp.asarray(omega)), arch, steps=STEPS)
    distance, hidden, failed = map(np.asarray, fit)
    assert np.isfinite(distance).all() and (distance >= 0).all(), (distance, failed)
    assert np.isfinite(hidden).all()
    np.testing.assert_array_equal(hidden, np.asarray(population.rho).sum(-1))
    assert (distance[failed] == 0).all()
    # an individual whose weights are all finite and moderate is not failed by its neighbours
    untouched = np.setdiff1d(np.arange(N), [k for k, *_ in edits])
    assert not failed[untouched].any()


def test_readme_python_snippet_runs_as_written(capsys):
    readme = Path(__file__).resolve().parent.parent / "README.md"
    (code,) = re.findall(r"^```python\n(.*?)^```", readme.read_text(), re.S | re.M)
    exec(compile(code, str(readme), "exec"), {"__name__": "readme"})
    best, *_ = capsys.readouterr().out.splitlines()
    distance = float(best.split()[0])  # the best f1 of 16 random controllers, in metres
    assert math.isfinite(distance) and 0 < distance < 0.5
