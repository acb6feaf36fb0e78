"""impl="auto": the implementation it stands for, and the physics it runs."""

import jax
import numpy as np
import pytest

from evoloco import creature, genome, rollout


def test_auto_is_c_on_the_cpu():
    if jax.default_backend() != "cpu":
        pytest.skip("this machine computes on an accelerator")
    assert rollout.resolve_impl("auto") == "c"
    assert rollout.spec_from_options(impl="auto").impl == "c"
    assert rollout.concrete(creature.QuadrupedSpec(impl="warp")).impl == "warp"


def test_auto_runs_the_same_physics_as_what_it_stands_for():
    pop = genome.init_population(jax.random.key(3), 4)
    auto = rollout.evaluate(pop, 3, steps=10, impl="auto")
    chosen = rollout.evaluate(pop, 3, steps=10, impl=rollout.resolve_impl("auto"))
    # same program, same inputs: bit-identical
    np.testing.assert_array_equal(auto.distance, chosen.distance)


def test_physics_refuses_an_unresolved_spec():
    with pytest.raises(ValueError, match="concrete"):
        rollout.physics(creature.QuadrupedSpec(impl="auto"))


def test_unknown_impl_is_refused():
    with pytest.raises(ValueError, match="impl must be one of"):
        creature.QuadrupedSpec(impl="cuda")
