"""The thesis quadruped (chapter 3.2, SPEC section 1) as a MuJoCo model.

Morphology (SI units; x forward, y left, z up):
- torso: box 4 x 2 x 1 cm, 1 g, free joint;
- four legs at the torso's corners, outside its sides: an upper limb (1 cm cube, 0.5 g) hinged at
  the torso's top edge, a lower limb (1 cm cube, 0.5 g) hinged below it. At the home pose (all
  joints 0) the legs hang straight down and the torso is 1 cm above the ground. Every hinge turns
  about the lateral y axis within [0, 1.57] rad; a positive angle swings the limb backward (the
  chapter fixes the range, not the axis or the sense: this is our choice).
- eight velocity servos, target in [-5, 5] rad/s, torque limited to `torque_limit`.
- sensors, in the order of Table 3.1: 8 joint angles (hips UBL, UFL, UBR, UFR, then knees LBL,
  LFL, LBR, LFR) and 4 touch sensors on the lower limbs (LBL, LFL, LBR, LFR), raw normal force;
  the controller sees touch as `value > 0`.
- collisions: every limb and the torso collide with the floor; limbs do not collide with each
  other or with the torso unless `self_collision=True` (a documented departure: the legs sit
  outside the torso and swing in parallel planes, so they can only meet at extreme poses).

Physics defaults were chosen by measurement (docs/physics.md): implicitfast integration (the
servos' velocity gain is integrated implicitly, so a stiff gain on a 0.5 g limb stays stable),
Newton solver, and contact softness scaled to a centimetre-sized creature.
"""

import dataclasses

import mujoco
import numpy as np

JOINT_NAMES = ("UBL", "UFL", "UBR", "UFR", "LBL", "LFL", "LBR", "LFR")
FOOT_NAMES = ("LBL", "LFL", "LBR", "LFR")
# the codes' letters in words: (U)pper/(L)ower, (B)ack/(F)ront, (L)eft/(R)ight
CODE_WORDS = (
    {"U": "upper", "L": "lower"},
    {"B": "back", "F": "front"},
    {"L": "left", "R": "right"},
)
LEG_SIGNS = {"BL": (-1, 1), "FL": (1, 1), "BR": (-1, -1), "FR": (1, -1)}  # (x sign, y sign)
INTEGRATORS = ("euler", "implicit", "implicitfast", "rk4")
SOLVERS = ("newton", "cg", "pgs")
CONES = ("pyramidal", "elliptic")
_MJCF_NAMES = {
    "euler": "Euler",
    "implicit": "implicit",
    "implicitfast": "implicitfast",
    "rk4": "RK4",
    "newton": "Newton",
    "cg": "CG",
    "pgs": "PGS",
}


def limb_name(code: str) -> str:
    """A joint or limb code in words: 'UBL' -> 'upper back left', 'LFR' -> 'lower front right'."""
    if len(code) != 3 or any(c not in words for c, words in zip(code, CODE_WORDS, strict=True)):
        raise ValueError(f"{code!r} is not a limb code (one of {', '.join(JOINT_NAMES)})")
    return " ".join(words[c] for c, words in zip(code, CODE_WORDS, strict=True))


@dataclasses.dataclass(frozen=True)
class QuadrupedSpec:
    """Morphology and simulation options of the quadruped. Defaults follow SPEC section 1. Which
    backend simulates it, and how, is evoloco.physics.Settings (a config's `physics:`)."""

    # morphology (chapter 3.2)
    torso_size: tuple[float, float, float] = (0.04, 0.02, 0.01)  # full extents, m
    torso_mass: float = 0.001  # kg
    limb_size: float = 0.01  # edge of each cubic limb, m
    limb_mass: float = 0.0005  # kg
    joint_range: tuple[float, float] = (0.0, 1.57)  # rad
    # actuation
    max_speed: float = 5.0  # |target joint velocity|, rad/s
    servo_gain: float = 2e-4  # kv of the velocity servos, N m s / rad (saturates at 10 rad/s error)
    torque_limit: float = 2e-3  # N m (about 4x the torque that lifts the whole body on one leg)
    joint_damping: float = 0.0  # N m s / rad
    # reflected rotor inertia of each servo, kg m^2 (a 1e-10 kg m^2 micro-motor rotor behind a
    # 100:1 gearbox); without it a 0.5 g limb under a 2 mN m servo is too stiff to integrate
    armature: float = 1e-6
    # contact
    friction: float = 1.0  # sliding friction coefficient between limbs and floor
    contact_timeconst: float = 0.01  # s, solref[0] of every contact
    contact_dampratio: float = 1.0
    self_collision: bool = False
    # simulation
    timestep: float = 0.005  # s
    substeps: int = 4  # physics steps per control step
    integrator: str = "implicitfast"
    solver: str = "newton"
    iterations: int = 20
    ls_iterations: int = 10
    tolerance: float = 1e-8
    cone: str = "pyramidal"

    def __post_init__(self):
        positive = (
            "torso_mass limb_size limb_mass max_speed servo_gain torque_limit friction "
            "contact_timeconst contact_dampratio timestep"
        ).split()
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if len(self.torso_size) != 3 or min(self.torso_size) <= 0:
            raise ValueError(f"torso_size must be 3 positive lengths, got {self.torso_size!r}")
        lo, hi = self.joint_range
        if not lo < hi:
            raise ValueError(f"joint_range must be (low, high) with low < high, got {(lo, hi)}")
        for name in ("substeps", "iterations", "ls_iterations"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if self.joint_damping < 0 or self.armature < 0 or self.tolerance < 0:
            raise ValueError("joint_damping, armature and tolerance must be >= 0")
        for name, allowed in (
            ("integrator", INTEGRATORS),
            ("solver", SOLVERS),
            ("cone", CONES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")

    @property
    def control_dt(self) -> float:
        """Seconds of simulated time per control step."""
        return self.timestep * self.substeps

    @property
    def home_height(self) -> float:
        """Torso centre height at the home pose: legs straight down, feet on the ground."""
        return 2 * self.limb_size - self.torso_size[2] / 2


def _leg_xml(spec: QuadrupedSpec, code: str) -> str:
    sx, sy = LEG_SIGNS[code]
    half_x, half_y, half_z = (s / 2 for s in spec.torso_size)
    e = spec.limb_size / 2
    hip = (sx * (half_x - e), sy * (half_y + e), half_z)
    affinity = 3 if spec.self_collision else 1
    limb = (
        f'type="box" size="{e} {e} {e}" pos="0 0 {-e}" mass="{spec.limb_mass}" '
        f'contype="2" conaffinity="{affinity}"'
    )
    joint = f'type="hinge" axis="0 1 0" range="{spec.joint_range[0]} {spec.joint_range[1]}"'
    return f"""
      <body name="U{code}" pos="{hip[0]} {hip[1]} {hip[2]}">
        <joint name="U{code}" {joint}/>
        <geom name="U{code}" {limb} rgba="0.85 0.55 0.2 1"/>
        <body name="L{code}" pos="0 0 {-2 * e}">
          <joint name="L{code}" {joint}/>
          <geom name="L{code}" {limb} rgba="0.6 0.35 0.15 1"/>
          <site name="L{code}_touch" type="box" size="{1.2 * e} {1.2 * e} {1.2 * e}"
                pos="0 0 {-e}" rgba="0 0 0 0"/>
        </body>
      </body>"""


def model_xml(spec: QuadrupedSpec | None = None) -> str:
    """MJCF text of the quadruped and its floor."""
    spec = spec or QuadrupedSpec()
    half = " ".join(str(s / 2) for s in spec.torso_size)
    torso_affinity = 3 if spec.self_collision else 1
    legs = "".join(_leg_xml(spec, code) for code in ("BL", "FL", "BR", "FR"))
    actuators = "\n".join(
        f'    <velocity name="{j}" joint="{j}" kv="{spec.servo_gain}" ctrllimited="true" '
        f'ctrlrange="{-spec.max_speed} {spec.max_speed}" forcelimited="true" '
        f'forcerange="{-spec.torque_limit} {spec.torque_limit}"/>'
        for j in JOINT_NAMES
    )
    sensors = "\n".join(f'    <jointpos name="{j}" joint="{j}"/>' for j in JOINT_NAMES) + "\n"
    sensors += "\n".join(f'    <touch name="touch_{f}" site="{f}_touch"/>' for f in FOOT_NAMES)
    nq = 7 + len(JOINT_NAMES)
    home = f"0 0 {spec.home_height} 1 0 0 0 " + " ".join(["0"] * (nq - 7))
    return f"""<mujoco model="teo_quadruped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{spec.timestep}" integrator="{_MJCF_NAMES[spec.integrator]}"
          solver="{_MJCF_NAMES[spec.solver]}"
          iterations="{spec.iterations}" ls_iterations="{spec.ls_iterations}"
          tolerance="{spec.tolerance}" cone="{spec.cone}"/>
  <default>
    <joint damping="{spec.joint_damping}" armature="{spec.armature}"/>
    <geom friction="{spec.friction} 0.005 0.0001"
          solref="{spec.contact_timeconst} {spec.contact_dampratio}"/>
  </default>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="1"
          rgba="0.75 0.8 0.85 1"/>
    <body name="torso" pos="0 0 {spec.home_height}">
      <freejoint name="root"/>
      <geom name="torso" type="box" size="{half}" mass="{spec.torso_mass}" contype="2"
            conaffinity="{torso_affinity}" rgba="0.3 0.45 0.7 1"/>
      <camera name="track" mode="trackcom" pos="0 -0.2 0.1" xyaxes="1 0 0 0 0.45 0.9"/>
{legs}
    </body>
  </worldbody>
  <actuator>
{actuators}
  </actuator>
  <sensor>
{sensors}
  </sensor>
  <keyframe>
    <key name="home" qpos="{home}"/>
  </keyframe>
</mujoco>
"""


def build_model(spec: QuadrupedSpec | None = None) -> mujoco.MjModel:
    """Compile the quadruped (host side). Names, actuator and sensor order per SPEC section 1."""
    return mujoco.MjModel.from_xml_string(model_xml(spec))


def joint_qpos_indices(model: mujoco.MjModel) -> np.ndarray:
    """qpos addresses of the 8 hinges in sensor order x1..x8, int (8,)."""
    return np.array([model.jnt_qposadr[model.joint(j).id] for j in JOINT_NAMES])


def joint_dof_indices(model: mujoco.MjModel) -> np.ndarray:
    """qvel addresses of the 8 hinges in sensor order, int (8,)."""
    return np.array([model.jnt_dofadr[model.joint(j).id] for j in JOINT_NAMES])
