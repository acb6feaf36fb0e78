"""What the algorithm tests share (tests/test_algorithms*.py, test_evosax.py, test_baselines.py):
`brief_jit`, ZDT1 and a cheap network problem, compiled generations of them, brute-force
references of the selection, and the check that an algorithm's numeric options are runtime
params."""

import collections
import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np

from evoloco import algorithms as al
from evoloco import genome, programs
from evoloco.genome import Genome

KEY = jax.random.key(0)  # the init key (the DE family draws nothing at init)


def brief_jit(fn, **jit_options):
    """jax.jit(fn) compiled at XLA's backend level of a CPU run's algorithm programs
    (evoloco.programs.BRIEF_LEVEL: on the C physics a run compiles every program so): about half
    the compile time of the default level, the same program. For the tests' own programs of the
    algorithms, whose results they check against references, not against another level's bits."""
    return jax.jit(fn, compiler_options={programs.LEVEL: programs.BRIEF_LEVEL}, **jit_options)


def stack(trees):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


def unstack(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def zdt1(pop: Genome):
    """ZDT1 on the vector genome (N, 1, 30) -> objectives (N, 2), failed (N,) all False."""
    x = al.vector_of(pop)
    f1 = x[:, 0]
    g = 1.0 + 9.0 * jnp.mean(x[:, 1:], axis=1)
    return jnp.stack([f1, g * (1.0 - jnp.sqrt(f1 / g))], axis=1), jnp.zeros(f1.shape, bool)


# A cheap network problem: f1 continuous, f2 = sum(rho) integer. "conflict": more hidden units
# lower f1 (fronts of up to H + 1 = 5 points), and rows with omega[0, 0] > 1.5 fail (NaN).
# "aligned": no trade-off, so the first front is mostly one point and the at-least-3 rule works.
SIZES = dict(num_hidden=4, num_inputs=3, num_outputs=2)
CHEAP_POP = 30


def make_cheap(kind: str):
    """The cheap problem `kind` ("conflict" or "aligned"): population (N, ...) -> objectives
    (N, 2), failed (N,)."""
    sign = -0.3 if kind == "conflict" else 0.3

    def evaluate(pop: Genome):
        f1 = jnp.mean((pop.omega - 1.0) ** 2, axis=(1, 2)) + sign * jnp.sum(pop.rho, axis=1)
        if kind == "conflict":
            f1 = jnp.where(pop.omega[:, 0, 0] > 1.5, jnp.nan, f1)
        f2 = genome.num_active_hidden(pop)
        failed = jnp.any(pop.omega > 2.0, axis=(1, 2))
        return jnp.stack([f1, f2], axis=1), failed

    return evaluate


CHEAP = {kind: jax.jit(make_cheap(kind)) for kind in ("conflict", "aligned")}
cheap_population = jax.jit(lambda key: genome.init_population(key, CHEAP_POP, **SIZES))


def make(name: str, pop_size: int = CHEAP_POP, **options) -> al.Algorithm:
    entry = al.lookup(name)
    return entry.make(pop_size, entry.options(**options))


def cheap_state(name: str, kind: str, seed: int = 0, **options):
    pop = cheap_population(jax.random.key(seed))
    return make(name, **options).init(pop, CHEAP[kind](pop)[0], KEY)


def zeros_population(n: int) -> Genome:
    rows, hidden = 1 + SIZES["num_inputs"] + SIZES["num_hidden"], SIZES["num_hidden"]
    cols = hidden + SIZES["num_outputs"]
    return Genome(jnp.zeros((n, rows, cols)), jnp.zeros((n, hidden)), jnp.zeros(n), jnp.zeros(n))


TRACES = collections.Counter()


@functools.cache
def stepper(name: str, kind: str, **options):
    """One compiled generation of `name` (its options, default but `options`) on the cheap
    problem `kind`; counts traces. (state, key) -> (state, Info)."""
    algorithm, evaluate = make(name, **options), make_cheap(kind)

    def one_step(state, key):
        TRACES[name, kind] += 1
        return al.generation(algorithm, state, key, evaluate)

    return brief_jit(one_step)


# ---------------------------------------------------------------- brute-force references


def ref_ranks(obj):
    """Non-dominated sorting by peeling, NaN rows excluded (rank -1)."""
    valid = ~np.isnan(obj).any(axis=1)
    rank = np.full(len(obj), -1)
    r = 0
    while (valid & (rank < 0)).any():
        rest = np.flatnonzero(valid & (rank < 0))
        for i in rest:
            if not any(np.all(obj[j] <= obj[i]) and np.any(obj[j] < obj[i]) for j in rest):
                rank[i] = r
        r += 1
    return rank


def ref_survivors(obj, at_least=3):
    """First front, then whole following fronts until at least `at_least` (no thinning)."""
    rank = ref_ranks(obj)
    for last in range(rank.max() + 1):
        chosen = (rank >= 0) & (rank <= last)
        if chosen.sum() >= at_least:
            return chosen
    return rank >= 0


# ---------------------------------------------------------------- runtime hyperparameters


def assert_same_bits(got, want):
    """Every leaf of `got` has the dtype, shape and bytes of `want`'s."""
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def runs_through_one_program(algs, evolve, *args):
    """evolve(alg, *args, params) of each alg of `algs` (algorithms of one kind, their options
    apart), all through ONE compiled program (params traced: made for algs[0], traced once), each
    asserted to be bit for bit evolve(alg, *args) compiled alone (alg's params closed over as
    constants, the study's way). Every program compiles at BRIEF_LEVEL (`brief_jit`), the level
    a C run compiles its algorithms at. Returns the runs, in the order of `algs`."""
    assert len({type(alg.params) for alg in algs}) == 1

    def one_program(*args_then_params):
        return evolve(algs[0], *args_then_params)

    chex.clear_trace_counter()
    shared = brief_jit(chex.assert_max_traces(one_program, n=1))
    runs = []
    for alg in algs:
        alone = brief_jit(functools.partial(evolve, alg))(*args)
        runs.append(shared(*args, alg.params))
        assert_same_bits(runs[-1], alone)
    return runs
