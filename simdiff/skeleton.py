"""The 22-joint HumanML3D skeleton (SMPL body order): the one place its constants live.

Everything else in the project (representation, IK, physics body, exporters) reads these names.
Values follow HumanML3D's ``paramUtil.py`` exactly; the template bone lengths are frame 0 of raw clip
000021 (HumanML3D's retargeting target), copied here so the package never needs external data at run time.
"""
from __future__ import annotations

import numpy as np

#: Frames per second of the HumanML3D representation and of every generated motion.
FPS: int = 20

#: Longest motion the MDM loader and our generator accept (9.8 s at 20 fps).
MAX_FRAMES: int = 196

NUM_JOINTS: int = 22

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)

#: Parent of each joint (-1 for the root). Every parent index is smaller than its child's.
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

#: HumanML3D's t2m_kinematic_chain: right leg, left leg, spine to head, right arm, left arm.
KINEMATIC_CHAINS: tuple[tuple[int, ...], ...] = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)

#: Unit bone directions of the rest pose (t2m_raw_offsets): +X is the body's left, arms hang down.
RAW_OFFSETS: np.ndarray = np.array(
    [
        [0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0], [0, 1, 0], [0, -1, 0],
        [0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 1, 0], [1, 0, 0], [-1, 0, 0], [0, 0, 1],
        [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0], [0, -1, 0],
    ],
    dtype=np.float64,
)
RAW_OFFSETS.setflags(write=False)

#: World positions of the first 22 joints of HumanML3D's target skeleton (clip 000021, frame 0), metres.
TEMPLATE_JOINTS: np.ndarray = np.array(
    [
        [-0.0327788, 0.98458833, 0.822034], [-0.05078007, 0.89980787, 0.76624447],
        [-0.02962391, 0.89325494, 0.88304722], [-0.08273922, 1.10629106, 0.82364768],
        [-0.04644012, 0.5086481, 0.72249037], [-0.05053192, 0.50602341, 0.92619175],
        [-0.05622419, 1.24677181, 0.81555152], [-0.12119459, 0.08446693, 0.76096737],
        [-0.10520601, 0.0855605, 0.88885617], [-0.05220288, 1.30397677, 0.81701243],
        [-0.00019542, 0.0287044, 0.70797598], [0.02913572, 0.02719998, 0.91839272],
        [-0.06975682, 1.52256632, 0.82242566], [-0.07016854, 1.41779661, 0.74201316],
        [-0.05898407, 1.42348433, 0.89594656], [-0.0015961, 1.59136105, 0.78723359],
        [-0.10370944, 1.40160036, 0.61577946], [-0.05560304, 1.42146373, 1.01886785],
        [-0.13465546, 1.14674294, 0.60824108], [-0.09778346, 1.1646477, 1.05738544],
        [-0.05406395, 0.89485812, 0.57958305], [-0.00918275, 0.9147476, 1.10771561],
    ],
    dtype=np.float64,
)
TEMPLATE_JOINTS.setflags(write=False)


def bone_lengths(joints: np.ndarray) -> np.ndarray:
    """Length of the bone ending at each joint (0 for the root); ``joints`` is (..., 22, 3)."""
    joints = np.asarray(joints, dtype=np.float64)
    parents = np.array(PARENTS[1:])
    lengths = np.zeros(joints.shape[:-1])
    lengths[..., 1:] = np.linalg.norm(joints[..., 1:, :] - joints[..., parents, :], axis=-1)
    return lengths


#: Template bone lengths (metres), the ones HumanML3D retargets every clip to.
TEMPLATE_BONE_LENGTHS: np.ndarray = bone_lengths(TEMPLATE_JOINTS)
TEMPLATE_BONE_LENGTHS.setflags(write=False)

#: Rest offsets of the template (raw direction times template length): HumanML3D's ``tgt_offsets``.
TEMPLATE_OFFSETS: np.ndarray = RAW_OFFSETS * TEMPLATE_BONE_LENGTHS[:, None]
TEMPLATE_OFFSETS.setflags(write=False)

LEFT_FOOT: tuple[int, int] = (7, 10)  # left ankle, left foot
RIGHT_FOOT: tuple[int, int] = (8, 11)  # right ankle, right foot
FOOT_JOINTS: tuple[int, ...] = (7, 10, 8, 11)
#: Left/right joint pairs (hip, knee, ankle, foot, collar, shoulder, elbow, wrist); the spine has none.
LEFT_RIGHT_PAIRS: tuple[tuple[int, int], ...] = ((1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19),
                                                 (20, 21))
#: Joint order of the mirror image: joint i of a mirrored motion is joint MIRROR_JOINTS[i] of the original with x
#: negated (+X is the body's left, so a reflection in the body's sagittal plane swaps every pair).
MIRROR_JOINTS: tuple[int, ...] = tuple(
    next((b if j == a else a for a, b in LEFT_RIGHT_PAIRS if j in (a, b)), j) for j in range(NUM_JOINTS))
#: r_hip, l_hip, r_shoulder, l_shoulder: HumanML3D's face_joint_indx, used to find the facing direction.
FACE_JOINTS: tuple[int, int, int, int] = (2, 1, 17, 16)
#: Joints whose bone lengths set the leg-length ratio in retargeting (right knee, right ankle).
LEG_SCALE_JOINTS: tuple[int, int] = (5, 8)
#: Floor-contact threshold on squared per-frame displacement (HumanML3D feet_thre).
FOOT_CONTACT_THRESHOLD: float = 0.002


def children(joint: int) -> tuple[int, ...]:
    """Direct children of ``joint``."""
    return tuple(i for i, p in enumerate(PARENTS) if p == joint)
