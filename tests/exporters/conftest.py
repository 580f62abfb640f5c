"""Motions for the exporter tests: a synthetic rigid walk (exactly representable by every format) and real mocap.

``reference_rotations`` is a plain inverse kinematics in ``simdiff.ik``'s convention (per-bone rotations,
accumulated down the parent tree) with shortest-arc twist; it gives the golden-file motion fixed rotations that do
not move when ``simdiff.ik``'s twist heuristics change.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from simdiff import Motion
from simdiff.skeleton import PARENTS, RAW_OFFSETS


def _qmul(a, b):
    return (Rotation.from_quat(a, scalar_first=True) * Rotation.from_quat(b, scalar_first=True)).as_quat(scalar_first=True)


def reference_rotations(joints: np.ndarray) -> np.ndarray:
    """``simdiff.ik``-convention local rotations (T, 22, 4), w first, the slow obvious way: each bone's world
    rotation is the shortest arc from its raw direction, local = inverse(parent bone's world) x world."""
    frames = len(joints)
    world = np.zeros((frames, 22, 4))
    world[..., 0] = 1.0
    quats = world.copy()
    for child in range(1, 22):
        parent = PARENTS[child]
        bone = joints[:, child] - joints[:, parent]
        world[:, child] = np.array([_between(RAW_OFFSETS[child], b) for b in bone])
        quats[:, child] = _qmul(world[:, parent] * [1, -1, -1, -1], world[:, child])
    return quats


def _between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    q = np.concatenate([[1.0 + u @ v], np.cross(u, v)])
    if q[0] < 1e-9:  # opposite: half-turn about any perpendicular axis
        axis = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        q = np.concatenate([[0.0], axis])
    return q / np.linalg.norm(q)


def make_motion(joints: np.ndarray, **fields) -> Motion:
    """A Motion of ``joints``; rotations from the plain reference IK unless simdiff.ik is importable."""
    try:
        import simdiff.ik  # noqa: F401
    except ImportError:
        fields.setdefault("rotations", reference_rotations(joints))
        fields.setdefault("root", joints[:, 0])
    return Motion(joints=joints, **fields)


#: A human-like rest skeleton (metres, Y up, facing +Z, +X left), arms hanging at the sides.
WALK_OFFSETS = np.array([
    [0, 0, 0], [0.09, -0.08, 0.0], [-0.09, -0.08, 0.0], [0, 0.11, -0.02], [0, -0.40, 0], [0, -0.40, 0],
    [0, 0.13, 0], [0, -0.40, 0], [0, -0.40, 0], [0, 0.06, 0.01], [0, -0.05, 0.13], [0, -0.05, 0.13],
    [0, 0.21, -0.02], [0.07, 0.12, 0], [-0.07, 0.12, 0], [0, 0.09, 0.05], [0.11, -0.01, 0], [-0.11, -0.01, 0],
    [0, -0.27, 0], [0, -0.27, 0], [0, -0.25, 0], [0, -0.25, 0],
])


def walk_rotations(frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Standard-convention local rotations (T, 22, 4) and root positions (T, 3) of a synthetic walk."""
    t = np.arange(frames) / fps
    phase = 2 * np.pi * 1.0 * t  # one stride a second
    euler = np.zeros((frames, 22, 3))  # intrinsic XYZ, radians
    euler[:, 0, 1] = 0.08 * np.sin(phase)  # pelvis yaw sway
    euler[:, 1, 0] = -0.45 * np.sin(phase)  # left hip flexion
    euler[:, 2, 0] = 0.45 * np.sin(phase)
    euler[:, 4, 0] = 0.5 * (1 + np.sin(phase + 1.2))  # knees bend backwards
    euler[:, 5, 0] = 0.5 * (1 - np.sin(phase + 1.2))
    euler[:, 7, 0] = -0.15 * np.sin(phase + 0.5)
    euler[:, 8, 0] = 0.15 * np.sin(phase + 0.5)
    euler[:, 3, 1] = -0.1 * np.sin(phase)  # spine counter-twist
    euler[:, 12, 0] = 0.1 * np.sin(2 * phase)  # head nod
    euler[:, 16, 0] = 0.35 * np.sin(phase)  # arms swing against the legs
    euler[:, 17, 0] = -0.35 * np.sin(phase)
    euler[:, 16, 2] = 0.1  # arms slightly away from the body
    euler[:, 17, 2] = -0.1
    euler[:, 18, 0] = -0.3 - 0.2 * np.sin(phase)  # elbows bend forwards
    euler[:, 19, 0] = -0.3 + 0.2 * np.sin(phase)
    rotations = Rotation.from_euler("XYZ", euler.reshape(-1, 3)).as_quat(scalar_first=True).reshape(frames, 22, 4)
    root = np.stack([0.02 * np.sin(phase), 0.93 + 0.02 * np.cos(2 * phase), 1.0 * t], axis=-1)
    return rotations, root


def standard_fk(rotations: np.ndarray, root: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """p_child = p_parent + R_parent_world offset_child, with scipy doing the rotation maths (an oracle)."""
    frames = len(root)
    world = [None] * 22
    joints = np.zeros((frames, 22, 3))
    for j in range(22):
        local = Rotation.from_quat(rotations[:, j], scalar_first=True)
        if PARENTS[j] < 0:
            world[j], joints[:, j] = local, root
        else:
            p = PARENTS[j]
            world[j] = world[p] * local
            joints[:, j] = joints[:, p] + world[p].apply(offsets[j])
    return joints


def rigid_walk_joints(frames: int = 40, fps: float = 20.0) -> np.ndarray:
    rotations, root = walk_rotations(frames, fps)
    return standard_fk(rotations, root, WALK_OFFSETS)


@pytest.fixture
def walk() -> Motion:
    """Two seconds of a rigid synthetic walk at 20 fps, with request metadata."""
    return make_motion(rigid_walk_joints(40), text="a person walks forward", gravity=-9.81, wind=(1.5, 0.0),
                       seed=7)


@pytest.fixture
def short_walk() -> Motion:
    """Six frames, no metadata: small enough for golden files."""
    joints = np.round(rigid_walk_joints(6), 6)  # rounded and with explicit rotations: stable golden text
    return Motion(joints=joints, rotations=reference_rotations(joints), root=joints[:, 0])
