"""A skinned mannequin: one capsule per bone, merged into one mesh and weighted to the rig's joints.

Every DCC then shows a body instead of bare bones, with no model files needed. Capsules are round about the
bone, so the twist that positions cannot pin down (see ``exporters.rig``) does not show. Each vertex follows the
joint that turns its bone; near either end it blends half-way into the neighbouring bone's joint, so elbows and
knees bend without tearing.

The feet are the exception to "round about the bone": what stands on the floor in a motion is the toe joint (the
HumanML3D floor is the lowest joint), and a capsule about the ankle-to-toe line, or the shin's end cap at the
ankle, reaches its radius below the joints, so the soles sank 4-7 cm into the floor. Each foot is instead one
capsule from the heel to the toe tip whose underside is the sole of a flat foot: level with the toe joint, and as
far under the ankle as the motion holds the ankle above the toe when that foot stands (``_stance_ankle_height``);
each shin stops its radius short of the ankle.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from exporters.rig import END_SITE_LENGTHS, Rig
from simdiff.skeleton import NUM_JOINTS, PARENTS

#: Capsule radius (metres) of the bone that ends at each joint (index = child joint), and of the end bones.
BONE_RADII: dict[int, float] = {
    1: 0.075, 2: 0.075, 3: 0.10, 4: 0.07, 5: 0.07, 6: 0.11, 7: 0.05, 8: 0.05, 9: 0.12, 10: 0.04, 11: 0.04,
    12: 0.05, 13: 0.05, 14: 0.05, 15: 0.05, 16: 0.05, 17: 0.05, 18: 0.045, 19: 0.045, 20: 0.04, 21: 0.04,
}
END_RADII: dict[int, float] = {10: 0.035, 11: 0.035, 15: 0.1, 20: 0.04, 21: 0.04}
FEET: dict[int, int] = {10: 7, 11: 8}  # toe joint -> its ankle (simdiff.skeleton order)
STANCE_BAND = 0.02  # metres: a toe this close to its lowest height in the clip counts as standing
BLEND_ZONE = 0.2  # fraction of a bone at each end over which the weight blends into the neighbour
CAPSULE_COUNT = (8, 8)  # trimesh's (around, along) resolution: ~66 vertices a capsule, ~1,800 in all
INFLUENCES = 2  # joints per vertex (primvars:skel:jointIndices elementSize)


@dataclasses.dataclass(frozen=True, eq=False)
class SkinnedMesh:
    """A triangle mesh in skeleton space at its bind pose, with per-vertex joint influences.

    ``joint_indices`` index the rig's joints (``simdiff.skeleton`` order); ``bind_world`` (22, 4, 4) are the
    joints' world transforms at the bind pose, row-vector convention (translation in the last row, like Gf).
    """

    points: np.ndarray  # (V, 3) float
    faces: np.ndarray  # (F, 3) int
    joint_indices: np.ndarray  # (V, k) int
    joint_weights: np.ndarray  # (V, k) float, rows sum to 1
    bind_world: np.ndarray  # (22, 4, 4)


def _capsule(start: np.ndarray, end: np.ndarray, radius: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A capsule from ``start`` to ``end`` and each vertex's fraction along it (0 at start, 1 at end)."""
    axis = end - start
    length = float(np.linalg.norm(axis))
    mesh = trimesh.creation.capsule(height=max(length, 1e-4), radius=radius, count=list(CAPSULE_COUNT))
    along = (mesh.vertices[:, 2] / max(length, 1e-4)) + 0.5
    z = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    transform = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], z)
    transform[:3, 3] = (start + end) / 2.0
    mesh.apply_transform(transform)
    return mesh, np.clip(along, 0.0, 1.0)


def _stance_ankle_height(rig: Rig, toe: int) -> float:
    """How far the ankle stands above the toe joint while that foot stands (median over the frames whose toe is
    within :data:`STANCE_BAND` of its lowest), at least 0 and under the foot's length."""
    p, ankle = rig.positions, FEET[toe]
    standing = p[:, toe, 1] <= p[:, toe, 1].min() + STANCE_BAND
    height = float(np.median(p[standing, ankle, 1] - p[standing, toe, 1]))
    return float(np.clip(height, 0.0, 0.7 * np.linalg.norm(rig.offsets[toe])))


def _sole_points(rig: Rig, toe: int, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre-line points (heel, toe joint, toe tip) in the rest pose of a capsule of ``radius`` whose underside is
    the sole: the line through the toe joint that the ankle stands :func:`_stance_ankle_height` above once the
    foot is pitched flat. The rest pose holds the ankle-to-toe bone level, so that line is pitched by the same
    angle against it in the rest pose."""
    rest = rig.rest_world()
    ankle, tip = rest[FEET[toe]], rest[toe] + rig.end_sites[toe]
    length = max(float(np.linalg.norm(rest[toe] - ankle)), 1e-9)
    slope = _stance_ankle_height(rig, toe) / length  # the sole's rise per metre forward, in the rest pose
    up = np.array([0.0, radius, 0.0])
    tip_ahead = float(np.linalg.norm(tip - rest[toe]))
    return (ankle + up - [0.0, slope * length, 0.0], rest[toe] + up, tip + up + [0.0, slope * tip_ahead, 0.0])


def _weights(along: np.ndarray, driver: int, before: int | None, after: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Two influences per vertex: the bone's own joint, and the neighbour's joint inside the blend zones."""
    other = np.full(along.shape, driver)
    w_other = np.zeros_like(along)
    if before is not None:
        w = 0.5 * np.clip((BLEND_ZONE - along) / BLEND_ZONE, 0.0, 1.0)
        other, w_other = np.where(w > 0, before, other), w_other + w
    if after is not None:
        w = 0.5 * np.clip((along - (1.0 - BLEND_ZONE)) / BLEND_ZONE, 0.0, 1.0)
        other, w_other = np.where(w > 0, after, other), w_other + w
    return np.stack([np.full_like(other, driver), other], axis=-1), np.stack([1.0 - w_other, w_other], axis=-1)


def build_mannequin(rig: Rig) -> SkinnedMesh:
    """The mannequin for ``rig`` in its rest pose (which is also its bind pose)."""
    rest = rig.rest_world()
    pieces, indices, weights = [], [], []
    for child in range(1, NUM_JOINTS):
        driver = PARENTS[child]  # the joint whose rotation turns the bone driver -> child
        before = PARENTS[driver] if driver != 0 else None
        grandkids = [j for j in range(NUM_JOINTS) if PARENTS[j] == child]
        after = child if grandkids or child in END_SITE_LENGTHS else None
        start, end, radius = rest[driver], rest[child], BONE_RADII[child]
        if child in FEET:  # heel to toe joint, on the sole
            start, end = _sole_points(rig, child, radius)[:2]
        elif child in FEET.values():  # the shin's end cap stops at the ankle
            end = end + radius * (start - end) / max(float(np.linalg.norm(start - end)), 1e-9)
        mesh, along = _capsule(start, end, radius)
        idx, w = _weights(along, driver, before, after)
        pieces.append(mesh), indices.append(idx), weights.append(w)
    for leaf, radius in END_RADII.items():
        start, tip = rest[leaf], rest[leaf] + rig.end_sites[leaf]
        if leaf in FEET:  # toe joint to toe tip, on the sole
            start, tip = _sole_points(rig, leaf, radius)[1:]
        mesh, along = _capsule(start, tip, radius)
        idx, w = _weights(along, leaf, PARENTS[leaf], None)
        pieces.append(mesh), indices.append(idx), weights.append(w)

    body = trimesh.util.concatenate(pieces)  # one mesh prim; capsules overlap at the joints
    joint_indices = np.concatenate(indices).astype(np.int32)
    joint_weights = np.concatenate(weights)
    bind = np.tile(np.eye(4), (NUM_JOINTS, 1, 1))
    bind[:, 3, :3] = rest
    return SkinnedMesh(np.asarray(body.vertices), np.asarray(body.faces), joint_indices, joint_weights, bind)
