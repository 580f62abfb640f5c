"""USD: golden text, pxr read-back at every frame, validation, the skinned body, options and bad input."""
from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import trimesh
from golden_text import assert_matches_golden
from pxr import Sdf, Usd, UsdGeom, UsdSkel, UsdValidation

from exporters import usd, write_usd
from exporters.rig import MIXAMO_NAMES, dfs_order
from exporters.verify import verify_usd
from simdiff import Motion
from simdiff.errors import ExportError, InvalidMotionError, MissingAssetError
from simdiff.skeleton import JOINT_NAMES, PARENTS


def skel_query(stage):
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetDefaultPrim())
    cache.Populate(root, Usd.PrimDefaultPredicate)
    return cache, cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Motion/Skeleton")))


def world_joints(stage, frames, start=0.0):
    _, query = skel_query(stage)
    out = np.zeros((frames, 22, 3))
    for i in range(frames):
        out[i, dfs_order()] = np.array(query.ComputeJointSkelTransforms(Usd.TimeCode(start + i)))[:, 3, :3]
    return out


def test_golden_usda(short_walk, tmp_path):
    path = write_usd(short_walk, tmp_path / "short_walk.usda", body="none")
    assert_matches_golden(path.read_text(), "short_walk.usda", tolerance=2e-6)


def test_layout_and_metadata(walk, tmp_path):
    stage = Usd.Stage.Open(str(write_usd(walk, tmp_path / "walk.usda")))
    assert stage.GetDefaultPrim().IsA(UsdSkel.Root)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    layer = stage.GetRootLayer()
    assert layer.timeCodesPerSecond == layer.framesPerSecond == 20.0
    assert (layer.startTimeCode, layer.endTimeCode) == (0.0, 39.0)
    skeleton = UsdSkel.Skeleton(stage.GetPrimAtPath("/Motion/Skeleton"))
    assert skeleton.GetPrim().HasAPI(UsdSkel.BindingAPI)
    assert UsdSkel.BindingAPI(skeleton).GetAnimationSourceRel().GetTargets() == [Sdf.Path("/Motion/Animation")]
    for prim in (stage.GetDefaultPrim(), skeleton.GetPrim()):  # skeleton space is the motion's frame
        assert not UsdGeom.Xformable(prim).GetOrderedXformOps()
    tokens = list(skeleton.GetJointsAttr().Get())
    assert tokens[:5] == ["pelvis", "pelvis/left_hip", "pelvis/left_hip/left_knee",
                          "pelvis/left_hip/left_knee/left_ankle", "pelvis/left_hip/left_knee/left_ankle/left_foot"]
    assert sorted(t.split("/")[-1] for t in tokens) == sorted(JOINT_NAMES)
    for token in tokens:  # depth-first: each joint's parent is listed before it
        parent = token.rpartition("/")[0]
        assert not parent or tokens.index(parent) < tokens.index(token)
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Motion/Animation"))
    for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
        assert attr.GetTimeSamples() == [float(i) for i in range(40)]
    custom = layer.customLayerData["simdiff"]
    assert custom["text"] == "a person walks forward" and custom["seed"] == "7"
    assert '"gravity": -9.81' in custom["physics"]


def test_rest_and_bind_transforms(walk, tmp_path):
    stage = Usd.Stage.Open(str(write_usd(walk, tmp_path / "walk.usdc")))
    skeleton = UsdSkel.Skeleton(stage.GetPrimAtPath("/Motion/Skeleton"))
    rest = np.array(skeleton.GetRestTransformsAttr().Get())
    bind = np.array(skeleton.GetBindTransformsAttr().Get())
    order = dfs_order()
    position = {j: i for i, j in enumerate(order)}
    # bindTransforms are world = the rest (local) transforms composed down the hierarchy.
    for i, j in enumerate(order):
        expected = rest[i] if j == 0 else rest[i] @ bind[position[PARENTS[j]]]
        np.testing.assert_allclose(bind[i], expected, atol=1e-6)
    assert bind[:, 3, 1].min() >= -1e-6  # the rest pose stands on the floor


@pytest.mark.parametrize("options, suffix", [({}, ".usda"), ({"up_axis": "Z", "units": "cm"}, ".usdc"),
                                             ({"start_time_code": 1.0}, ".usdz"), ({"names": "mixamo"}, ".usd")])
def test_skeleton_query_matches_joints_at_every_frame(walk, tmp_path, options, suffix):
    path = write_usd(walk, tmp_path / f"walk{suffix}", **options)
    stage = Usd.Stage.Open(str(path))
    read = world_joints(stage, walk.num_frames, options.get("start_time_code", 0.0))
    expected = np.asarray(walk.joints, np.float64)
    if options.get("up_axis") == "Z":
        expected = np.stack([expected[..., 0], -expected[..., 2], expected[..., 1]], axis=-1)
    if options.get("units") == "cm":
        expected = expected * 100.0
    np.testing.assert_allclose(read, expected, atol=1e-6 * (100 if "units" in options else 1))
    _, query = skel_query(stage)
    for i in range(walk.num_frames):
        assert len(query.GetAnimQuery().ComputeJointLocalTransforms(Usd.TimeCode(options.get("start_time_code", 0.0) + i))) == 22
    if options.get("names") == "mixamo":
        assert sorted(t.split("/")[-1] for t in query.GetJointOrder()) == sorted(MIXAMO_NAMES)
    result = verify_usd(path, walk)
    assert result.ok, result.problems


def test_usd_validation_reports_no_errors(walk, tmp_path):
    stage = Usd.Stage.Open(str(write_usd(walk, tmp_path / "walk.usda")))
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) > 10
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    assert [e.GetMessage() for e in errors if e.GetType() == UsdValidation.ValidationErrorType.Error] == []


def test_real_mocap_is_reproduced_exactly(mocap_joints_dir, tmp_path):
    from tests.exporters.conftest import make_motion

    motion = make_motion(np.load(mocap_joints_dir / "cmu_131_03_joints22.npy"))
    path = write_usd(motion, tmp_path / "hop.usdc", fps=30)
    result = verify_usd(path, motion, fps=30)
    assert result.ok and result.max_error_m < 1e-6, result


def skinned_points(stage, time):
    cache, query = skel_query(stage)
    mesh = stage.GetPrimAtPath("/Motion/Body")
    skinning = cache.GetSkinningQuery(mesh)
    points = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
    xforms = query.ComputeSkinningTransforms(time)
    assert skinning.ComputeSkinnedPoints(xforms, points, time)
    return np.array(points)


def test_mannequin_is_bound_and_follows_the_joints(walk, tmp_path):
    stage = Usd.Stage.Open(str(write_usd(walk, tmp_path / "walk.usda")))
    mesh = stage.GetPrimAtPath("/Motion/Body")
    binding = UsdSkel.BindingAPI(mesh)
    assert mesh.HasAPI(UsdSkel.BindingAPI)
    assert binding.GetSkeletonRel().GetTargets() == [Sdf.Path("/Motion/Skeleton")]
    indices, weights = binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()
    assert indices.GetInterpolation() == weights.GetInterpolation() == "vertex"
    assert indices.GetElementSize() == weights.GetElementSize() == 2
    w = np.array(weights.Get()).reshape(-1, 2)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    for frame in (0, 17, 39):  # every joint sits inside the deformed body, and the body stays near the joints
        points = skinned_points(stage, Usd.TimeCode(frame))
        joints = np.asarray(walk.joints[frame], np.float64)
        nearest = np.linalg.norm(points[:, None] - joints[None], axis=-1)
        assert nearest.min(axis=0).max() < 0.13
        assert nearest.min(axis=1).max() < 0.25


def test_the_mannequin_stands_on_the_floor_not_in_it(tmp_path):
    """A real HumanML3D clip (its floor is its lowest joint): the skinned body's underside follows the joints down
    to the floor. Round capsules about the foot bones sank the soles 45-53 mm below it in every frame."""
    from tests.conftest import shared_path

    joints = np.load(shared_path("humanml3d", "new_joints", "012314.npy")).astype(np.float32)
    stage = Usd.Stage.Open(str(write_usd(Motion(joints), tmp_path / "clip.usdc")))
    frames = range(0, len(joints), 3)
    lowest = np.array([skinned_points(stage, Usd.TimeCode(f))[:, 1].min() for f in frames])
    below_floor = joints[:, :, 1].min() - lowest
    assert np.percentile(below_floor, 90) < 0.01 and np.median(below_floor) < 0.005, below_floor
    under_joints = joints[list(frames), :, 1].min(axis=1) - lowest  # the soles' thickness under the lowest joint
    assert np.median(under_joints) < 0.01 and under_joints.min() > -0.001


def write_synthetic_smpl(path, rest_joints):
    """An SMPL-format model file (plain numpy arrays, as smplx reads them): a small sphere at each joint,
    skinned rigidly to it, and a J_regressor that averages each sphere back to its centre."""
    sphere = trimesh.creation.icosphere(subdivisions=1, radius=0.02)
    n = len(sphere.vertices)
    vertices = np.concatenate([sphere.vertices + c for c in rest_joints])
    faces = np.concatenate([sphere.faces + i * n for i in range(24)])
    weights = np.kron(np.eye(24), np.ones((n, 1)))
    parents = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]
    model = {
        "v_template": vertices, "f": faces.astype(np.int64), "weights": weights, "J_regressor": weights.T / n,
        "shapedirs": np.zeros((len(vertices), 3, 10)), "posedirs": np.zeros((len(vertices), 3, 207)),
        "kintree_table": np.array([[2**32 - 1] + parents[1:], list(range(24))], dtype=np.int64),
    }
    with open(path, "wb") as fh:
        pickle.dump(model, fh)


def smpl_like_rest() -> np.ndarray:
    from exporters.amass import SMPL_NEUTRAL_REST

    hands = SMPL_NEUTRAL_REST[[20, 21]] + [[0.08, 0.0, 0.0], [-0.08, 0.0, 0.0]]
    return np.concatenate([SMPL_NEUTRAL_REST, hands])


def test_smpl_body_from_a_synthetic_model_file(walk, tmp_path):
    model = tmp_path / "SMPL_NEUTRAL.pkl"
    write_synthetic_smpl(model, smpl_like_rest())
    stage = Usd.Stage.Open(str(write_usd(walk, tmp_path / "smpl.usda", body="smpl", smpl_model=tmp_path)))
    n = len(np.array(stage.GetPrimAtPath("/Motion/Body").GetAttribute("points").Get())) // 24
    for frame in (0, 23, 39):
        centres = skinned_points(stage, Usd.TimeCode(frame)).reshape(24, n, 3).mean(axis=1)
        # Each sphere is glued to its joint at SMPL's rest position, so it must land on our joint.
        np.testing.assert_allclose(centres[:22], walk.joints[frame], atol=1e-4)


def test_smpl_body_missing_files_say_what_to_do(walk, tmp_path):
    with pytest.raises(MissingAssetError, match="SMPL_NEUTRAL.pkl"):
        write_usd(walk, tmp_path / "smpl.usda", body="smpl", smpl_model=tmp_path / "models")
    with pytest.raises(ExportError, match="smpl_model"):
        write_usd(walk, tmp_path / "smpl.usda", body="smpl")
    assert not list(tmp_path.iterdir())


def test_bad_input_and_options(walk, tmp_path):
    with pytest.raises(InvalidMotionError):
        Motion(joints=np.full((10, 22, 3), np.nan))
    with pytest.raises(InvalidMotionError):
        Motion(joints=np.zeros((0, 22, 3)))
    tampered = walk.replace()
    object.__setattr__(tampered, "joints", np.full((10, 22, 3), np.nan, dtype=np.float32))
    with pytest.raises(ExportError, match="NaN"):
        write_usd(tampered, tmp_path / "x.usda")
    with pytest.raises(ExportError, match="simdiff.Motion"):
        write_usd(np.zeros((10, 22, 3)), tmp_path / "x.usda")
    with pytest.raises(ExportError, match="does not exist"):
        write_usd(walk, tmp_path / "missing" / "x.usda")
    with pytest.raises(ExportError, match=".usda"):
        write_usd(walk, tmp_path / "x.fbx")
    with pytest.raises(ExportError, match="up_axis"):
        write_usd(walk, tmp_path / "x.usda", up_axis="X")
    with pytest.raises(ExportError, match="fps"):
        write_usd(walk, tmp_path / "x.usda", fps=29.97)
    with pytest.raises(TypeError, match="upaxis"):
        write_usd(walk, tmp_path / "x.usda", upaxis="Z")  # keyword-only: a misspelt option fails
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into read-only folders")
def test_read_only_folder(walk, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(ExportError, match="not writable"):
            write_usd(walk, folder / "x.usda")
    finally:
        folder.chmod(0o700)


def test_failed_write_leaves_no_file(walk, tmp_path, monkeypatch):
    (tmp_path / "walk.usda").write_text("old")

    def broken_export(self, path, *args, **kwargs):
        with open(path, "w") as fh:
            fh.write("#usda 1.0\n(")  # half a file, then the disk fills up
        raise OSError("disk full")

    monkeypatch.setattr(Sdf.Layer, "Export", broken_export)
    with pytest.raises(OSError, match="disk full"):
        write_usd(walk, tmp_path / "walk.usda")
    assert [p.name for p in tmp_path.iterdir()] == ["walk.usda"]
    assert (tmp_path / "walk.usda").read_text() == "old"
