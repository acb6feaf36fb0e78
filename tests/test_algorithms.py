"""evoloco.algorithms as a whole: ZDT1 against pymoo's NSGA-II, the registry's factories and
options, every family's numeric options as runtime params, and the package's example. (The DE
family's selection: tests/test_algorithms_de.py; its variation operators by their distributions:
tests/test_algorithms_operators.py; NSGA-II and GDE3: tests/test_baselines.py.)"""

import dataclasses
import functools
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.indicators.hv import HV
from pymoo.optimize import minimize
from pymoo.problems import get_problem

from evoloco import algorithms as al
from evoloco import config, genome
from evoloco.genome import Genome
from tests.algorithm_problems import (
    CHEAP,
    CHEAP_POP,
    KEY,
    assert_same_bits,
    brief_jit,
    cheap_population,
    make,
    make_cheap,
    runs_through_one_program,
    stack,
    zdt1,
    zeros_population,
)

REF = np.array([1.1, 1.1], np.float32)
ZDT_POP, ZDT_STEPS = 100, 199  # 100 + 199 x 100 = 20,000 evaluations, NSGA-II's 100 x 200
# Measured on CPU (keys below), under repair clip: SPANN 0.861 against NSGA-II 0.868 (pymoo
# 0.6.2, defaults, seeds 0 and 1; the default floor: benchmarks/rate_rules.py); the
# Pareto-optimal front gives 0.877. Allowed: 3% below NSGA-II. PDE, whose children
# enter only if they dominate their main parent (one try per slot and generation), reached 0.54
# and 0.43 with its quadruped-tuned rates (0.1, 0.01) (0.56 and 0.64 at (0.3, 0.01)): it is held
# to 0.4 (the random initial population has no point inside the reference).
ZDT_TOLERANCE = 0.03
PDE_ZDT_MINIMUM = 0.4


# ---------------------------------------------------------------- ZDT1 against NSGA-II


@pytest.fixture(scope="module")
def zdt1_runs():
    seeds = (0, 1)
    finals, infos = [], []
    for name in ("spann", "pde"):
        # max_survivors 50: PDE's default; SPANN's (pop_size - 1) would leave one child per
        # generation once ZDT1's continuous front fills the population
        algorithm = make(name, ZDT_POP, bounds=(0.0, 1.0), max_survivors=ZDT_POP // 2)
        states = []
        for seed in seeds:
            pop = al.vector_population(jax.random.key(seed), ZDT_POP, 30)
            states.append(algorithm.init(pop, zdt1(pop)[0], KEY))
        run = jax.jit(jax.vmap(lambda s, k, a=algorithm: al.run(a, s, k, zdt1, ZDT_STEPS)))
        final, info = run(stack(states), jax.random.split(jax.random.key(100), len(states)))
        finals.append(final)
        infos.append(info)
    final, info = (jax.tree.map(lambda *x: jnp.concatenate(x), *t) for t in (finals, infos))
    hv = HV(ref_point=REF.astype(np.float64))
    values = [
        hv(np.asarray(o, np.float64)[np.all(np.asarray(o) < REF, 1)]) for o in final.objectives
    ]
    return {"spann": values[:2], "pde": values[2:]}, final, info


@pytest.fixture(scope="module")
def nsga2_hypervolume():
    hv = HV(ref_point=REF.astype(np.float64))
    values = []
    for seed in (0, 1):
        res = minimize(get_problem("zdt1"), NSGA2(pop_size=100), ("n_eval", 20000), seed=seed)
        assert res.algorithm.evaluator.n_eval == 20000
        values.append(hv(res.F))
    return float(np.mean(values))


@pytest.mark.parametrize("name", ["spann", "pde"])
def test_zdt1_hypervolume_close_to_nsga2(zdt1_runs, nsga2_hypervolume, name):
    ours = float(np.mean(zdt1_runs[0][name]))
    print(
        f"ZDT1 hypervolume, 20,000 evaluations: {name} {ours:.4f}, NSGA-II {nsga2_hypervolume:.4f}"
    )
    assert 0.86 < nsga2_hypervolume < 0.877
    if name == "pde":
        assert min(zdt1_runs[0][name]) >= PDE_ZDT_MINIMUM
    else:
        assert ours >= (1.0 - ZDT_TOLERANCE) * nsga2_hypervolume


def test_zdt1_bounds_rates_and_thinning(zdt1_runs):
    _, final, info = zdt1_runs
    x = np.asarray(al.vector_of(final.population))
    assert x.min() >= 0.0 and x.max() <= 1.0
    for rate in (final.population.delta, final.population.eta):
        assert np.all((np.asarray(rate) >= 0.0) & (np.asarray(rate) <= 1.0))
    n = np.asarray(info.num_survivors)  # (runs, generations)
    assert n.min() >= 3 and n.max() == ZDT_POP // 2  # thinned to pop // 2, so >= 50 children
    assert np.all(n[:2, -20:] == ZDT_POP // 2)  # SPANN's front fills its 50 survivor slots
    np.testing.assert_array_equal(np.asarray(info.survivors).sum(-1), n)
    assert np.all(np.asarray(final.population.delta[2:]) == np.float32(al.PDE_CROSSOVER_RATE))
    assert np.all(np.asarray(final.generation) == ZDT_STEPS)


def test_factory_validation():
    with pytest.raises(ValueError, match="min_survivors"):
        make("spann", 10, min_survivors=2)
    with pytest.raises(ValueError, match="max_survivors"):
        make("spann", 10, max_survivors=10)
    with pytest.raises(ValueError, match="repair"):
        make("spann", 10, repair="wrap")
    with pytest.raises(ValueError, match="crossover_rate"):
        make("pde", 10, crossover_rate=1.5)
    with pytest.raises(ValueError, match="made for"):
        make("spann", 10).init(zeros_population(12), jnp.zeros((12, 2)), KEY)
    with pytest.raises(ValueError, match="weights"):
        make("weighted_sum", 10, weights=(1.0, 2.0, 3.0)).init(
            zeros_population(10), jnp.zeros((10, 2)), KEY
        )
    with pytest.raises(ValueError, match="SpannOptions"):
        al.spann(10, al.PdeOptions())


def test_options_are_only_those_used():
    fields = {n: {f.name for f in dataclasses.fields(e.options)} for n, e in al.ALGORITHMS.items()}
    common = {"min_survivors", "max_survivors", "mutation", "bounds"}
    assert fields["spann"] == fields["sde"] == common | {"repair"}
    assert fields["pde"] == common | {"crossover_rate", "mutation_rate"}
    assert fields["weighted_sum"] == common | {"repair", "weights"}
    for entry in al.ALGORITHMS.values():
        assert dataclasses.is_dataclass(entry.options)
        assert all(al.option_docs(entry.options).values())  # every field described
        with pytest.raises(dataclasses.FrozenInstanceError):
            entry.options().min_survivors = 4
    with pytest.raises(TypeError):
        al.SpannOptions(crossover_rate=0.5)
    for ignored in ("spann.crossover_rate=0.5", "sde.weights=[1,0]", "pde.repair=clip"):
        with pytest.raises(config.ConfigError, match="unknown option"):
            config.load_config("quick", [f"algorithms.{ignored}"])


def test_lookup():
    assert al.lookup("pde") is al.ALGORITHMS["pde"]
    assert al.lookup("nsga2") is al.ALGORITHMS["nsga2"]
    with pytest.raises(ValueError, match="Allowed: spann, pde, sde, weighted_sum, nsga2, gde3"):
        al.lookup("nsga3")


def test_import_under_optimisation():
    # python -OO strips docstrings: the module must not build any from them.
    out = subprocess.run(
        [sys.executable, "-OO", "-c", "import evoloco.algorithms as a; print(len(a.ALGORITHMS))"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0 and out.stdout.strip() == "6", out.stderr


# ---------------------------------------------------------------- runtime hyperparameters

# (algorithm, option, two values): numeric options of every family in the registry
RUNTIME_OPTIONS = [
    ("spann", "min_survivors", 3, 6),
    ("spann", "max_survivors", 3, 29),
    ("pde", "crossover_rate", 0.1, 0.7),
    ("pde", "mutation_rate", 0.01, 0.3),
    ("weighted_sum", "weights", (0.5, 0.5), (0.9, 0.1)),
    ("sde", "min_survivors", 3, 5),
    ("nsga2", "crossover_eta", 20.0, 5.0),
    ("nsga2", "mutation_eta", 20.0, 7.0),
    ("nsga2", "mutation_rate", 0.05, 0.4),
    ("gde3", "scale_factor", 0.5, 0.9),
    ("gde3", "crossover_rate", 0.5, 0.2),
]
RUNTIME_GENERATIONS = 5


def _evolve(algorithm, pop, objectives, key, params=None):
    """init and RUNTIME_GENERATIONS generations on the conflicting cheap problem."""
    state = algorithm.init(pop, objectives, KEY, params)
    return al.run(algorithm, state, key, make_cheap("conflict"), RUNTIME_GENERATIONS, params)


@pytest.mark.parametrize(("name", "option", "first", "second"), RUNTIME_OPTIONS)
def test_two_values_of_a_numeric_option_run_through_one_program(name, option, first, second):
    """Both values through ONE compiled program (params traced) give the bits of each value
    compiled alone (params closed over as constants, the study's way), and differ."""
    algs = [make(name, **{option: v}) for v in (first, second)]
    pop = cheap_population(jax.random.key(1))
    objectives = CHEAP["conflict"](pop)[0]
    runs = runs_through_one_program(algs, _evolve, pop, objectives, jax.random.key(2))
    assert any(
        not np.array_equal(a, b, equal_nan=True)
        for a, b in zip(jax.tree.leaves(runs[0]), jax.tree.leaves(runs[1]), strict=True)
    ), "the option changed nothing"


def fixed_order(pop: Genome):
    """A cheap problem whose float sums have one order, vmapped or not (two conflicting
    objectives; sum(rho) of 0 / 1 values is exact in any order)."""
    w = pop.omega
    f1 = (w[:, 0, 0] - 1.0) ** 2 + (w[:, 1, 1] - 1.0) ** 2 - 0.3 * jnp.sum(pop.rho, axis=1)
    return jnp.stack([f1, genome.num_active_hidden(pop)], axis=1), w[:, 0, 0] > 2.0


def test_params_vmap_like_seeds():
    """A batch of PDE crossover rates, vmapped in one program: each lane is its value alone, bit
    for bit but for the means of Info (a float32 mean of N rates sums in another order under
    vmap: within N ulps)."""
    rates = (0.1, 0.4, 0.9)
    algs = [make("pde", crossover_rate=r) for r in rates]
    pop = cheap_population(jax.random.key(1))
    objectives = fixed_order(pop)[0]
    key = jax.random.key(2)

    def evolve(params, alg=algs[0]):
        state = alg.init(pop, objectives, KEY, params)
        return al.run(alg, state, key, fixed_order, RUNTIME_GENERATIONS, params)

    batch = jax.tree.map(lambda *x: np.stack(x), *[a.params for a in algs])
    lanes = brief_jit(jax.vmap(evolve))(batch)
    for i, alg in enumerate(algs):
        state, info = brief_jit(functools.partial(evolve, None, alg))()
        lane_state, lane_info = jax.tree.map(lambda x, i=i: x[i], lanes)
        assert_same_bits(lane_state, state)
        means = ("mean_delta", "mean_eta")
        assert_same_bits(
            lane_info._replace(mean_delta=0, mean_eta=0), info._replace(mean_delta=0, mean_eta=0)
        )
        for field in means:
            np.testing.assert_allclose(
                getattr(lane_info, field), getattr(info, field), rtol=CHEAP_POP * 2**-23
            )
    np.testing.assert_array_equal(lanes[0].population.delta[:, 0], np.float32(rates))


# ---------------------------------------------------------------- the example of the package


def test_the_package_example_runs_and_asks_and_tells_like_generation(capsys):
    """The loop of evoloco/algorithms/__init__.py: it runs as printed; ask and tell are propose
    and accept (the same bits as `generation`); the stored objectives are those a fresh
    evaluation of the final population gives; the best f1 never drops (SPANN keeps its
    non-dominated set)."""
    code = al.__doc__.split("```python\n")[1].split("```")[0]
    scope = {}
    exec(compile(code, "evoloco/algorithms/__init__.py", "exec"), scope)
    lines = capsys.readouterr().out.splitlines()
    assert [int(line.split()[0]) for line in lines] == [0, 1, 2]
    best = [float(line.split()[1]) for line in lines]
    assert best == sorted(best)
    spann, state, evaluate = scope["spann"], scope["state"], scope["evaluate"]
    assert spann.ask == spann.propose and spann.tell == spann.accept
    objectives, _ = jax.jit(scope["evaluate"])(state.population)
    np.testing.assert_array_equal(objectives, state.objectives)
    pop = genome.init_population(jax.random.key(0), 8)
    again = spann.init(pop, jax.jit(evaluate)(pop)[0], jax.random.key(1))
    step = jax.jit(lambda s, k: al.generation(spann, s, k, evaluate))
    for g in range(3):
        again, _ = step(again, jax.random.fold_in(jax.random.key(2), g))
    assert_same_bits(again, state)
