"""A tiny study on the quadruped: every algorithm improves f1, chunking does not change results."""

import logging
import types

import jax
import numpy as np
import pytest

from evoloco import creature, physics, rollout, study

ALGS = ("spann", "pde", "sde", "weighted_sum")


@pytest.fixture(scope="module")
def tiny():
    config = types.SimpleNamespace(
        creature=creature.QuadrupedSpec(),
        evolution=types.SimpleNamespace(population=8, generations=6, steps=20, num_hidden=15),
        study=types.SimpleNamespace(
            seeds=(0, 1), architectures=("NNType0", "NNType3"), algorithms=ALGS
        ),
        algorithms={},
    )
    s = study.make_study(config)
    state0 = s.init()
    start = np.asarray(-study.objectives(state0)[..., 0]).max(-1).reshape(4, 2, 2)
    first = jax.tree.map(
        lambda x: np.asarray(x).reshape((4, 2, 2) + x.shape[1:]),
        {"population": study.populations(state0), "objectives": study.objectives(state0)},
    )
    state, hist = s.advance(s.init(), 6)
    return s, start, state, hist, first


def test_history_shapes(tiny):
    _, _, _, hist, _ = tiny
    assert hist.best_distance.shape == (6, 4, 2, 2)
    assert hist.front_distance.shape == (6, 4, 2, 2, 8)
    np.testing.assert_array_equal(hist.generation, np.arange(1, 7))


def test_best_f1_never_drops_and_rises_for_every_algorithm(tiny):
    _, start, _, hist, _ = tiny
    best = np.concatenate([start[None], np.asarray(hist.best_distance)])
    # elitism keeps the best f1 where it is non-dominated (Pareto) or the objective (SDE); the
    # weighted sum may trade f1 for fewer hidden units
    assert np.all(np.diff(best[:, :3], axis=0) >= 0)
    for a, name in enumerate(ALGS):
        assert best[-1, a].mean() > best[0, a].mean(), name


def test_seeds_pair_up_across_experiments(tiny):
    _, start, _, _, first = tiny
    # same seed -> the same initial genomes, exactly, in every experiment of that seed (PDE then
    # sets its own fixed rates, so delta and eta differ by algorithm)
    for leaf in (first["population"].omega, first["population"].rho):
        np.testing.assert_array_equal(leaf, np.broadcast_to(leaf[:1, :1], leaf.shape))
    omega = first["population"].omega
    assert not np.array_equal(omega[0, 0, 0], omega[0, 0, 1])
    # ... hence the same initial f1 for every algorithm, up to float rounding: the same genome sits
    # at a different position of the flat batch in each experiment, and MJX-JAX rounds per batch
    # position on some CPUs (seen: 1.1e-7 relative after 20 steps)
    distance = -first["objectives"][..., 0]
    np.testing.assert_allclose(distance, np.broadcast_to(distance[:1], distance.shape), rtol=1e-5)
    np.testing.assert_allclose(start, np.broadcast_to(start[:1], start.shape), rtol=1e-5)


def test_rates_stay_in_unit_interval(tiny):
    _, _, state, hist, _ = tiny
    pop = study.populations(state)
    for x in (pop.delta, pop.eta, hist.mean_delta):
        assert np.all((np.asarray(x) >= 0) & (np.asarray(x) <= 1))


def test_rate_shares_of_the_final_population(tiny):
    # the history's shares, recomputed in NumPy from the final populations (E = 16, N = 8)
    _, _, state, hist, _ = tiny
    pop = jax.device_get(study.populations(state))
    lowest = np.float32([0.01, 0.0, 0.01, 0.01])[:, None, None, None]  # the default floor; PDE
    for rate in ("delta", "eta"):
        x = np.asarray(getattr(pop, rate)).reshape(4, 2, 2, 8)
        np.testing.assert_allclose(getattr(hist, f"bound_{rate}")[-1], (x <= lowest).mean(-1))
        np.testing.assert_allclose(getattr(hist, f"low_{rate}")[-1], (x < 1e-3).mean(-1))
    pde_eta = np.asarray(hist.low_eta)[:, ALGS.index("pde")]
    assert np.all(pde_eta == 0.0)  # its fixed 0.01


def test_chunked_run_equals_one_run_and_does_not_compile_again(tiny, caplog):
    s, _, state, hist, _ = tiny
    with jax.log_compiles(), caplog.at_level(logging.DEBUG):
        part, h1 = s.advance(s.init(), 3)
    assert any("advance" in r.getMessage() for r in caplog.records)  # the guard can fail
    caplog.clear()
    with jax.log_compiles(), caplog.at_level(logging.DEBUG):
        part, h2 = s.advance(part, 3)  # same shapes: the program compiled above (issue 10.5)
    assert not [r.getMessage() for r in caplog.records if "advance" in r.getMessage()]
    jax.tree.map(np.testing.assert_array_equal, state.alg, part.alg)
    np.testing.assert_array_equal(
        hist.best_distance, np.concatenate([h1.best_distance, h2.best_distance])
    )


def test_best_genomes(tiny):
    _, _, state, hist, _ = tiny
    genomes, distance = study.best_genomes(state)
    assert genomes.omega.shape == (4, 2, 2, 28, 23)
    np.testing.assert_allclose(distance, hist.best_distance[-1])


def test_repeated_positions_put_every_genome_at_distinct_places():
    for size, k in ((4, 3), (30, 2), (160, 5), (7, 7)):
        pos = study.repeated_positions(size, k)
        assert pos.shape == (k, size)
        for row in pos:  # each copy holds every genome once
            assert sorted(row) == list(range(size))
        flat = pos.ravel()
        for g in range(size):
            where = np.flatnonzero(flat == g) % size  # positions within their copy
            assert len(set(where)) == k


@pytest.mark.parametrize("aggregate", ["mean"])  # "min" is the same code with jnp.min
def test_repeated_evaluations_aggregate_the_copies(aggregate):
    # each genome evaluated 3 times at 3 positions of a batch of 12: the study's f1 is the mean (or
    # the worst) of the 3 distances the same batch gives, built and reduced here by hand
    n, k, steps = 4, 3, 10
    config = types.SimpleNamespace(
        creature=creature.QuadrupedSpec(),
        physics=physics.Settings(impl="jax"),
        evolution=types.SimpleNamespace(
            population=n,
            generations=1,
            steps=steps,
            num_hidden=15,
            evaluations=k,
            aggregate=aggregate,
        ),
        study=types.SimpleNamespace(seeds=(3,), architectures=("NNType2",), algorithms=("spann",)),
        algorithms={},
    )
    state0 = study.make_study(config).init()
    population = jax.tree.map(lambda x: x[0], study.populations(state0))
    genome_at = [(p - c * n // k) % n for c in range(k) for p in range(n)]
    batch = jax.tree.map(lambda x: x[np.array(genome_at)], population)
    distance = np.asarray(rollout.evaluate(batch, 2, steps=steps, impl="jax").distance)
    per_genome = np.zeros((k, n))
    for i, g in enumerate(genome_at):
        per_genome[i // n, g] = distance[i]
    assert np.ptp(per_genome.mean(0)) > 0  # genomes differ: the pairing can fail
    want = per_genome.mean(0) if aggregate == "mean" else per_genome.min(0)
    got = -np.asarray(study.objectives(state0))[0, :, 0]
    np.testing.assert_allclose(got, want, rtol=1e-5)
