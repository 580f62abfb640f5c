"""MDM's geometric training losses on the joints recovered from predicted features (MDM paper, section 4).

MDM's plain loss is an L2 on the normalised features; nothing in it ties the root's velocity channels to the
root-relative joint positions, which are two separate outputs of the network. A small model then learns legs that
step in place while the root slides: the bundled model's walks move their toes about as fast as the pelvis
(1.5 m/s against 1.5) where a real walk stands each foot still 70% of the time. MDM's foot contact loss measures
that in the joints :func:`simdiff.motion.features_to_joints` recovers, where the root trajectory and the
root-relative positions add up:

    L_foot = 1/(N-1) sum_i || (FK(x0_hat)_{i+1} - FK(x0_hat)_i) * f_i ||^2

with f_i the ground truth's foot contact labels (ankles and toes, HumanML3D's channels 259:263) and the velocity
in metres per frame. Inputs are de-normalised (B, T, 263) features (torch, differentiable); one value per sample.
"""
from __future__ import annotations

import torch

from simdiff.motion import FOOT_CONTACT, features_to_joints
from simdiff.skeleton import FOOT_JOINTS

#: A contact label above this is "in contact" (HumanML3D's labels are 0 or 1; a prediction's are not).
CONTACT_LABEL = 0.5


def foot_contact_loss(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None
                      ) -> torch.Tensor:
    """Squared world-frame velocity of the predicted feet (ankles and toes) at the frames where the target's
    contact labels say they stand, averaged over valid frame pairs and the four joints; shape [B].

    ``prediction``, ``target``: (B, T, 263) de-normalised features; ``mask``: (B, T) bool, valid frames (a pair
    counts when both its frames are valid). The labels are HumanML3D's order, left ankle, left toe, right ankle,
    right toe, which is :data:`~simdiff.skeleton.FOOT_JOINTS`'s.
    """
    feet = features_to_joints(prediction)[..., list(FOOT_JOINTS), :]  # (B, T, 4, 3)
    step = (feet[:, 1:] - feet[:, :-1]).pow(2).sum(-1)  # (B, T-1, 4) squared metres per frame
    contact = (target[:, :-1, FOOT_CONTACT] > CONTACT_LABEL).to(step.dtype)
    pair = torch.ones_like(step[..., 0]) if mask is None else (mask[:, 1:] & mask[:, :-1]).to(step.dtype)
    weight = contact * pair[..., None]
    return (step * weight).sum((1, 2)) / (pair.sum(1) * len(FOOT_JOINTS)).clamp(min=1.0)
