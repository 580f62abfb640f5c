"""Retargeting: 22 joint positions at 20 fps -> a MuJoCo reference trajectory (qpos, qvel) for the humanoid.

Steps: (1) fit the floor: a plane through the feet while they are still (real clips walk on slopes: cmu_02_01 climbs
~4.5%); (2) shear the clip so that plane becomes the simulator's floor z = 0 (soles then touch it: the foot joint
is the sole's front edge); (3) damped-least-squares IK on the 22 body origins with MuJoCo Jacobians, warm-started
from the previous frame, plus one term that keeps each foot's sole from rolling (the positions leave that free);
(4) velocities by central finite differences (``mj_differentiatePos``); (5) the same signals resampled to every
simulation step for the controller.
"""
from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from simdiff.physics.environment import EARTH_GRAVITY
from simdiff.physics.frames import to_mujoco
from simdiff.physics.humanoid import Humanoid
from simdiff.skeleton import FPS

STILL_SPEED = 0.5  # m/s: a foot joint slower than this may be standing
STANCE_HEIGHT = 0.05  # m above the fitted floor
MIN_SLOPE = 0.01  # fitted slopes below 1% are noise: keep the floor level
MIN_SLOPE_SPAN = 2.0  # m: footholds closer together than this cannot tell a slope from a step or a crouch
IK_DAMPING = 0.03  # lambda of damped least squares (m)
ROLL_WEIGHT = 0.2  # weight of the sole-roll term against joint positions (m per unit of axis tilt)
_FOOT_JOINTS = (10, 11)  # left, right: the sole's front edge


@dataclasses.dataclass(frozen=True)
class Floor:
    """The fitted floor y = slope_x * x + slope_z * z + height in the input's (Y up) frame."""

    slope_x: float
    slope_z: float
    height: float

    def at(self, joints: np.ndarray) -> np.ndarray:
        return self.slope_x * joints[..., 0] + self.slope_z * joints[..., 2] + self.height

    def flatten(self, joints: np.ndarray) -> np.ndarray:
        """Shear (…, 3) points so the floor becomes y = 0."""
        out = np.array(joints, dtype=np.float64)
        out[..., 1] -= self.at(out)
        return out

    def unflatten(self, joints: np.ndarray) -> np.ndarray:
        out = np.array(joints, dtype=np.float64)
        out[..., 1] += self.at(out)
        return out

    @property
    def slope(self) -> float:
        return float(np.hypot(self.slope_x, self.slope_z))


GLITCH_SPEED = 6.0  # m/s: a joint this fast between two frames, while the clip is otherwise calm, is a capture glitch


def valid_span(joints: np.ndarray, fps: float = FPS) -> tuple[int, int]:
    """[start, stop) frames worth simulating: drops leading/trailing frames that jump (a capture glitch).

    Real clips carry them (cmu_02_01 and cmu_12_01 start with a frame whose joints sit 0.6 m away from the
    next one). A frame is a glitch when some joint moves faster than GLITCH_SPEED to its neighbour and faster
    than 4x the clip's median peak joint speed.
    """
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(axis=1) * fps  # (T-1,)
    limit = max(GLITCH_SPEED, 4.0 * float(np.median(speed)))
    start, stop = 0, len(joints)
    while start < min(3, stop - 2) and speed[start] > limit:
        start += 1
    while stop - 1 > max(start + 1, len(joints) - 4) and speed[stop - 2] > limit:
        stop -= 1
    return start, stop


def foot_speed(joints: np.ndarray, fps: float = FPS) -> np.ndarray:
    """(T, 2) speed (m/s) of the left and right foot joints, central differences."""
    feet = joints[:, _FOOT_JOINTS, :]
    return np.linalg.norm(np.gradient(feet, axis=0), axis=-1) * fps


def fit_floor(joints: np.ndarray, fps: float = FPS) -> Floor:
    """Fit the floor plane to the still foot joints (robust least squares; level when the slope is noise)."""
    joints = np.asarray(joints, dtype=np.float64)
    feet = joints[:, _FOOT_JOINTS, :].reshape(-1, 3)
    still = (foot_speed(joints, fps) < STILL_SPEED).reshape(-1)
    level = float(np.percentile(feet[:, 1], 5))
    pts = feet[still & (feet[:, 1] < level + 0.15)]
    if len(pts) < 6:
        return Floor(0.0, 0.0, float(feet[:, 1].min()))
    coef = np.array([0.0, 0.0, level])
    for _ in range(4):  # refit without points well above the plane (a raised but still foot)
        design = np.column_stack([pts[:, 0], pts[:, 2], np.ones(len(pts))])
        coef, *_ = np.linalg.lstsq(design, pts[:, 1], rcond=None)
        keep = pts[:, 1] - design @ coef < 0.03
        if keep.sum() < 6 or keep.all():
            break
        pts = pts[keep]
    # A slope is only measured along an axis the footholds span: a walk along Z that stays within 0.2 m of one
    # line cannot tell a lateral slope from a foot set down a few millimetres lower (12_01: "3.5%" across 0.18 m).
    spans = np.ptp(pts[:, [0, 2]], axis=0)
    if (spans < MIN_SLOPE_SPAN).any() and not (spans < MIN_SLOPE_SPAN).all():
        axis = 0 if spans[0] >= MIN_SLOPE_SPAN else 1
        design = np.column_stack([pts[:, 2 * axis], np.ones(len(pts))])
        (slope, height), *_ = np.linalg.lstsq(design, pts[:, 1], rcond=None)
        coef = np.array([slope, 0.0, height] if axis == 0 else [0.0, slope, height])
    if np.hypot(coef[0], coef[1]) < MIN_SLOPE or spans.max() < MIN_SLOPE_SPAN:
        coef = np.array([0.0, 0.0, np.median(pts[:, 1])])
    # Least squares through the still, low foot joints: soles sit on this floor on average.
    return Floor(float(coef[0]), float(coef[1]), float(coef[2]))


def stance_flags(flat_joints: np.ndarray, fps: float = FPS) -> np.ndarray:
    """(T, 2) bool: left/right foot standing (foot joint low above the floor and slow) in floor-flattened joints."""
    height = flat_joints[:, _FOOT_JOINTS, 1]
    return (height < STANCE_HEIGHT) & (foot_speed(flat_joints, fps) < STILL_SPEED * 2)


@dataclasses.dataclass(frozen=True, eq=False)
class Reference:
    """The kinematic reference the controller tracks, in the MuJoCo frame, at frame rate and at every sim step."""

    qpos: np.ndarray  # (T, nq) IK solution per frame
    qvel: np.ndarray  # (T, nv)
    targets: np.ndarray  # (T, 22, 3) the joints IK aimed at (floor-flattened, MuJoCo frame)
    ik_error: np.ndarray  # (T,) mean joint distance of the IK solution to its targets, m
    stance: np.ndarray  # (T, 2) bool
    com: np.ndarray  # (T, 3) centre of mass of the IK solution
    floor: Floor
    steps_per_frame: int
    # per simulation step n = 0 .. (T - 1) * steps_per_frame
    hinge_qpos: np.ndarray  # (N, nu) actuated hinge angles
    hinge_qvel: np.ndarray  # (N, nu)
    joints: np.ndarray  # (N, 22, 3)
    com_sim: np.ndarray  # (N, 3)
    com_vel_sim: np.ndarray  # (N, 3)
    stance_sim: np.ndarray  # (N, 2) bool
    flight_gravity: float = EARTH_GRAVITY  # its flights are ballistic under this (the environment's once retimed)

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    def window(self, start: int, stop: int) -> "Reference":
        """Frames [start, stop) as a reference of their own (the controller starts from its first state)."""
        spf = self.steps_per_frame
        steps = slice(start * spf, (stop - 1) * spf + 1)
        frames = slice(start, stop)
        return dataclasses.replace(
            self, qpos=self.qpos[frames], qvel=self.qvel[frames], targets=self.targets[frames],
            ik_error=self.ik_error[frames], stance=self.stance[frames], com=self.com[frames],
            hinge_qpos=self.hinge_qpos[steps], hinge_qvel=self.hinge_qvel[steps], joints=self.joints[steps],
            com_sim=self.com_sim[steps], com_vel_sim=self.com_vel_sim[steps], stance_sim=self.stance_sim[steps])

    @property
    def num_steps(self) -> int:
        return int(self.hinge_qpos.shape[0])


def _initial_qpos(model: mujoco.MjModel, targets: np.ndarray) -> np.ndarray:
    """Root at the pelvis, turned to face the way the hips and shoulders say; hinges at rest.

    ``targets`` is one frame's (22, 3) joints in the MuJoCo frame.
    """
    q = model.qpos0.copy()
    q[:3] = targets[0]
    across = (targets[1] - targets[2]) + (targets[16] - targets[17])  # right -> left, MuJoCo frame
    yaw = np.arctan2(across[1], across[0]) - np.pi / 2  # body's left is +y at yaw 0
    q[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    return q


def solve_ik(humanoid: Humanoid, targets: np.ndarray, iterations: tuple[int, int] = (60, 12)) -> tuple[np.ndarray, np.ndarray]:
    """Damped least squares IK: (T, 22, 3) MuJoCo-frame targets -> (qpos (T, nq), per-frame mean error (T,))."""
    model = humanoid.model
    data = mujoco.MjData(model)
    bodies = humanoid.body_ids
    ankles = bodies[[7, 8]]
    hinge = model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    hinge_q = model.jnt_qposadr[hinge]
    lo, hi = model.jnt_range[hinge].T
    nv = model.nv
    jacp = np.zeros((3, nv))
    jacr = np.zeros((3, nv))
    rows = 3 * len(bodies) + len(ankles)
    jac = np.zeros((rows, nv))
    resid = np.zeros(rows)
    eye = np.eye(nv) * IK_DAMPING ** 2
    rot_axis = np.zeros(3)  # lateral x up, written out: np.cross's overhead was a third of an iteration
    q = _initial_qpos(model, targets[0])
    out = np.zeros((len(targets), model.nq))
    err = np.zeros(len(targets))
    for t, target in enumerate(targets):
        for it in range(iterations[0] if t == 0 else iterations[1]):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            resid[: 3 * len(bodies)] = (target - data.xpos[bodies]).reshape(-1)
            for k, body in enumerate(bodies):
                mujoco.mj_jacBody(model, data, jacp, None, body)
                jac[3 * k: 3 * k + 3] = jacp
            for k, body in enumerate(ankles):
                # Sole roll: the foot's lateral axis should stay horizontal (its z component -> 0).
                lateral = data.xmat[body].reshape(3, 3)[:, 1]
                mujoco.mj_jacBody(model, data, None, jacr, body)
                row = 3 * len(bodies) + k
                resid[row] = -ROLL_WEIGHT * lateral[2]
                rot_axis[0], rot_axis[1] = lateral[1], -lateral[0]  # = np.cross(lateral, (0, 0, 1)), exactly
                jac[row] = ROLL_WEIGHT * rot_axis @ jacr
            dq = np.linalg.solve(jac.T @ jac + eye, jac.T @ resid)
            mujoco.mj_integratePos(model, q, dq, 1.0)
            q[hinge_q] = np.clip(q[hinge_q], lo, hi)
            if np.abs(dq).max() < 1e-4:
                break
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out[t] = q
        err[t] = np.linalg.norm(target - data.xpos[bodies], axis=-1).mean()
    return out, err


def finite_difference_qvel(model: mujoco.MjModel, qpos: np.ndarray, dt: float) -> np.ndarray:
    """(T, nv) velocities by central differences of a (T, nq) trajectory (one-sided at the ends)."""
    num = len(qpos)
    qvel = np.zeros((num, model.nv))
    for t in range(num):
        a, b = max(t - 1, 0), min(t + 1, num - 1)
        if a == b:
            continue
        mujoco.mj_differentiatePos(model, qvel[t], (b - a) * dt, qpos[a], qpos[b])
    return qvel


def _centre_of_mass(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    com = np.zeros((len(qpos), 3))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        com[t] = data.subtree_com[1]
    return com


def _resample(values: np.ndarray, steps_per_frame: int) -> np.ndarray:
    """Linear interpolation of per-frame values (T, ...) to every simulation step ((T-1)*spf + 1, ...)."""
    num = len(values)
    times = np.arange((num - 1) * steps_per_frame + 1) / steps_per_frame
    lo = np.minimum(np.floor(times).astype(int), num - 2) if num > 1 else np.zeros(len(times), int)
    frac = (times - lo).reshape((-1,) + (1,) * (values.ndim - 1))
    return values[lo] * (1 - frac) + values[np.minimum(lo + 1, num - 1)] * frac


def retarget(humanoid: Humanoid, joints: np.ndarray, floor: Floor, steps_per_frame: int, fps: float = FPS,
             flight_gravity: float = EARTH_GRAVITY) -> Reference:
    """Build the reference for ``joints`` (T, 22, 3) in the input's Y-up frame, on the given floor.

    ``flight_gravity``: the gravity its flights are ballistic under: Earth's for a recording, the environment's
    for one retimed by :func:`simdiff.physics.retime.retime_flights`.
    """
    flat = floor.flatten(joints)
    stance = stance_flags(flat, fps)
    targets = to_mujoco(flat)
    qpos, err = solve_ik(humanoid, targets)
    model = humanoid.model
    qvel = finite_difference_qvel(model, qpos, 1.0 / fps)
    com = _centre_of_mass(model, qpos)
    com_vel = np.gradient(com, axis=0) * fps
    stance_sim = _resample(stance.astype(float), steps_per_frame) > 0.5
    return Reference(
        qpos=qpos, qvel=qvel, targets=targets, ik_error=err, stance=stance, com=com, floor=floor,
        steps_per_frame=steps_per_frame,
        hinge_qpos=_resample(qpos[:, humanoid.actuator_qpos], steps_per_frame),
        hinge_qvel=_resample(qvel[:, humanoid.actuator_dofs], steps_per_frame),
        joints=_resample(targets, steps_per_frame),
        com_sim=_resample(com, steps_per_frame), com_vel_sim=_resample(com_vel, steps_per_frame),
        stance_sim=stance_sim, flight_gravity=float(flight_gravity),
    )
