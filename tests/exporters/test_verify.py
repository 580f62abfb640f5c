"""exporters.verify accepts what we write and catches the silent failures of FACTS.md section 7."""
from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from exporters import write_bvh, write_npz, write_usd
from exporters.verify import verify
from simdiff.errors import ExportError


@pytest.mark.parametrize("suffix", [".usda", ".usdz", ".bvh", ".npz"])
def test_our_files_pass(walk, tmp_path, suffix):
    writer = {".bvh": write_bvh, ".npz": write_npz}.get(suffix, write_usd)
    result = verify(writer(walk, tmp_path / f"walk{suffix}"), walk)
    assert result.ok, result.problems
    assert result.frames == walk.num_frames and result.fps == 20.0 and result.max_error_m < 1e-5
    assert result.to_dict()["ok"] is True


def test_usd_without_scales_is_caught(walk, tmp_path):
    """Blender imports such a file as the rest pose and reports FINISHED; AnimQuery returns no transforms."""
    path = write_usd(walk, tmp_path / "walk.usda")
    stage = Usd.Stage.Open(str(path))
    UsdSkel.Animation(stage.GetPrimAtPath("/Motion/Animation")).GetScalesAttr().Block()
    stage.Save()
    result = verify(path, walk)
    assert not result.ok and any("AnimQuery" in p for p in result.problems)


def test_wrong_motion_or_fps_is_caught(walk, tmp_path):
    path = write_bvh(walk, tmp_path / "walk.bvh")
    shifted = walk.replace(joints=np.asarray(walk.joints) + [0.0, 0.01, 0.0])
    assert not verify(path, shifted).ok
    npz_path = write_npz(walk, tmp_path / "walk.npz", fps=30)
    assert any("fps" in p for p in verify(npz_path, walk).problems)
    assert verify(npz_path, walk, fps=30).ok


def test_pickled_npz_is_caught(walk, tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, joints=np.asarray(walk.joints), text=np.array(["x"], dtype=object))
    result = verify(path, walk)
    assert not result.ok and "allow_pickle" in result.problems[0]


def test_unknown_suffix(walk, tmp_path):
    with pytest.raises(ExportError, match=".fbx"):
        verify(tmp_path / "walk.fbx", walk)
