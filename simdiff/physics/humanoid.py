"""The simulated humanoid, built as MJCF by code for each motion, so its 22 body origins are the 22 joints.

Skeleton. Body i sits at joint i. Rest pose = the template skeleton's standing pose (its bone directions,
facing forward, left/right symmetrised; limbs straight down; the rigid pelvis and thorax shaped as the clip's
own, measured in their own frames) times bone lengths measured from the input (median over frames, left and
right averaged), so inverse kinematics can reach every joint exactly. The foot bone (ankle -> foot joint) points
straight ahead, pitched down by the angle measured on the clip's stance frames (template: 23 deg); the box foot is
built flat in that rest pose, so a sole that is flat in the data is flat in the simulator.

Body. Capsule limbs, a box per foot (friction from the environment, default 1), sphere head and hands.
Masses follow Winter's segment mass fractions (D. A. Winter, *Biomechanics and Motor Control of Human Movement*,
4th ed. 2009, table 4.1: hand 0.006, forearm 0.016, upper arm 0.028, foot 0.0145, shank 0.0465, thigh 0.100,
head and neck 0.081, thorax 0.216, abdomen 0.139, pelvis 0.142 of body mass) with 72 kg at the template's size
(the humenv anchor, 71.8 kg), scaled isometrically (mass ~ size^3) with the measured skeleton.
Self-collisions: only between the two lower legs and feet (stops the feet passing through each other); everything
collides with the floor.

Joints. A free root; 3 hinges (abduction x, flexion y, twist z, MuJoCo frame: x forward, y left, z up) per joint
with human limits, except knees and elbows (1 flexion hinge); leaves (feet, head, wrists) carry no joint.
Position servos on every hinge; gains below (tuned at template size and Earth gravity, see docs/physics.md):
kp scales with size^4 (torque ~ mass x length) and kp and the torque limits with max(1, |g| / 9.81).
The integrator is MuJoCo's "discrete" one (implicit in position: position servos are unconditionally stable).
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import mujoco
import numpy as np

from simdiff.physics.environment import Environment
from simdiff.physics.frames import to_mujoco
from simdiff.skeleton import (JOINT_NAMES, LEFT_RIGHT_PAIRS, NUM_JOINTS, PARENTS, TEMPLATE_BONE_LENGTHS,
                              TEMPLATE_JOINTS, bone_lengths, children)

TEMPLATE_MASS = 72.0  # kg at template size (humenv's 71.8 kg anchor)

#: Winter (2009) segment mass fractions, assigned to the body that carries each segment's geometry.
MASS_FRACTION = {
    "pelvis": 0.142, "left_hip": 0.100, "right_hip": 0.100, "spine1": 0.0695, "left_knee": 0.0465,
    "right_knee": 0.0465, "spine2": 0.0695, "left_ankle": 0.0145, "right_ankle": 0.0145, "spine3": 0.196,
    "neck": 0.020, "left_collar": 0.010, "right_collar": 0.010, "head": 0.061, "left_shoulder": 0.028,
    "right_shoulder": 0.028, "left_elbow": 0.016, "right_elbow": 0.016, "left_wrist": 0.006, "right_wrist": 0.006,
}
assert abs(sum(MASS_FRACTION.values()) - 1.0) < 1e-9

#: Capsule radius (m, template size) of the segment each body carries.
RADIUS = {"pelvis": 0.09, "hip": 0.065, "knee": 0.05, "spine1": 0.085, "spine2": 0.09, "spine3": 0.1, "neck": 0.05,
          "collar": 0.05, "head": 0.1, "shoulder": 0.045, "elbow": 0.038, "wrist": 0.04}
FOOT_WIDTH = 0.09
FOOT_THICKNESS = 0.06
HEEL = 0.055  # sole extends this far behind the ankle (template size)
TOE_MARGIN = 0.02  # and this far past the foot joint

#: Servo gains per joint group at template size and Earth gravity: (kp N·m/rad, kv N·m·s/rad, torque limit N·m).
#: Legs and spine must hold a ~72 kg inverted pendulum (m g h ~ 635 N·m/rad across the two ankles).
GAINS = {
    "hip": (1000.0, 60.0, 500.0), "knee": (1000.0, 60.0, 500.0), "ankle": (1000.0, 50.0, 400.0),
    "spine": (1000.0, 80.0, 500.0), "neck": (150.0, 15.0, 100.0), "collar": (300.0, 30.0, 150.0),
    "shoulder": (200.0, 20.0, 150.0), "elbow": (150.0, 15.0, 100.0),
}
DAMPING = 1.0  # passive joint damping, N·m·s/rad
ARMATURE = 0.02  # rotor inertia added to every hinge, kg·m^2: regularises light distal joints

#: Hinge limits in degrees for (x abduction/roll, y flexion/pitch, z twist); None = no hinge on that axis.
#: Signs are for the left side; the right side mirrors x and z.  Knee flexion is +y, elbow flexion -y,
#: hip and shoulder flexion (limb forward) -y, ankle plantarflexion (toes down) +y.
LIMITS = {
    "hip": ((-30, 80), (-130, 40), (-50, 50)),
    "knee": (None, (-3, 155), None),
    "ankle": ((-40, 40), (-40, 60), (-45, 45)),
    "spine": ((-30, 30), (-35, 60), (-40, 40)),
    "neck": ((-45, 45), (-50, 70), (-80, 80)),
    "collar": ((-30, 30), (-30, 30), (-30, 30)),
    "shoulder": ((-90, 180), (-200, 90), (-120, 120)),
    "elbow": (None, (-160, 10), None),
}

_FEET = {7: 10, 8: 11}  # ankle -> foot joint
_LIMB_BONES = (4, 5, 7, 8, 18, 19, 20, 21)  # thigh, shank, upper arm, forearm: hang straight down at rest


def _group(name: str) -> str | None:
    for key in ("hip", "knee", "ankle", "collar", "shoulder", "elbow", "wrist"):
        if name.endswith(key):
            return key
    if name.startswith("spine"):
        return "spine"
    return name if name in ("neck",) else None


def template_foot_pitch() -> float:
    """Downward pitch (rad) of the ankle -> foot bone in the template skeleton, left and right averaged."""
    drops = [TEMPLATE_JOINTS[a, 1] - TEMPLATE_JOINTS[f, 1] for a, f in _FEET.items()]
    return float(np.arcsin(np.mean(drops) / np.mean([TEMPLATE_BONE_LENGTHS[f] for f in _FEET.values()])))


def _branch_directions(joints: np.ndarray, centre: int, left: int, right: int, kids: Sequence[int]) -> np.ndarray:
    """Median directions (canonical axes) of the bones leaving a rigid branching segment (pelvis or thorax).

    The segment's own frame per frame (valid upside down, in a cartwheel): lateral = left child - right child,
    up = the first child in ``kids`` (the spine or neck) made orthogonal to it, forward = lateral x up.
    """
    lateral = joints[:, left] - joints[:, right]
    lateral /= np.maximum(np.linalg.norm(lateral, axis=-1, keepdims=True), 1e-9)
    up = joints[:, kids[0]] - joints[:, centre]
    up -= np.sum(up * lateral, axis=-1, keepdims=True) * lateral
    up /= np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
    forward = np.cross(lateral, up)
    rot = np.stack([lateral, up, forward], axis=1)  # (T, 3, 3): rows are the canonical axes
    bones = joints[:, list(kids)] - joints[:, [centre]]
    local = np.einsum("tij,tkj->tki", rot, bones)
    local /= np.maximum(np.linalg.norm(local, axis=-1, keepdims=True), 1e-9)
    return np.median(local, axis=0)


@dataclasses.dataclass(frozen=True)
class BodyMeasure:
    """What the humanoid takes from a motion: bone lengths (22,), rest bone directions (22, 3) in the canonical
    frame (X left, Y up, Z forward), the foot pitch (rad) and the size ratio to the template."""

    lengths: np.ndarray
    directions: np.ndarray
    foot_pitch: float
    scale: float

    @classmethod
    def template(cls) -> "BodyMeasure":
        return cls(np.array(TEMPLATE_BONE_LENGTHS), template_directions(), template_foot_pitch(), 1.0)

    @classmethod
    def from_joints(cls, joints: np.ndarray, stance: np.ndarray | None = None) -> "BodyMeasure":
        """Measure from (T, 22, 3) joints (Y up); ``stance`` (T, 2) marks frames with the left/right foot down.

        Chain bones keep the template's directions (their hinges absorb any difference); the bones leaving the
        two rigid branching segments (pelvis -> hips and spine, thorax -> neck and collars) take the clip's own
        median directions, since no hinge can bend a rigid segment into another shape.
        """
        joints = np.asarray(joints, dtype=np.float64)
        per_frame = bone_lengths(joints)  # (T, 22)
        lengths = np.median(per_frame, axis=0)
        for a, b in LEFT_RIGHT_PAIRS:
            lengths[a] = lengths[b] = 0.5 * (lengths[a] + lengths[b])
        directions = template_directions()
        directions[[3, 1, 2]] = _branch_directions(joints, 0, 1, 2, (3, 1, 2))
        directions[[12, 13, 14]] = _branch_directions(joints, 9, 13, 14, (12, 13, 14))
        directions = _symmetric(directions)
        pitches = []
        for side, (ankle, foot) in enumerate(_FEET.items()):
            drop = np.clip((joints[:, ankle, 1] - joints[:, foot, 1]) / np.maximum(per_frame[:, foot], 1e-6), -1, 1)
            mask = stance[:, side] if stance is not None and stance[:, side].any() else slice(None)
            pitches.append(np.median(np.arcsin(drop[mask])))
        pitch = float(np.clip(np.mean(pitches), np.radians(0.0), np.radians(60.0)))
        chain = (1, 4, 7, 3, 6, 9, 12, 15)  # leg plus spine: a height proxy
        scale = float(lengths[list(chain)].sum() / TEMPLATE_BONE_LENGTHS[list(chain)].sum())
        return cls(lengths, directions, pitch, scale)


@dataclasses.dataclass(frozen=True, eq=False)
class Humanoid:
    """A compiled humanoid: the MuJoCo model, its MJCF text, and index maps into it."""

    model: mujoco.MjModel
    xml: str
    measure: BodyMeasure
    body_ids: np.ndarray  # (22,) MuJoCo body id of joint i
    actuator_dofs: np.ndarray  # (nu,) dof index driven by each actuator
    actuator_qpos: np.ndarray  # (nu,) qpos index of each actuator's hinge
    kp: np.ndarray  # (nu,) position gain of each actuator
    kv: np.ndarray  # (nu,) velocity gain of each actuator
    mass: float  # total kg

    @property
    def nu(self) -> int:
        return int(self.model.nu)


def template_directions() -> np.ndarray:
    """(22, 3) unit bone directions of the template's standing pose, canonical facing, left/right symmetric.

    HumanML3D's raw offsets are an IK convention (collar -> shoulder points down, neck -> head forward), not a pose
    a body stands in; joint limits only make sense around a natural pose, so the rest pose is the template's own.
    """
    joints = TEMPLATE_JOINTS
    across = (joints[2] - joints[1]) + (joints[17] - joints[16])
    forward = np.cross([0.0, 1.0, 0.0], across)
    forward /= np.linalg.norm(forward)
    rot = np.stack([np.cross([0.0, 1.0, 0.0], forward), [0.0, 1.0, 0.0], forward])  # rows: canonical x, y, z
    dirs = np.zeros((NUM_JOINTS, 3))
    dirs[1:] = (joints[1:] - joints[list(PARENTS[1:])]) @ rot.T
    dirs[1:] /= np.linalg.norm(dirs[1:], axis=-1, keepdims=True)
    return _symmetric(dirs)


def _symmetric(dirs: np.ndarray) -> np.ndarray:
    """Average each left/right pair of bone directions (mirrored) and put the spine in the symmetry plane."""
    dirs = np.array(dirs, dtype=np.float64)
    mirror = np.array([-1.0, 1.0, 1.0])
    for a, b in LEFT_RIGHT_PAIRS:
        dirs[a] = 0.5 * (dirs[a] + dirs[b] * mirror)
        dirs[b] = dirs[a] * mirror
    for i in (3, 6, 9, 12, 15):
        dirs[i, 0] = 0.0
    dirs[1:] /= np.linalg.norm(dirs[1:], axis=-1, keepdims=True)
    return dirs


def _rest_offsets(measure: BodyMeasure) -> np.ndarray:
    """(22, 3) offset of each body from its parent in the rest pose, MuJoCo frame."""
    directions = to_mujoco(measure.directions)
    pitch = measure.foot_pitch
    for foot in _FEET.values():
        directions[foot] = [np.cos(pitch), 0.0, -np.sin(pitch)]  # straight ahead, pitched as measured
    return directions * measure.lengths[:, None]


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{v:.5g}" for v in values)


def _hinges(name: str, group: str, indent: str) -> list[str]:
    mirror = name.startswith("right")
    lines = []
    for axis, limits in zip("xyz", LIMITS[group]):
        if limits is None:
            continue
        lo, hi = limits
        if mirror and axis in "xz":
            lo, hi = -hi, -lo
        vec = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}[axis]
        lines.append(f'{indent}<joint name="{name}_{axis}" axis="{vec}" range="{lo} {hi}"/>')
    return lines


def _geoms(i: int, offsets: np.ndarray, measure: BodyMeasure, mass: float, indent: str) -> list[str]:
    name, s = JOINT_NAMES[i], measure.scale
    m = MASS_FRACTION.get(name, 0.0) * mass
    group = _group(name) or name
    out = []
    if name == "pelvis":
        left, right = offsets[1], offsets[2]
        out.append(f'{indent}<geom name="pelvis" type="capsule" size="{RADIUS["pelvis"] * s:.4g}" '
                   f'fromto="{_fmt(0.6 * left)} {_fmt(0.6 * right)}" mass="{m:.4g}"/>')
    elif i in _FEET:
        foot = _FEET[i]
        toe = offsets[foot]
        sole = toe[2]
        length = HEEL * s + toe[0] + TOE_MARGIN * s
        centre = [toe[0] + TOE_MARGIN * s - 0.5 * length, toe[1] * 0.0, sole + 0.5 * FOOT_THICKNESS * s]
        cls = "left_leg" if name.startswith("left") else "right_leg"
        out.append(f'{indent}<geom name="{name}_foot" class="{cls}" type="box" pos="{_fmt(centre)}" '
                   f'size="{0.5 * length:.4g} {0.5 * FOOT_WIDTH * s:.4g} {0.5 * FOOT_THICKNESS * s:.4g}" '
                   f'mass="{m:.4g}"/>')
    elif name == "head":
        out.append(f'{indent}<geom name="head" type="sphere" size="{RADIUS["head"] * s:.4g}" '
                   f'pos="0.02 0 0.02" mass="{m:.4g}"/>')
    elif group == "wrist":
        out.append(f'{indent}<geom name="{name}_hand" type="sphere" size="{RADIUS["wrist"] * s:.4g}" '
                   f'pos="0 0 {-0.06 * s:.4g}" mass="{m:.4g}"/>')
    elif m > 0:
        kids = [c for c in children(i) if c not in (13, 14)] or list(children(i))
        child = kids[0]
        radius = RADIUS.get(name, RADIUS.get(group, 0.05)) * s
        cls = ""
        if group == "knee":
            cls = ' class="left_leg"' if name.startswith("left") else ' class="right_leg"'
        tip = offsets[child]
        # Shorten by the radius at the joint ends so neighbouring capsules do not overlap the joint.
        length = np.linalg.norm(tip)
        start = tip * min(0.5, radius / max(length, 1e-6)) if group in ("hip", "knee", "shoulder", "elbow") else tip * 0
        out.append(f'{indent}<geom name="{name}" type="capsule"{cls} size="{radius:.4g}" '
                   f'fromto="{_fmt(start)} {_fmt(tip)}" mass="{m:.4g}"/>')
    return out


def _body_xml(i: int, offsets: np.ndarray, measure: BodyMeasure, mass: float, depth: int) -> list[str]:
    name = JOINT_NAMES[i]
    ind = "  " * depth
    pos = np.zeros(3) if i == 0 else offsets[i]
    if i == 0:
        pos = np.array([0.0, 0.0, 1.0])
    lines = [f'{ind}<body name="{name}" pos="{_fmt(pos)}">']
    if i == 0:
        lines.append(f'{ind}  <freejoint name="root"/>')
    elif children(i):
        lines += _hinges(name, _group(name), ind + "  ")
    lines += _geoms(i, offsets, measure, mass, ind + "  ")
    for child in children(i):
        lines += _body_xml(child, offsets, measure, mass, depth + 1)
    lines.append(f"{ind}</body>")
    return lines


def _actuators(model_joints: list[str], measure: BodyMeasure, env: Environment) -> list[str]:
    size = measure.scale ** 4
    gscale = max(1.0, env.gravity_ratio)
    lines = []
    for joint in model_joints:
        group = _group(joint.rsplit("_", 1)[0])
        kp, kv, limit = GAINS[group]
        kp, kv, limit = kp * size * gscale, kv * size * np.sqrt(gscale), limit * size * gscale
        lines.append(f'    <position name="{joint}" joint="{joint}" kp="{kp:.5g}" kv="{kv:.5g}" '
                     f'forcelimited="true" forcerange="{-limit:.5g} {limit:.5g}"/>')
    return lines


def build_humanoid(measure: BodyMeasure | None = None, env: Environment | None = None) -> Humanoid:
    """Compile the humanoid for ``measure`` (template body when None) under ``env`` (Earth when None)."""
    measure = measure or BodyMeasure.template()
    env = env or Environment()
    mass = TEMPLATE_MASS * measure.scale ** 3
    offsets = _rest_offsets(measure)
    bodies = _body_xml(0, offsets, measure, mass, 2)
    joints = [line.split('"')[1] for line in bodies if line.strip().startswith("<joint ")]
    xml = "\n".join([
        '<mujoco model="simdiff_humanoid">',
        f'  <option timestep="{env.timestep:.8g}" integrator="discrete" iterations="20" ls_iterations="10" '
        f'gravity="0 0 {env.gravity:.6g}"/>',
        "  <default>",
        f'    <geom contype="2" conaffinity="1" condim="3" friction="{env.friction:.4g} 0.005 0.0001"/>',
        f'    <joint type="hinge" damping="{DAMPING}" armature="{ARMATURE}" limited="true"/>',
        '    <default class="left_leg"><geom contype="4" conaffinity="9"/></default>',
        '    <default class="right_leg"><geom contype="8" conaffinity="5"/></default>',
        "  </default>",
        "  <worldbody>",
        f'    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="1" '
        f'friction="{env.friction:.4g} 0.005 0.0001"/>',
        *bodies,
        "  </worldbody>",
        "  <actuator>",
        *_actuators(joints, measure, env),
        "  </actuator>",
        "</mujoco>",
    ])
    model = mujoco.MjModel.from_xml_string(xml)
    body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in JOINT_NAMES])
    assert (body_ids > 0).all() and len(body_ids) == NUM_JOINTS
    act_joint = model.actuator_trnid[:, 0]
    return Humanoid(
        model=model, xml=xml, measure=measure, body_ids=body_ids,
        actuator_dofs=model.jnt_dofadr[act_joint].copy(), actuator_qpos=model.jnt_qposadr[act_joint].copy(),
        kp=model.actuator_gainprm[:, 0].copy(), kv=-model.actuator_biasprm[:, 2].copy(),
        mass=float(model.body_subtreemass[body_ids[0]]),
    )
