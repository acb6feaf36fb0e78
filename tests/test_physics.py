"""The quadruped behaves like a physical object, and MJX is the same physics as MuJoCo in C.

Numbers behind the defaults are in docs/physics.md; these tests hold the SPEC section 1 checks.
"""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import scipy.stats
from mujoco import mjx

from evoloco import creature, genome, physics, rollout
from tests.reference import c_distances, c_episode

STEPS = 100  # every MJX call in this file shares one compiled shape
N = 16
SPEC = creature.QuadrupedSpec()
IMPL = "jax"  # MJX; impl "c" is C itself (tests/test_mujoco_c.py)


def _engine() -> physics.Engine:
    return rollout.engine(SPEC, physics.Settings(impl=IMPL))  # the one evaluate uses, kept


@pytest.fixture(scope="module")
def model():
    """The host model the engine is built from (physics.prepare's creature.build_model), without
    the engine: the C tests need no MJX model on the device (whose home compiles for seconds)."""
    return creature.build_model(SPEC)


def _zero_genome():
    g = genome.init(jax.random.key(0))
    return g._replace(omega=jnp.zeros_like(g.omega))  # y = 0.5: every servo target is 0 rad/s


def _stack(genomes):
    return jax.tree.map(lambda *x: jnp.stack(x), *genomes)


def _from_home(qpos):
    engine = _engine()
    phys = engine.physics
    with jax.numpy_dtype_promotion("standard"):  # MJX itself is not strict-promotion clean
        home = jax.jit(mjx.forward)(
            phys.model, phys.home.replace(qpos=jnp.asarray(qpos, jnp.float32))
        )
    return dataclasses.replace(engine, physics=physics.Physics(phys.model, home))


def test_model_names_and_order(model):
    for i, name in enumerate(creature.JOINT_NAMES):
        assert model.actuator(i).name == name
        assert model.actuator_trnid[i, 0] == model.joint(name).id
        assert model.sensor_type[i] == mujoco.mjtSensor.mjSENS_JOINTPOS
        assert model.sensor_objid[i] == model.joint(name).id
        assert model.body(name).mass[0] == pytest.approx(SPEC.limb_mass)
        lo, hi = model.jnt_range[model.joint(name).id]
        assert (lo, hi) == pytest.approx((0.0, 1.57))
    assert model.body("torso").mass[0] == pytest.approx(SPEC.torso_mass)
    assert model.nsensordata == 12
    for i, foot in enumerate(creature.FOOT_NAMES):
        assert model.sensor_type[8 + i] == mujoco.mjtSensor.mjSENS_TOUCH
        assert model.site_bodyid[model.sensor_objid[8 + i]] == model.body(foot).id
    np.testing.assert_allclose(model.geom("torso").size, [0.02, 0.01, 0.005])
    np.testing.assert_allclose(model.geom("UFL").size, [0.005] * 3)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home") == 0
    assert np.all(model.actuator_forcerange[:, 1] == SPEC.torque_limit)


def test_dropped_comes_to_rest_in_c(model):
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    d.qpos[2] += 0.02
    for _ in range(int(round(2.0 / model.opt.timestep))):
        mujoco.mj_step(model, d)
    assert np.linalg.norm(d.qvel[:3]) < 1e-3
    assert d.qpos[2] == pytest.approx(SPEC.home_height, abs=1e-3)  # standing on its feet
    assert np.all(d.sensordata[8:12] > 0)  # all four feet touch


def test_zero_commands_do_not_drift_in_c(model):
    qpos, *_ = c_episode(model, np.zeros((28, 23)), np.zeros(15), 0, 500, SPEC.substeps)
    assert np.linalg.norm(qpos[-1, :2] - qpos[0, :2]) < 1e-3
    assert np.abs(qpos[-1, 7:]).max() < 1e-3


def test_extreme_weights_stay_physical_in_c(model):
    rng = np.random.default_rng(0)
    for _ in range(6):
        omega, rho = 20 * rng.normal(size=(28, 23)), (rng.random(15) < 0.5).astype(float)
        qpos, _, zmin, zmax, finite = c_episode(model, omega, rho, 3, 500, SPEC.substeps)
        assert finite
        assert zmin > 0.0  # the torso centre never goes below the floor (half height 5 mm)
        assert zmax < 0.05  # no flight: never more than ~3x standing height


@pytest.fixture(scope="module")
def random_population():
    return genome.init_population(jax.random.key(1), N)


@pytest.fixture(scope="module")
def mjx_fitness(random_population):
    return rollout.evaluate(random_population, 3, steps=STEPS, impl=IMPL)


def test_mjx_distances_rank_like_c(model, random_population, mjx_fitness):
    c_distance = c_distances(model, random_population, 3, STEPS, SPEC.substeps)
    rho = scipy.stats.spearmanr(mjx_fitness.distance, c_distance).statistic
    assert rho >= 0.9, (rho, mjx_fitness.distance, c_distance)


def test_mjx_matches_c_before_contact(model, random_population):
    qpos0 = model.key_qpos[0].copy()
    qpos0[2] = 25.0  # 2 s of free fall: 19.6 m, never touching the floor
    g = jax.tree.map(lambda x: x[3], random_population)
    traj = rollout.trajectory(_from_home(qpos0), g, jnp.int32(3), STEPS)
    assert not np.any(np.asarray(traj.sensors)[:, 8:])
    qpos_c, *_ = c_episode(
        model, None, np.zeros(15), 3, STEPS, 4, qpos0=qpos0, ctrl=np.asarray(traj.ctrl, float)
    )
    np.testing.assert_allclose(np.asarray(traj.qpos)[:, 7:], qpos_c[:, 7:], atol=1e-4)
    assert np.ptp(qpos_c[:, 7:]) > 0.5  # the joints really moved


def test_mjx_drop_comes_to_rest(model):
    qpos0 = model.key_qpos[0].copy()
    qpos0[2] += 0.02
    traj = rollout.trajectory(_from_home(qpos0), _zero_genome(), jnp.int32(0), STEPS)
    velocity = (np.asarray(traj.qpos[-1, :3]) - np.asarray(traj.qpos[-2, :3])) / SPEC.control_dt
    assert np.linalg.norm(velocity) < 1e-3
    assert float(traj.qpos[-1, 2]) == pytest.approx(SPEC.home_height, abs=1e-3)


def test_mjx_extreme_weights_zero_commands(random_population):
    scaled = random_population._replace(omega=20 * random_population.omega)
    zero = _stack([_zero_genome()] * N)
    f_scaled = rollout.evaluate(scaled, jnp.arange(N) % 4, steps=STEPS, impl=IMPL)
    f_zero = rollout.evaluate(zero, 0, steps=STEPS, impl=IMPL)
    assert not np.any(f_scaled.failed)
    assert np.all(np.isfinite(f_scaled.distance))
    assert np.all(f_scaled.distance < 0.2)  # 2 s at most 10 cm/s: no launch
    assert np.all(np.asarray(f_zero.distance) < 1e-3)


def test_hand_made_gait_walks_several_body_lengths(model):
    """A bounding gait (front and back pairs in antiphase) under angle feedback, in plain C."""
    freq, knee_lag, amp_hip, amp_knee, off_hip, off_knee = 3.593, -0.131, 0.743, 0.576, 0.215, 0.05
    phase = 2 * np.pi * np.array([0.0, 0.5, 0.0, 0.5])  # BL, FL, BR, FR
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    mujoco.mj_forward(model, d)
    for t in range(500):
        ph = 2 * np.pi * freq * t * SPEC.control_dt + phase
        target = np.concatenate(
            [off_hip + amp_hip * np.sin(ph), off_knee + amp_knee * np.sin(ph + knee_lag)]
        )
        d.ctrl[:] = np.clip(20 * (target - d.qpos[7:]), -5, 5)
        for _ in range(SPEC.substeps):
            mujoco.mj_step(model, d)
    body_length = SPEC.torso_size[0]
    assert np.linalg.norm(d.qpos[:2]) > 3 * body_length


def test_stages_this_creature_does_not_use_change_nothing_in_c(model):
    # the disable flags of benchmarks/step_breakdown.py's "no_op_stages_off" variant (issue 19):
    # no joint springs or dampers, no friction loss, no equality constraints in this model, so
    # skipping those stages leaves every step of C MuJoCo bit for bit the same
    assert not model.jnt_stiffness.any() and not model.dof_damping.any()
    assert not model.dof_frictionloss.any() and model.neq == 0
    flags = model.opt.disableflags
    for bit in ("SPRING", "DAMPER", "FRICTIONLOSS", "EQUALITY"):
        flags |= getattr(mujoco.mjtDisableBit, f"mjDSBL_{bit}")
    lean = creature.build_model()
    lean.opt.disableflags = flags
    runs = []
    for m in (model, lean):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        commands = np.random.default_rng(5).uniform(-5.0, 5.0, (200, m.nu))
        for u in commands:
            d.ctrl[:] = u
            for _ in range(4):
                mujoco.mj_step(m, d)
        runs.append((d.qpos.copy(), d.qvel.copy(), d.ncon))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert np.linalg.norm(runs[0][0][:2] - model.key_qpos[0][:2]) > 1e-3  # it moved
