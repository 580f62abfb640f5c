"""MDM's foot contact loss on a real HumanML3D walk: small on the data itself, the size of a glide when the root
slides under planted feet, blind to padding, and differentiable into the channels that make the glide."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from simdiff.geometric_losses import foot_contact_loss
from simdiff.motion import FOOT_CONTACT, ROOT_LIN_VEL, RIC
from tests.conftest import shared_path

GLIDE = 1.0 / 20  # 1 m/s of extra forward root velocity, in metres per frame


@pytest.fixture(scope="module")
def walk() -> torch.Tensor:
    feats = np.load(shared_path("humanml3d", "new_joint_vecs", "012314.npy")).astype(np.float32)
    return torch.from_numpy(feats)[None]  # (1, T, 263)


def test_the_data_itself_costs_little_and_a_glide_costs_its_squared_speed_where_the_feet_stand(walk):
    own = float(foot_contact_loss(walk, walk))
    # HumanML3D labels a foot in contact below 0.002 m^2 of squared displacement per frame
    assert 0.0 < own < 0.002
    glide = walk.clone()
    glide[..., ROOT_LIN_VEL.start + 1] += GLIDE
    contact_share = float((walk[0, :-1, FOOT_CONTACT] > 0.5).float().mean())
    # the feet now move GLIDE further per frame in every contact frame: about GLIDE^2 more, weighed by contact
    assert float(foot_contact_loss(glide, walk)) == pytest.approx(own + contact_share * GLIDE ** 2, rel=0.35)
    assert float(foot_contact_loss(glide, walk)) > 3 * own
    # the labels are the target's: the same glide judged against a target that never stands costs nothing
    airborne = walk.clone()
    airborne[..., FOOT_CONTACT] = 0.0
    assert float(foot_contact_loss(glide, airborne)) == 0.0


def test_frames_outside_the_mask_do_not_count(walk):
    frames = walk.shape[1]
    mask = torch.zeros(1, frames, dtype=torch.bool)
    mask[:, : frames // 2] = True
    half = foot_contact_loss(walk[:, : frames // 2], walk[:, : frames // 2])
    padded = walk.clone()
    padded[:, frames // 2:, RIC] += 5.0  # garbage past the end of the clip, as in a padded batch
    torch.testing.assert_close(foot_contact_loss(padded, walk, mask), half)
    assert foot_contact_loss(padded, walk, mask).shape == (1,)


def test_the_gradient_reaches_the_root_velocity_and_the_joint_positions(walk):
    glide = walk.clone()
    glide[..., ROOT_LIN_VEL.start + 1] += GLIDE
    glide.requires_grad_(True)
    foot_contact_loss(glide, walk).sum().backward()
    assert glide.grad[..., ROOT_LIN_VEL].abs().sum() > 0 and glide.grad[..., RIC].abs().sum() > 0
    assert glide.grad[..., FOOT_CONTACT].abs().sum() == 0  # the prediction's own labels are not what is judged
