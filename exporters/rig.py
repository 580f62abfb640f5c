"""The exported rig: a standard joint hierarchy (a joint's rotation turns its children) fitted to a Motion.

``simdiff.ik``'s rotations are per *bone* (``q[j]`` turns the bone that ends at joint j, so the hips and collars
each have their own), which no DCC rig can hold. Every exporter therefore converts a Motion to this rig:

* rest pose: HumanML3D's raw bone directions times the motion's median bone lengths (arms straight down, facing
  +Z, +X the body's left), except the two branching joints: the pelvis (hips, spine) and spine3 (neck, collars)
  keep their children where the motion has them on average, measured in a frame built from those children;
* world rotation of a one-child joint: the reference rotation (``Motion.rotations`` or ``simdiff.ik``) corrected
  by the smallest swing that points its bone exactly at the child (so the twist comes from the reference);
  branching joints: the frame of their children; leaves: their parent's rotation;
* positions: ``forward_kinematics`` of the rig reproduces the motion up to bone-length changes and the
  non-rigidity of the hip and shoulder triads (BVH carries exactly this); ``local_translations`` are the exact
  per-frame translations that reproduce the source joints (USD carries these).
"""
from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from simdiff import Motion
from simdiff.errors import ExportError
from simdiff.skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, RAW_OFFSETS, bone_lengths, children

#: Mixamo-style names (no ``mixamorig:`` prefix: a colon is not allowed in USD prim names).
MIXAMO_NAMES: tuple[str, ...] = (
    "Hips", "LeftUpLeg", "RightUpLeg", "Spine", "LeftLeg", "RightLeg", "Spine1", "LeftFoot", "RightFoot",
    "Spine2", "LeftToeBase", "RightToeBase", "Neck", "LeftShoulder", "RightShoulder", "Head", "LeftArm",
    "RightArm", "LeftForeArm", "RightForeArm", "LeftHand", "RightHand",
)
NAMINGS: dict[str, tuple[str, ...]] = {"smpl": JOINT_NAMES, "mixamo": MIXAMO_NAMES}
Naming = Literal["smpl", "mixamo"]

#: The branching joints and the children that define their frame: (left child, right child, up child).
TRIADS: dict[int, tuple[int, int, int]] = {0: (1, 2, 3), 9: (13, 14, 12)}
#: Joints without children and the length (metres) of the end bone DCCs draw beyond them, continuing the
#: joint's own bone direction: toes, top of the head, hands.
END_SITE_LENGTHS: dict[int, float] = {10: 0.05, 11: 0.05, 15: 0.12, 20: 0.08, 21: 0.08}
LEAVES: tuple[int, ...] = tuple(sorted(END_SITE_LENGTHS))
_MIN_BONE = 1e-6  # metres; shorter bones have no direction
_TRIAD_REFITS = 3  # alternations of rest-offset averaging and Kabsch; the error stops changing after ~2


# ---------------------------------------------------------------- quaternions (w, x, y, z), numpy, float64

def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def qbetween(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation taking direction ``u`` to direction ``v`` (both (..., 3), any length > 0)."""
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    w = 1.0 + np.sum(u * v, axis=-1, keepdims=True)
    xyz = np.cross(u, v)
    # Opposite directions: any axis perpendicular to u works; pick the one least aligned with u.
    opposite = w[..., 0] < 1e-9
    if np.any(opposite):
        helper = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        perp = np.cross(u, helper)
        xyz = np.where(opposite[..., None], perp / np.linalg.norm(perp, axis=-1, keepdims=True), xyz)
        w = np.where(opposite[..., None], 0.0, w)
    q = np.concatenate([w, xyz], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    shape = m.shape[:-2]
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(scalar_first=True).reshape(shape + (4,))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    shape = q.shape[:-1]
    return Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix().reshape(shape + (3, 3))


def canonical(q: np.ndarray) -> np.ndarray:
    """(T, J, 4) unit quaternions, w >= 0 at frame 0 and sign-continuous over time (smooth curves, slerp)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q[0] = np.where(q[0, :, :1] < 0, -q[0], q[0])
    for t in range(1, q.shape[0]):
        q[t] = np.where(np.sum(q[t] * q[t - 1], axis=-1, keepdims=True) < 0, -q[t], q[t])
    return q


# ---------------------------------------------------------------- simdiff.ik's per-bone convention

def bone_world_rotations(local: np.ndarray) -> np.ndarray:
    """World rotation of each bone from ``simdiff.ik`` local rotations: W[j] = W[parent(j)] * q[j]."""
    world = np.empty_like(local)
    world[:, 0] = local[:, 0]
    for joint in range(1, NUM_JOINTS):
        world[:, joint] = qmul(world[:, PARENTS[joint]], local[:, joint])
    return world


def reference_rotations(motion: Motion) -> np.ndarray:
    if motion.rotations is not None:
        return np.asarray(motion.rotations, dtype=np.float64)
    try:
        from simdiff.ik import joints_to_rotations  # lazy: the IK may pull heavier maths than exporters need
    except ImportError as exc:
        raise ExportError("motion has no rotations and simdiff.ik is not available to compute them") from exc
    quats, _root = joints_to_rotations(np.asarray(motion.joints))
    return np.asarray(quats, dtype=np.float64)


# ---------------------------------------------------------------- the rig

def dfs_order() -> list[int]:
    """Joint indices in depth-first order (children in index order): UsdSkel's and most DCCs' joint order."""
    order: list[int] = []
    stack = [0]
    while stack:
        joint = stack.pop()
        order.append(joint)
        stack.extend(sorted((j for j in range(NUM_JOINTS) if PARENTS[j] == joint), reverse=True))
    return order



@dataclasses.dataclass(frozen=True, eq=False)
class Rig:
    """A fitted standard rig. Arrays are float64; quaternions w first; joint order = ``simdiff.skeleton``.

    Attributes:
        names: joint names (SMPL-style or Mixamo-style).
        offsets: (22, 3) rest translation of each joint in its parent's frame; ``offsets[0]`` is the rest root.
        end_sites: (22, 3) end-of-bone offsets, non-zero for the leaves only.
        rotations: (T, 22, 4) local rotations relative to the rest pose (the root's is its world rotation).
        root: (T, 3) world position of the root joint.
        positions: (T, 22, 3) the source motion's joints (what the rig was fitted to).
        fps: frames per second.
    """

    names: tuple[str, ...]
    offsets: np.ndarray
    end_sites: np.ndarray
    rotations: np.ndarray
    root: np.ndarray
    positions: np.ndarray
    fps: float
    parents: tuple[int, ...] = PARENTS

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    def world_rotations(self) -> np.ndarray:
        world = np.empty_like(self.rotations)
        world[:, 0] = self.rotations[:, 0]
        for j in range(1, NUM_JOINTS):
            world[:, j] = qmul(world[:, self.parents[j]], self.rotations[:, j])
        return world

    def joints(self) -> np.ndarray:
        """(T, 22, 3) world joint positions of the rigid rig (what BVH reproduces)."""
        return forward_kinematics(self.rotations, self.root, self.offsets)

    def local_translations(self) -> np.ndarray:
        """(T, 22, 3) per-frame local translations that put every joint exactly on the source joints (USD)."""
        world = self.world_rotations()
        parents = np.array(self.parents[1:])
        out = np.empty_like(self.positions)
        out[:, 0] = self.root
        out[:, 1:] = qrot(qconj(world[:, parents]), self.positions[:, 1:] - self.positions[:, parents])
        return out

    def rest_world(self) -> np.ndarray:
        """(22, 3) joint positions of the rest pose (root at ``offsets[0]``)."""
        rest = np.zeros((NUM_JOINTS, 3))
        rest[0] = self.offsets[0]
        for j in range(1, NUM_JOINTS):
            rest[j] = rest[self.parents[j]] + self.offsets[j]
        return rest


def forward_kinematics(rotations: np.ndarray, root: np.ndarray, offsets: np.ndarray,
                       parents: tuple[int, ...] = PARENTS) -> np.ndarray:
    """Standard FK: p_child = p_parent + world_rot_parent * offset_child; (T, J, 4), (T, 3), (J, 3) -> (T, J, 3)."""
    rotations = np.asarray(rotations, dtype=np.float64)
    world = np.empty_like(rotations)
    joints = np.empty(rotations.shape[:-1] + (3,))
    world[:, 0] = rotations[:, 0]
    joints[:, 0] = root
    for j in range(1, len(parents)):
        p = parents[j]
        world[:, j] = qmul(world[:, p], rotations[:, j])
        joints[:, j] = joints[:, p] + qrot(world[:, p], np.broadcast_to(offsets[j], joints[:, j].shape))
    return joints


def _triad_frames(p: np.ndarray, triad: tuple[int, int, int], centre: int) -> np.ndarray:
    """(T, 3, 3) rotation whose columns are: left (left - right child), up (towards the up child), forward."""
    left, right, up = triad
    x = p[:, left] - p[:, right]
    x /= np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), _MIN_BONE)
    y = p[:, up] - p[:, centre]
    y = y - np.sum(y * x, axis=-1, keepdims=True) * x
    y /= np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), _MIN_BONE)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _kabsch(rest: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(T, 3, 3) rotations R minimising sum_c |R rest_c - vectors[t, c]|^2; rest (C, 3), vectors (T, C, 3)."""
    h = np.einsum("ci,tcj->tij", rest, vectors)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("tij,tjk->tik", u, vt)))
    fix = np.ones(u.shape[:1] + (3,))
    fix[:, 2] = d
    return np.einsum("tji,tj,tkj->tik", vt, fix, u)


def build_rig(motion: Motion, *, names: Naming = "smpl") -> Rig:
    """Fit the exported rig to ``motion`` (see the module docstring)."""
    if names not in NAMINGS:
        raise ExportError(f"names: expected one of {sorted(NAMINGS)}, got {names!r}")
    p = np.asarray(motion.joints, dtype=np.float64)
    frames = p.shape[0]
    lengths = np.median(bone_lengths(p), axis=0)
    offsets = RAW_OFFSETS * lengths[:, None]
    world = np.empty((frames, NUM_JOINTS, 4))

    for centre, triad in TRIADS.items():
        vectors = p[:, list(triad)] - p[:, centre, None]  # (T, 3, 3): centre -> each child
        frame = _triad_frames(p, triad, centre)
        for _ in range(_TRIAD_REFITS):
            # Rest offsets = where the children sit in the centre's frame on average; the frame is then refitted
            # to those offsets (Kabsch), which spreads a non-rigid triad's error over its three children.
            rest = np.mean(np.einsum("tji,tcj->tci", frame, vectors), axis=0)
            frame = _kabsch(rest, vectors)
        offsets[list(triad)] = rest
        world[:, centre] = quat_from_matrix(frame)

    reference = bone_world_rotations(reference_rotations(motion))
    for j in range(1, NUM_JOINTS):
        kids = children(j)
        if j in TRIADS or not kids:
            continue
        (child,) = kids
        ref = reference[:, child]  # simdiff.ik's rotation of the bone j -> child
        bone = p[:, child] - p[:, j]
        pointing = qrot(ref, np.broadcast_to(offsets[child], bone.shape))
        ok = (np.linalg.norm(bone, axis=-1) > _MIN_BONE)[:, None]
        swing = qbetween(pointing, np.where(ok, bone, pointing))
        world[:, j] = qmul(swing, ref)
    for j in LEAVES:
        world[:, j] = world[:, PARENTS[j]]

    local = np.empty_like(world)
    local[:, 0] = world[:, 0]
    parents = np.array(PARENTS[1:])
    local[:, 1:] = qmul(qconj(world[:, parents]), world[:, 1:])
    rig_offsets = offsets.copy()
    rest = Rig(NAMINGS[names], rig_offsets, np.zeros((NUM_JOINTS, 3)), local, p[:, 0].copy(), p, motion.fps)
    rig_offsets[0] = [0.0, -rest.rest_world()[:, 1].min(), 0.0]  # rest pose stands on the floor
    end_sites = np.zeros((NUM_JOINTS, 3))
    for j, length in END_SITE_LENGTHS.items():
        end_sites[j] = RAW_OFFSETS[j] * length
    local = canonical(local)
    for arr in (rig_offsets, end_sites, local, p):
        arr.setflags(write=False)
    return dataclasses.replace(rest, rotations=local, end_sites=end_sites)
