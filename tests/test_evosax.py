"""evosax strategies as evoloco algorithms (evoloco/algorithms/evosax_strategies.py), checked
against evosax driven by hand with the same keys: on a vector problem, and inside a study of the
quadruped."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

evosax = pytest.importorskip("evosax")
import optax  # noqa: E402
from evosax.algorithms import CMA_ES, PGPE, DifferentialEvolution, Open_ES  # noqa: E402

from evoloco import algorithms, genome, rollout, study, tables  # noqa: E402
from evoloco.algorithms.evosax_strategies import STRATEGIES  # noqa: E402
from evoloco.config import ConfigError, load_config  # noqa: E402
from evoloco.findings import metrics as fm  # noqa: E402
from tests.algorithm_problems import brief_jit, runs_through_one_program  # noqa: E402

N, D, G = 8, 6, 4
INIT_KEY = jax.random.key(12)  # the strategies' init key


def sphere(x):
    """(N, D) -> (N,) minimised, optimum at 0.5."""
    return jnp.sum((x - 0.5) ** 2, axis=-1)


def sphere_objectives(population):
    x = algorithms.vector_of(population)
    return jnp.stack([sphere(x), jnp.zeros(x.shape[0])], axis=-1), jnp.zeros(x.shape[0], bool)


@pytest.fixture(scope="module")
def start():
    population = algorithms.vector_population(jax.random.key(3), N, D, -1.0, 1.0)
    return population, sphere_objectives(population)[0]


def run_adapter(name, options, start, key):
    population, objectives = start
    entry = algorithms.lookup(f"evosax.{name}")
    alg = entry.make(N, entry.options(**options))
    state = alg.init(population, objectives, INIT_KEY)
    return brief_jit(lambda s, k: algorithms.run(alg, s, k, sphere_objectives, G))(state, key)


@jax.numpy_dtype_promotion("standard")  # evosax promotes implicitly
def run_by_hand(strategy, params, start, key, distribution_based):
    """evosax's own ask/tell loop; returns its final state, every point evaluated (M, D) and its
    fitness (M,)."""
    population, objectives = start
    x0, f0 = algorithms.vector_of(population), objectives[:, 0]
    if distribution_based:
        state = strategy.init(INIT_KEY, x0[jnp.argmin(f0)], params)
    else:
        state = strategy.init(INIT_KEY, x0, f0, params)
    points, seen = [np.asarray(x0)], [np.asarray(f0)]
    for k in jax.random.split(key, G):
        k_ask, k_tell = jax.random.split(k)
        x, state = strategy.ask(k_ask, state, params)
        f = sphere(x)
        state, _ = strategy.tell(k_tell, x, f, state, params)
        points.append(np.asarray(x))
        seen.append(np.asarray(f))
    return state, np.concatenate(points), np.concatenate(seen)


def sphere_rounding(x):
    """(..., D) -> (...,): a bound on float32 rounding in sphere(x), D terms summed (D + 2 ulps of
    the sum of squares, the subtraction's and squaring's included)."""
    return (D + 2) * np.finfo(np.float32).eps * np.sum((x - 0.5) ** 2, axis=-1)


def assert_archive_is_the_best_seen(archive_x, archive_f, seen_x, seen_f):
    """The archive (N, D), (N,) holds the N best points of a loop that evaluated seen_x (M, D),
    seen_f (M,), computed by another program. Two programs compiled differently may round
    differently, so the points are compared with the means' tolerance and the objectives within
    what the points' own disagreement allows: sphere(a) - sphere(b) = sum (a - b)(a + b - 1)
    exactly, plus each side's float32 rounding."""
    a_order, s_order = np.argsort(archive_f), np.argsort(seen_f)[:N]
    a_x = np.asarray(archive_x, np.float64)[a_order]
    s_x = np.asarray(seen_x, np.float64)[s_order]
    np.testing.assert_allclose(a_x, s_x, rtol=1e-5, atol=1e-6)
    allowed = (
        np.sum(np.abs(a_x - s_x) * np.abs(a_x + s_x - 1.0), axis=-1)
        + sphere_rounding(a_x)
        + sphere_rounding(s_x)
    )
    difference = np.abs(np.asarray(archive_f, np.float64)[a_order] - seen_f[s_order])
    assert (difference <= allowed).all(), (difference, allowed)


def zeros():
    return jnp.zeros(D)


HAND = {  # name: (adapter options, evosax strategy and params built by hand, distribution-based)
    "cma_es": (
        {"std_init": 0.3},
        lambda: (s := CMA_ES(N, zeros()), s.default_params.replace(std_init=0.3)),
        True,
    ),
    "open_es": (
        {"std_init": 0.2, "learning_rate": 0.05},
        lambda: (
            s := Open_ES(
                N,
                zeros(),
                optimizer=optax.adam(0.05),
                std_schedule=optax.constant_schedule(0.2),
            ),
            s.default_params,
        ),
        True,
    ),
    "pgpe": (
        {"optimizer": "sgd", "learning_rate": 0.1, "std_init": 0.5},
        lambda: (
            s := PGPE(N, zeros(), optimizer=optax.sgd(0.1)),
            s.default_params.replace(std_init=0.5),
        ),
        True,
    ),
    "differential_evolution": (
        {"crossover_rate": 0.5},
        lambda: (
            s := DifferentialEvolution(N, zeros()),
            s.default_params.replace(crossover_rate=0.5),
        ),
        False,
    ),
}


@pytest.mark.parametrize("name", list(HAND))
def test_adapter_equals_evosax_driven_by_hand(name, start):
    options, build, distribution_based = HAND[name]
    key = jax.random.key(11)
    state, info = run_adapter(name, options, start, key)
    with jax.numpy_dtype_promotion("standard"):
        strategy, params = build()
    reference, seen_x, seen = run_by_hand(strategy, params, start, key, distribution_based)
    field = "mean" if distribution_based else "population"
    np.testing.assert_allclose(
        getattr(state.strategy, field), getattr(reference, field), rtol=1e-5, atol=1e-6
    )
    # the archive holds the N best of everything evaluated (brute force over the hand loop's values)
    x = np.asarray(algorithms.vector_of(state.population))
    assert_archive_is_the_best_seen(x, np.asarray(state.objectives[:, 0]), seen_x, seen)
    # the archive's objectives are its points' (evaluated by another program: within rounding)
    assert (np.abs(sphere(x) - state.objectives[:, 0]) <= 2 * sphere_rounding(x)).all()
    assert info.accepted.shape == (G, N) and np.isnan(info.mean_delta).all()


@pytest.mark.parametrize("name", list(STRATEGIES))
def test_every_strategy_runs_and_its_archive_never_worsens(name, start):
    state, _ = run_adapter(name, {}, start, jax.random.key(5))
    best = np.asarray(state.objectives[:, 0])
    assert np.isfinite(best).all() and best.min() <= float(start[1][:, 0].min())
    assert np.isnan(state.population.delta).all() and np.isnan(state.population.eta).all()


RUNTIME_OPTIONS = [  # (strategy, option, two values)
    ("open_es", "learning_rate", 0.01, 0.1),
    ("pgpe", "std_init", 1.0, 0.3),
    ("cma_es", "std_init", 1.0, 0.3),
    ("cma_es", "c_mean", 1.0, 0.5),
    ("differential_evolution", "crossover_rate", 0.9, 0.3),
    ("pso", "inertia_coeff", 0.75, 0.3),
]


@pytest.mark.parametrize(("name", "option", "first", "second"), RUNTIME_OPTIONS)
def test_two_values_of_a_numeric_option_run_through_one_program(name, option, first, second, start):
    """A strategy's numeric options are runtime params: both values through one compiled
    program give the bits of each value compiled alone, and differ from each other."""
    entry = algorithms.lookup(f"evosax.{name}")
    algs = [entry.make(N, entry.options(**{option: v})) for v in (first, second)]
    population, objectives = start
    key = jax.random.key(4)

    def evolve(alg, params=None):
        state = alg.init(population, objectives, INIT_KEY, params)
        return algorithms.run(alg, state, key, sphere_objectives, G, params)

    runs = runs_through_one_program(algs, evolve)
    assert not np.array_equal(runs[0][0].objectives, runs[1][0].objectives)


def test_init_takes_its_key():
    """A strategy whose init draws (CR-FM-NES's first direction v ~ N(0, I / D)) starts from the
    key given to init, not from a fixed one."""
    population = algorithms.vector_population(jax.random.key(3), N, D)
    objectives = sphere_objectives(population)[0]
    alg = algorithms.lookup("evosax.cr_fm_nes").make(N, None)
    states = [alg.init(population, objectives, jax.random.key(k)) for k in (0, 0, 1)]
    leaves = [np.concatenate([np.ravel(x) for x in jax.tree.leaves(s.strategy)]) for s in states]
    np.testing.assert_array_equal(leaves[0], leaves[1])
    assert not np.array_equal(leaves[0], leaves[2])


@jax.numpy_dtype_promotion("standard")
def test_switches_on_or_evolved_from_extra_parameters():
    pop = genome.init_population(jax.random.key(0), N, num_hidden=3)
    objectives = jnp.stack([jnp.sum(pop.omega**2, axis=(1, 2)), pop.rho.sum(-1)], axis=-1)
    entry = algorithms.lookup("evosax.snes")
    weights = pop.omega[0].size
    for switches in ("on", "evolved"):
        alg = entry.make(N, entry.options(switches=switches))
        proposal = alg.propose(alg.init(pop, objectives, INIT_KEY), jax.random.key(1))
        x = np.asarray(proposal.candidates)
        np.testing.assert_array_equal(proposal.population.omega.reshape(N, -1), x[:, :weights])
        if switches == "on":
            assert x.shape == (N, weights) and (proposal.population.rho == 1).all()
        else:
            assert x.shape == (N, weights + 3)
            np.testing.assert_array_equal(proposal.population.rho, x[:, weights:] > 0)


def test_options_are_checked():
    cma = algorithms.lookup("evosax.cma_es")
    with pytest.raises(TypeError, match="crossover_rate"):
        cma.options(crossover_rate=0.5)  # a DE parameter, not CMA-ES's
    with pytest.raises(ValueError, match="even"):
        algorithms.lookup("evosax.open_es").make(7, None)
    with pytest.raises(ValueError, match="std_init"):
        cma.make(8, cma.options(std_init=0.0))
    with pytest.raises(ValueError, match="evosax.cma_es"):
        algorithms.lookup("evosax.cmaes")
    assert {f.name for f in dataclasses.fields(cma.options)} >= {"switches", "std_init"}


def test_config_names_evosax_strategies_with_validated_options(tmp_path):
    path = tmp_path / "mixed.yaml"
    path.write_text(
        "study: {algorithms: [spann, evosax.cma_es]}\n"
        "algorithms: {evosax.cma_es: {std_init: 0.5, switches: evolved}}\n"
    )
    config = load_config(str(path))
    assert tuple(config.study.algorithms) == ("spann", "evosax.cma_es")
    path.write_text("study: {algorithms: [evosax.cma_es]}\nalgorithms: {evosax.cma_es: {lr: 1}}\n")
    with pytest.raises(ConfigError, match="std_init"):  # the message lists the allowed options
        load_config(str(path))


# ---------------------------------------------------------------------------- inside a study

STEPS, POP, SEEDS, ARCHS = 10, 8, (0, 1), ("NNType0", "NNType3")


@pytest.fixture(scope="module")
def mixed():
    config = load_config(
        "quick",
        [
            f"evolution.population={POP}",
            f"evolution.steps={STEPS}",
            "evolution.generations=2",
            f"study.seeds=[{','.join(map(str, SEEDS))}]",
            f"study.architectures=[{','.join(ARCHS)}]",
            "study.algorithms=[spann,evosax.cma_es]",
        ],
    )
    s = study.make_study(config)
    first = s.init()
    saved = jax.device_get(first)
    one, h1 = s.advance(first, 1)
    one_host = jax.device_get(one)
    two, h2 = s.advance(one, 1)
    return config, s, saved, one_host, jax.device_get(two), h1, h2


@jax.numpy_dtype_promotion("standard")  # evosax promotes implicitly
def test_study_lanes_equal_evosax_driven_by_hand(mixed):
    """Generation 1 of every CMA-ES lane (arch x seed) against evosax's own ask/tell on
    rollout.evaluate, with the study's keys. Compared after one generation: CMA-ES's next samples
    go through an eigendecomposition of C, nearly degenerate in 644 dimensions, whose
    eigenvectors legitimately differ between a batched and an unbatched call."""
    config, s, _, one, _, _, _ = mixed
    cma = one.alg[s.algorithms.index("evosax.cma_es")]  # lanes (T, S) flattened
    hidden = config.evolution.num_hidden
    for t, arch in enumerate(ARCHS):
        code = study.arch_code(arch)
        for i, seed in enumerate(SEEDS):
            seed_key = jax.random.key(seed)
            pop = genome.init_population(jax.random.fold_in(seed_key, 0), POP, num_hidden=hidden)
            f0 = -rollout.evaluate(pop, code, steps=STEPS).distance
            shape = pop.omega.shape[1:]
            strategy = CMA_ES(POP, jnp.zeros(int(np.prod(shape))))
            params = strategy.default_params.replace(std_init=1.0)
            x0 = pop.omega.reshape(POP, -1)
            init_key = jax.random.fold_in(jax.random.fold_in(seed_key, 0), 1)  # the study's
            state = strategy.init(init_key, x0[jnp.argmin(f0)], params)
            k_ask, k_tell = jax.random.split(jax.random.fold_in(seed_key, 1))
            x, state = strategy.ask(k_ask, state, params)
            candidates = genome.Genome(
                omega=x.reshape((POP, *shape)),
                rho=jnp.ones((POP, hidden)),
                delta=jnp.zeros(POP),
                eta=jnp.zeros(POP),
            )
            f = -rollout.evaluate(candidates, code, steps=STEPS).distance
            state, _ = strategy.tell(k_tell, x, f, state, params)
            lane = t * len(SEEDS) + i
            for field in ("mean", "C", "std", "p_std", "p_c"):
                np.testing.assert_allclose(
                    getattr(cma.strategy, field)[lane], getattr(state, field), rtol=1e-4,
                    atol=1e-5, err_msg=field,
                )  # fmt: skip
            # the archive: the POP best of the initial population and the candidates
            best = np.sort(np.concatenate([f0, f]))[:POP]
            np.testing.assert_allclose(cma.objectives[lane, :, 0], best, rtol=1e-4, atol=1e-7)


def test_study_resume_from_host_copies_is_bit_exact(mixed):
    """Generation 2 from a host copy of the state after generation 1 (what a checkpoint holds)
    equals generation 2 of the unbroken run, evosax state included."""
    _, s, _, one_host, two, _, h2 = mixed
    leaves, treedef = jax.tree.flatten(one_host)
    restored = jax.tree.unflatten(treedef, [jnp.asarray(np.array(x)) for x in leaves])
    again, h2_again = s.advance(restored, 1)
    for a, b in zip(jax.tree.leaves(jax.device_get(again)), jax.tree.leaves(two), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(h2_again), jax.tree.leaves(h2), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_study_history_and_best_genomes_cover_both_algorithms(mixed):
    _, s, saved, _, two, h1, h2 = mixed
    assert np.asarray(h2.best_distance).shape == (1, 2, len(ARCHS), len(SEEDS))
    best_before = (-np.asarray(study.objectives(saved))[..., 0]).max(-1)
    best_after = np.asarray(h2.best_distance)[0].reshape(-1)
    assert (best_after >= best_before - 1e-7).all()  # both keep their best (elitism / archive)
    genomes, distance = study.best_genomes(jax.tree.map(jnp.asarray, two))
    np.testing.assert_allclose(distance, np.asarray(h2.best_distance)[0])
    for field in ("mean_delta", "low_delta", "bound_eta"):
        assert np.isnan(np.asarray(getattr(h1, field))[0, 1]).all()  # evosax: no rates
        assert np.isfinite(np.asarray(getattr(h1, field))[0, 0]).all()  # SPANN's self-adapted
    assert genomes.omega.shape[:3] == (2, len(ARCHS), len(SEEDS))


def test_cost_section_tests_spann_against_an_evosax_strategy(mixed):
    """comparisons.md's cost table covers evosax.cma_es: evaluations
    to 90% of the final best f1, counted by hand from the history (CMA-ES keeps no survivors,
    so every generation costs POP), tested with scipy's paired t-test."""
    _, s, _, _, _, h1, h2 = mixed
    history = {k: np.concatenate([np.asarray(a), np.asarray(b)]) for k, a, b in zip(
        study.History._fields, h1, h2, strict=True)}  # fmt: skip
    m = fm.from_history(history, s.algorithms, s.architectures, s.seeds, POP)
    cma = s.algorithms.index("evosax.cma_es")
    best = history["best_distance"]  # (G, A, T, S)
    for t in range(len(ARCHS)):
        for i in range(len(SEEDS)):
            reached = int(np.argmax(best[:, cma, t, i] >= 0.9 * best[-1, cma, t, i]))
            assert m.evaluations[cma, t, i] == POP + POP * (reached + 1)
    table = tables.cost_table(m)
    rows = {(r[0], r[1]): r for r in table.rows}
    data = {(r[0], r[1]): r for r in table.data}
    for arch in ARCHS:
        assert rows[(arch, "evosax.cma_es")][3] != "-"
        t = ARCHS.index(arch)
        ref = scipy.stats.ttest_rel(m.evaluations[0, t], m.evaluations[cma, t])
        np.testing.assert_allclose(data[(arch, "evosax.cma_es")][5], ref.statistic, rtol=1e-9)
