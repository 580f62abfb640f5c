"""The library's rig: per-frame pose tracks -> 22 joints with the template bone lengths.

The upper body is forward kinematics of a symmetric rest pose built from HumanML3D's template skeleton
(clip 000021, frame 0, turned to face +Z), so every bone keeps its template length by construction. Legs are
analytic two-bone IK from the hip to an ankle placed behind the toe, so a planted toe stays exactly where the
generator put it. If a target is out of reach the pelvis is lowered smoothly rather than the foot moved.

Frame: metres, Y up, +Z forward at yaw 0, +X the body's left (HumanML3D's frame).
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from simdiff.skeleton import FACE_JOINTS, MIRROR_JOINTS, NUM_JOINTS, PARENTS, TEMPLATE_BONE_LENGTHS, TEMPLATE_JOINTS

SIDES = ("left", "right")
# joint indices per side: hip, knee, ankle, toe, collar, shoulder, elbow, wrist
LEG = {"left": (1, 4, 7, 10), "right": (2, 5, 8, 11)}
ARM = {"left": (13, 16, 18, 20), "right": (14, 17, 19, 21)}


def rot_x(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(a.shape + (3, 3))


def rot_y(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(a.shape + (3, 3))


def rot_z(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(a.shape + (3, 3))


def _rest_offsets() -> np.ndarray:
    """Template joints turned to face +Z, made left/right symmetric, each bone at its template length."""
    joints = TEMPLATE_JOINTS - TEMPLATE_JOINTS[0]
    r_hip, l_hip, r_sh, l_sh = FACE_JOINTS
    across = joints[r_hip] - joints[l_hip] + joints[r_sh] - joints[l_sh]
    forward = np.cross([0.0, 1.0, 0.0], across)
    yaw = np.arctan2(forward[0], forward[2])
    joints = joints @ rot_y(-yaw).T
    mirrored = joints[list(MIRROR_JOINTS)] * np.array([-1.0, 1.0, 1.0])
    sym = 0.5 * (joints + mirrored)
    offsets = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):
        bone = sym[j] - sym[PARENTS[j]]
        offsets[j] = bone / np.linalg.norm(bone) * TEMPLATE_BONE_LENGTHS[j]
    return offsets


REST = _rest_offsets()
REST.setflags(write=False)
THIGH = {s: float(TEMPLATE_BONE_LENGTHS[LEG[s][1]]) for s in SIDES}
SHIN = {s: float(TEMPLATE_BONE_LENGTHS[LEG[s][2]]) for s in SIDES}
FOOT = {s: float(TEMPLATE_BONE_LENGTHS[LEG[s][3]]) for s in SIDES}
#: Downward pitch of the ankle->toe bone in the rest pose (flat foot).
FOOT_PITCH = float(np.arcsin(-REST[10, 1] / np.linalg.norm(REST[10])))
#: Toe-out of the rest foot (radians, positive = outward).
TOE_OUT = float(np.arctan2(REST[10, 0], REST[10, 2]))
#: Pelvis height above a flat-footed toe with straight legs, and the comfortable standing height.
PELVIS_REACH = float(-(REST[1, 1] + REST[4, 1] + REST[7, 1] + REST[10, 1]))
STAND_HEIGHT = PELVIS_REACH - 0.02
HIP_WIDTH = float(REST[1, 0])
#: Toe position of the rest foot relative to the pelvis on the ground plane (x, z), left side.
TOE_REST_XZ = (float(REST[1, 0] + REST[4, 0] + REST[7, 0] + REST[10, 0]), float(REST[10, 2] + REST[7, 2]))


@dataclasses.dataclass
class Tracks:
    """Everything a family generator decides, frame by frame (T frames; angles in radians).

    root: (T,3) pelvis position. yaw: (T,) heading about +Y (0 faces +Z). pelvis: (T,3) pitch (forward +),
    roll (towards the left +), twist (to the left +) relative to the heading. spine: (T,3) same angles spread
    over the three spine joints. head: (T,3) neck rotation. toe[side]: (T,3) foot joint position; foot_dir[side]:
    (T,3) unit ankle->toe direction. shoulder[side]: (T,3) flexion (forward raise +), abduction (sideways raise +),
    twist (outward +); elbow[side]: (T,) flexion; collar[side]: (T,) elevation (shrug +).
    flight: (T,) bool, frames the generator made ballistic (the pelvis limiter leaves them alone).
    """

    root: np.ndarray
    yaw: np.ndarray
    toe: dict[str, np.ndarray]
    foot_dir: dict[str, np.ndarray]
    pelvis: np.ndarray = None  # type: ignore[assignment]
    spine: np.ndarray = None  # type: ignore[assignment]
    head: np.ndarray = None  # type: ignore[assignment]
    shoulder: dict[str, np.ndarray] = None  # type: ignore[assignment]
    elbow: dict[str, np.ndarray] = None  # type: ignore[assignment]
    collar: dict[str, np.ndarray] = None  # type: ignore[assignment]
    flight: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        frames = len(self.root)
        zeros3 = lambda: np.zeros((frames, 3))  # noqa: E731
        self.pelvis = zeros3() if self.pelvis is None else self.pelvis
        self.spine = zeros3() if self.spine is None else self.spine
        self.head = zeros3() if self.head is None else self.head
        if self.shoulder is None:
            self.shoulder = {s: zeros3() for s in SIDES}
        if self.elbow is None:
            self.elbow = {s: np.full(frames, 0.15) for s in SIDES}
        if self.collar is None:
            self.collar = {s: np.zeros(frames) for s in SIDES}
        if self.flight is None:
            self.flight = np.zeros(frames, dtype=bool)

    @property
    def frames(self) -> int:
        return len(self.root)


def foot_direction(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Unit ankle->toe vector for a foot heading ``yaw`` pitched down by ``pitch`` (FOOT_PITCH = flat)."""
    yaw, pitch = np.asarray(yaw, dtype=np.float64), np.asarray(pitch, dtype=np.float64)
    return np.stack([np.cos(pitch) * np.sin(yaw), -np.sin(pitch), np.cos(pitch) * np.cos(yaw)], -1)


def _euler(angles: np.ndarray) -> np.ndarray:
    """(T,3) pitch, roll, twist -> (T,3,3): twist about Y, then roll about Z, then pitch about X."""
    return rot_y(angles[:, 2]) @ rot_z(-angles[:, 1]) @ rot_x(angles[:, 0])


def _two_bone(hip: np.ndarray, ankle: np.ndarray, pole: np.ndarray, l1: float, l2: float) -> tuple[np.ndarray, np.ndarray]:
    """Knee positions for hip->ankle legs bending towards ``pole``; returns (knee, reachable ankle)."""
    vec = ankle - hip
    dist = np.linalg.norm(vec, axis=-1, keepdims=True)
    u = vec / np.maximum(dist, 1e-9)
    d = np.clip(dist, abs(l1 - l2) + 1e-4, l1 + l2 - 1e-5)
    a = (l1**2 - l2**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    n = pole - np.sum(pole * u, -1, keepdims=True) * u
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
    return hip + a * u + h * n, hip + d * u


def _pelvis_rotation(tr: Tracks) -> np.ndarray:
    return rot_y(tr.yaw) @ _euler(tr.pelvis)


def _ankles(tr: Tracks) -> dict[str, np.ndarray]:
    return {s: tr.toe[s] - FOOT[s] * tr.foot_dir[s] for s in SIDES}


def limit_pelvis(tr: Tracks, margin: float = 0.995) -> np.ndarray:
    """Lower the pelvis smoothly wherever a leg could not reach its ankle target (flight frames untouched)."""
    rot = _pelvis_rotation(tr)
    drop = np.zeros(tr.frames)
    for side in SIDES:
        hip = tr.root + np.einsum("tij,j->ti", rot, REST[LEG[side][0]])
        vec = hip - _ankles(tr)[side]
        reach = margin * (THIGH[side] + SHIN[side])
        flat2 = vec[:, 0] ** 2 + vec[:, 2] ** 2
        need = vec[:, 1] - np.sqrt(np.maximum(reach**2 - flat2, 0.0))
        drop = np.maximum(drop, need)
    drop = np.maximum(drop, 0.0)
    drop[tr.flight] = 0.0
    if drop.max() > 0:
        # widen then smooth, so the smoothed curve still covers every peak
        drop = gaussian_filter1d(maximum_filter1d(drop, size=5), sigma=1.0) + 0.002
        drop[tr.flight] = 0.0
    return drop


def assemble(tr: Tracks) -> np.ndarray:
    """Pose tracks -> (T,22,3) joints: FK for pelvis, spine, head and arms, two-bone IK for the legs."""
    frames = tr.frames
    root = tr.root.copy()
    root[:, 1] -= limit_pelvis(tr)
    joints = np.zeros((frames, NUM_JOINTS, 3))
    world = np.zeros((frames, NUM_JOINTS, 3, 3))
    joints[:, 0] = root
    world[:, 0] = _pelvis_rotation(tr)
    local_spine = _euler(tr.spine / 3.0)
    local = {3: local_spine, 6: local_spine, 9: local_spine, 12: _euler(tr.head)}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        collar_j, shoulder_j, elbow_j, _ = ARM[side]
        local[collar_j] = rot_z(sign * tr.collar[side])
        flex, abd, twist = tr.shoulder[side].T
        local[shoulder_j] = rot_z(sign * abd) @ rot_x(-flex) @ rot_y(sign * twist)
        local[elbow_j] = rot_x(-tr.elbow[side])
    legs = {j for side in SIDES for j in LEG[side][1:]}
    eye = np.broadcast_to(np.eye(3), (frames, 3, 3))
    for j in range(1, NUM_JOINTS):
        if j in legs:
            continue
        parent = PARENTS[j]
        joints[:, j] = joints[:, parent] + np.einsum("tij,j->ti", world[:, parent], REST[j])
        world[:, j] = world[:, parent] @ local.get(j, eye)
    pole_fwd = np.einsum("tij,j->ti", world[:, 0], np.array([0.0, 0.0, 1.0]))
    ankles = _ankles(tr)
    for side in SIDES:
        hip, knee, ankle, toe = LEG[side]
        outward = np.einsum("tij,j->ti", world[:, 0], np.array([0.15 if side == "left" else -0.15, 0.0, 0.0]))
        joints[:, knee], joints[:, ankle] = _two_bone(
            joints[:, hip], ankles[side], pole_fwd + outward, THIGH[side], SHIN[side]
        )
        joints[:, toe] = joints[:, ankle] + FOOT[side] * tr.foot_dir[side]
    return joints
