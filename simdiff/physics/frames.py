"""The one place that converts between the HumanML3D motion frame and MuJoCo's world frame.

HumanML3D: metres, Y up, +Z the initial facing direction, +X the body's left (right-handed).
MuJoCo (our humanoid): metres, Z up, +X forward, +Y the body's left (right-handed, the MuJoCo convention).

The map is the cyclic axis permutation (x, y, z)_h -> (z, x, y)_mj, a proper rotation (determinant +1), so
cross products, handedness and lengths are preserved. It acts the same on points, directions and forces.
"""
from __future__ import annotations

import numpy as np

# Column i of the motion frame lands on MuJoCo axis _TO_MJ[i]: h_x -> mj_y, h_y -> mj_z, h_z -> mj_x.
_H_TO_MJ = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def to_mujoco(vectors: np.ndarray) -> np.ndarray:
    """HumanML3D (..., 3) points or vectors -> MuJoCo world frame (..., 3), float64."""
    return np.asarray(vectors, dtype=np.float64) @ _H_TO_MJ.T


def from_mujoco(vectors: np.ndarray) -> np.ndarray:
    """MuJoCo world-frame (..., 3) points or vectors -> HumanML3D frame (..., 3), float64."""
    return np.asarray(vectors, dtype=np.float64) @ _H_TO_MJ


def gravity_vector(g_z: float) -> np.ndarray:
    """MuJoCo ``opt.gravity`` for the physics frame's vertical component g_z (negative pulls down)."""
    return np.array([0.0, 0.0, float(g_z)])
