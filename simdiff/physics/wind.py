"""How the environment's wind becomes forces on the humanoid.

Application (our choice; the SimDiff paper gives the wind in newtons but not how it is applied): the wind vector
``(w_x, w_y)`` N acts on **every body segment that has mass**, at its centre of mass (``xfrc_applied``), i.e.
about 20 x the nominal force in total, like a drag force spread over the body's segments. A prototype measured
the alternatives (FACTS.md section 4): 10 N in total spread by mass (0.14 m/s^2) stayed inside the tracking
controller's own scatter and gave the wrong sign in 2 of 3 seeds; 10 N per segment gave the right sign in 3 of 3.
A user who wants a total force F divides it by :func:`segment_count`.

Direction: w_x along +X (the body's left at frame 0) and w_y along +Z (its facing at frame 0) of the clip's
canonical frame, turned into the input's frame with the clip's frame-0 facing (HumanML3D's definition: across =
(r_hip - l_hip) + (r_shoulder - l_shoulder), forward = Y x across), so a clip that is not canonical gets the same
wind relative to its starting pose as its canonical version would.
"""
from __future__ import annotations

import mujoco
import numpy as np

from simdiff.physics.frames import to_mujoco
from simdiff.skeleton import FACE_JOINTS

_UP = np.array([0.0, 1.0, 0.0])


def canonical_axes(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(left, forward) unit vectors (Y-up input frame) of the canonical X and Z axes, from frame 0's facing."""
    r_hip, l_hip, r_sh, l_sh = FACE_JOINTS
    frame = np.asarray(joints[0], dtype=np.float64)
    across = (frame[r_hip] - frame[l_hip]) + (frame[r_sh] - frame[l_sh])
    forward = np.cross(_UP, across)
    norm = np.linalg.norm(forward)
    forward = forward / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
    return np.cross(_UP, forward), forward


def wind_vector(joints: np.ndarray, wind: tuple[float, float]) -> np.ndarray:
    """The wind (w_x, w_y) as a 3-D force (N) in the MuJoCo world frame for this clip."""
    left, forward = canonical_axes(joints)
    return to_mujoco(wind[0] * left + wind[1] * forward)


def segment_count(model: mujoco.MjModel) -> int:
    """Number of bodies the wind acts on (those with mass)."""
    return int((model.body_mass[1:] > 0).sum())


def wind_wrench(model: mujoco.MjModel, force: np.ndarray) -> np.ndarray:
    """(nbody, 6) ``xfrc_applied`` rows: ``force`` (3,) on every body with mass, no torque."""
    wrench = np.zeros((model.nbody, 6))
    wrench[model.body_mass > 0, :3] = force
    wrench[0] = 0.0  # the world body
    return wrench
