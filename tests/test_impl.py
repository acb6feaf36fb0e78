"""impl="auto": the implementation it stands for, and the physics it runs."""

import dataclasses

import jax
import numpy as np
import pytest

from evoloco import creature, genome, physics, rollout


def test_auto_is_c_on_the_cpu():
    if jax.default_backend() != "cpu":
        pytest.skip("this machine computes on an accelerator")
    assert physics.resolve("auto") == "c"
    engine = physics.prepare(creature.QuadrupedSpec(), physics.Settings(impl="auto"))
    assert engine.impl == engine.settings.impl == "c"
    assert physics.resolve("warp") == "warp"


def test_auto_runs_the_same_physics_as_what_it_stands_for():
    pop = genome.init_population(jax.random.key(3), 4)
    auto = rollout.evaluate(pop, 3, steps=10, impl="auto")
    chosen = rollout.evaluate(pop, 3, steps=10, impl=physics.resolve("auto"))
    # same program, same inputs: bit-identical
    np.testing.assert_array_equal(auto.distance, chosen.distance)


def test_an_engine_holds_what_it_was_prepared_from():
    spec = creature.QuadrupedSpec(substeps=2)
    engine = physics.prepare(spec, physics.Settings(impl="c", threads=1))
    assert engine.spec == spec and engine.backend is physics.BACKENDS["c"]
    assert engine.physics.model.substeps == 2 and engine.physics.model.threads == 1
    assert engine.physics.model.m is engine.host  # the stepper steps the engine's own model
    assert engine.batch is None  # the C home is one world, broadcast
    # its leaves are the home's arrays alone (the stepper is structure): jit takes it whole
    leaves = jax.tree.leaves(engine)
    assert len(leaves) == len(jax.tree.leaves(engine.physics.home)) == 5
    # evaluate and simulate keep one engine for every batch size of such a backend
    c = physics.Settings(impl="c")
    assert rollout.engine(spec, c, 5) is rollout.engine(spec, c, 7) is rollout.engine(spec, c)
    assert not physics.holds_batch(c)


def test_unknown_settings_are_refused():
    with pytest.raises(ValueError, match="impl must be one of"):
        physics.Settings(impl="cuda")
    with pytest.raises(ValueError, match="deterministic must be one of"):
        physics.Settings(deterministic="fast")
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="threads must be null or an integer"):
            physics.Settings(threads=bad)
    assert "impl" not in {f.name for f in dataclasses.fields(creature.QuadrupedSpec)}
    with pytest.raises(TypeError, match="unknown physics options"):
        rollout.evaluate(genome.init_population(jax.random.key(0), 2), 0, steps=2, imp="c")
