"""PhysDiff: projection steps, the decode -> project -> re-encode plumbing on a real clip, and real MuJoCo."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from tests.conftest import shared_path
from simdiff.diffusion import ChainState, make_sampler
from simdiff.errors import ConfigError, InvalidMotionError
from simdiff.motion import features_to_joints
from simdiff.physdiff import PhysicsProjectionHook, physdiff_sample, projection_steps


@dataclasses.dataclass
class Result:
    joints: np.ndarray
    success: bool = True
    tracked: bool = True
    reason: str = ""


def identity_projection(joints, env, mode, seed):
    """The projection of a motion that is already physical: itself (an exact operator, not a physics stand-in)."""
    return Result(np.asarray(joints))


@pytest.fixture(scope="module")
def real_clip():
    """HumanML3D clip 012314 as MDM sees it: normalised features in [1, 263, 1, T], and the stats."""
    feats = np.load(shared_path("humanml3d", "new_joint_vecs", "012314.npy"))
    mean = np.load(shared_path("humanml3d", "Mean.npy"))
    std = np.load(shared_path("humanml3d", "Std.npy"))
    x0 = torch.from_numpy((feats - mean) / std).float().T[None, :, None, :]
    return x0, mean, std, feats


def test_paper_projection_steps():
    assert projection_steps("ddim50") == (3, 2, 1, 0)  # End4/Space1
    assert projection_steps("ddpm1000") == (60, 40, 20, 0)
    assert projection_steps(make_sampler("ddim:25")) == (3, 2, 1, 0)


def test_hook_round_trip_through_joints_keeps_a_physical_motion(real_clip):
    x0, mean, std, feats = real_clip
    hook = PhysicsProjectionHook(None, mean, std, steps=[0], project=identity_projection)
    assert hook(x0, 1, 14) is None  # not a projection step
    out = hook(x0, 0, 0)
    assert out.shape == x0.shape and out.dtype == x0.dtype
    back = out[0, :, 0, :].T.numpy() * std + mean
    # Decoding, re-encoding (with the extrapolated last frame) and renormalising lose nothing that matters.
    np.testing.assert_allclose(features_to_joints(back), features_to_joints(feats), atol=1e-4)
    assert [(r.index, r.t, r.sample, r.success) for r in hook.records] == [(0, 0, 0, True)]


def test_hook_leaves_frames_past_each_length_alone(real_clip):
    x0, mean, std, _ = real_clip
    batch = torch.cat([x0, x0])

    def play_backwards(joints, env, mode, seed):
        return Result(np.ascontiguousarray(np.asarray(joints)[::-1]))

    out = PhysicsProjectionHook(None, mean, std, steps=[0], lengths=[40, 170], project=play_backwards)(batch, 0, 0)
    assert torch.equal(out[0, :, :, 40:], batch[0, :, :, 40:])  # padding: as the model predicted it
    assert (out[0, :, :, :40] - batch[0, :, :, :40]).abs().max() > 0.1
    assert (out[1] - batch[1]).abs().max() > 0.1


def test_a_refused_projection_keeps_the_models_x0(real_clip):
    x0, mean, std, _ = real_clip

    def refuse(joints, env, mode, seed):
        raise InvalidMotionError("joints: teleporting root")

    hook = PhysicsProjectionHook(None, mean, std, steps=[0], project=refuse)
    assert torch.equal(hook(x0, 0, 0), x0)
    assert hook.records[0].success is None and "teleporting" in hook.records[0].reason


def test_require_tracked_keeps_the_models_x0_where_the_rollout_failed(real_clip):
    x0, mean, std, _ = real_clip

    def fall(joints, env, mode, seed):
        return Result(np.asarray(joints)[::-1].copy(), success=False, tracked=False, reason="fell at 1.2 s")

    assert torch.equal(PhysicsProjectionHook(None, mean, std, [0], require_tracked=True, project=fall)(x0, 0, 0), x0)
    assert not torch.equal(PhysicsProjectionHook(None, mean, std, [0], project=fall)(x0, 0, 0), x0)


def test_physdiff_sample_checks_its_steps():
    with pytest.raises(ConfigError, match="not steps"):
        physdiff_sample(lambda x, t: x, (1, 263, 1, 4), None, np.zeros(263), np.ones(263), "ddim:10", steps=[10])
    # going on from a plain chain's state past a projection step would skip that projection
    late = ChainState("ddim:10", 2, torch.zeros(1, 263, 1, 4), torch.Generator().get_state())
    with pytest.raises(ConfigError, match=r"skips the projection steps \[3\]"):
        physdiff_sample(lambda x, t: x, (1, 263, 1, 4), None, np.zeros(263), np.ones(263), "ddim:10",
                        torch.Generator(), start=late)


def test_physdiff_with_real_physics_projects_the_last_steps(real_clip):
    physics = pytest.importorskip("simdiff.physics")
    if not hasattr(physics, "project"):
        pytest.skip("simdiff.physics.project not available yet")
    x0, mean, std, _ = real_clip
    short = x0[..., :30].contiguous()  # 1.5 s keeps the default tier fast
    calls = []
    out, hook = physdiff_sample(lambda x, t: short.clone(), short.shape, physics.Environment(), mean, std,
                                "ddim:6", torch.Generator().manual_seed(0), steps=[1, 0], mode="fast",
                                progress=lambda s, n: calls.append(s))
    assert calls == list(range(1, 7))
    assert [(r.index, r.sample) for r in hook.records] == [(1, 0), (0, 0)]
    assert hook.projection_seconds > 0
    assert out.shape == short.shape and torch.isfinite(out).all()
    assert not torch.equal(out, short)  # DDIM lands on the last x0: the projection's, not the model's
