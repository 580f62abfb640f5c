"""simdiff.mocap and simdiff.bvh_reader on the real CMU BVH files in ../shared, plus files written here."""
from __future__ import annotations

from pathlib import Path

import bvhio
import numpy as np
import pytest

from simdiff import rotations as rot
from simdiff.bvh_reader import BvhClip, read_bvh
from simdiff.errors import MocapFormatError
from simdiff.mocap import NAME_MAPS, UNIT_SCALES, load_mdm_results, load_motion, register_name_map
from simdiff.motion import canonicalize
from simdiff.skeleton import JOINT_NAMES, PARENTS, TEMPLATE_JOINTS
from tests.conftest import shared_path

CMU = ["cmu_02_01", "cmu_12_01", "cmu_131_03"]


def bvh_path(name: str) -> Path:
    return shared_path("mocap", "bvh", f"{name}.bvh")


def write_bvh(path: Path, clip: BvhClip, orders: dict[int, str] | None = None, positions_on: tuple[int, ...] = (),
              names: dict[str, str] | None = None, frames: slice = slice(None), root_pre: np.ndarray | None = None,
              trans_scale: float = 1.0) -> Path:
    """Write ``clip`` back as BVH with chosen rotation orders per joint, position channels on chosen joints,
    renamed joints, a frame subset, or a world rotation applied at the root."""
    quats, trans = clip.local_transforms()
    quats, trans = quats[frames], trans[frames] * trans_scale
    if root_pre is not None:
        quats[:, 0] = rot.quat_mul(rot.matrix_to_quat(root_pre), quats[:, 0])
        trans[:, 0] = trans[:, 0] @ root_pre.T
    orders = orders or {}
    names = names or {}
    children = {j: [k for k, p in enumerate(clip.parents) if p == j] for j in range(len(clip.names))}
    lines, columns = ["HIERARCHY"], []

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        if clip.names[j].endswith("_End") and not clip.channels[j]:
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in clip.offsets[j] * trans_scale)}", f"{pad}}}"])
            return
        kind = "ROOT" if clip.parents[j] < 0 else "JOINT"
        order = orders.get(j, "ZYX")
        chans = (["Xposition", "Yposition", "Zposition"] if kind == "ROOT" or j in positions_on else [])
        chans += [f"{a}rotation" for a in order]
        lines.extend([f"{pad}{kind} {names.get(clip.names[j], clip.names[j])}", f"{pad}{{",
                      f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in clip.offsets[j] * trans_scale)}",
                      f"{pad}  CHANNELS {len(chans)} {' '.join(chans)}"])
        angles = rot.quat_to_euler(quats[:, j], order, degrees=True)
        if chans[0] == "Xposition":
            columns.append(trans[:, j])
        columns.append(angles)
        for k in children[j]:
            emit(k, depth + 1)
        lines.append(f"{pad}}}")

    emit(0, 0)
    data = np.concatenate(columns, 1)
    lines += ["MOTION", f"Frames: {len(data)}", f"Frame Time: {clip.frame_time * (frames.step or 1):.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")
    return path


def template_bvh(path: Path, names: tuple[str, ...], frames: int = 30) -> Path:
    """A BVH of the template skeleton (metres, SMPL hierarchy) with a gentle sway, under the given joint names."""
    offsets = TEMPLATE_JOINTS.copy()
    offsets[1:] -= TEMPLATE_JOINTS[list(PARENTS[1:])]
    children = {j: [k for k, p in enumerate(PARENTS) if p == j] for j in range(22)}
    t = np.linspace(0, 1, frames)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        lines.extend([f"{pad}{'ROOT' if j == 0 else 'JOINT'} {names[j]}", f"{pad}{{",
                      f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in (offsets[j] if j else [0, 0, 0]))}",
                      f"{pad}  CHANNELS {6 if j == 0 else 3} {'Xposition Yposition Zposition ' if j == 0 else ''}"
                      f"Zrotation Xrotation Yrotation"])
        for k in children[j]:
            emit(k, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 0 0.05", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.05"]
    for i in range(frames):
        row = list(TEMPLATE_JOINTS[0] + [0.5 * t[i], 0, 0]) + [0, 0, 0]
        row += [10 * np.sin(3 * t[i]), 5 * t[i], 0] * 21
        lines.append(" ".join(f"{v:.6f}" for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def cmu_clip() -> BvhClip:
    return read_bvh(bvh_path("cmu_02_01"))


# ------------------------------------------------------------------------------------------------- real clips
@pytest.mark.parametrize("name", CMU)
def test_bvh_loads_reproduce_the_shared_joints22_conversion(name):
    motion = load_motion(bvh_path(name))
    reference = np.load(shared_path("mocap", "joints22", f"{name}_joints22.npy"))
    assert motion.fps == 20 and motion.meta["units"] == "cgspeed" and motion.meta["up_axis"] == "y"
    assert motion.meta["name_map"] == ("cmu_3dsmax" if name == "cmu_131_03" else "cmu")
    np.testing.assert_allclose(motion.joints, canonicalize(reference, retarget=False), atol=1e-4)


@pytest.mark.parametrize("name", CMU)
def test_real_clips_have_human_size_and_stand_on_the_floor(name):
    joints = load_motion(bvh_path(name)).joints
    # Pelvis and leg length of an adult; the CMU skeleton's head sits low (its trunk is short), see the report.
    assert 0.85 < np.median(joints[:, 0, 1]) < 1.05
    legs = np.linalg.norm(joints[:, 1] - joints[:, 4], axis=-1) + np.linalg.norm(joints[:, 4] - joints[:, 7], axis=-1)
    assert 0.75 < np.median(legs) < 0.95
    assert 1.2 < np.median(joints[:, 15, 1] - joints[:, :, 1].min(1)) < 1.45
    lowest = joints[:, :, 1].min(1)
    assert abs(lowest.min()) < 1e-6  # the floor is the lowest joint of the clip
    if name == "cmu_02_01":
        # Frame 0 is the capture's calibration pose, with the toes lower than in any step, and the walk climbs a
        # gentle slope: the steps stand on a tilted floor a few cm above frame 0's.
        fit = np.polyfit(joints[1:, 0, 2], lowest[1:], 1)
        assert 0.01 < fit[0] < 0.03 and fit[1] < 0.06
        assert np.median(abs(np.polyval(fit, joints[1:, 0, 2]) - lowest[1:])) < 0.01
    else:
        assert np.median(lowest) < 0.03


@pytest.mark.parametrize("name, low, high", [("cmu_02_01", 1.0, 1.5), ("cmu_12_01", 0.8, 1.5)])
def test_walks_go_forward_at_walking_speed(name, low, high):
    joints = load_motion(bvh_path(name)).joints
    travel = joints[-1, 0] - joints[0, 0]
    speed = np.linalg.norm(travel[[0, 2]]) / ((len(joints) - 1) / 20)
    assert low < speed < high
    # Facing +Z at frame 0 and walking towards +Z: left and right are not swapped (a mirror walks backwards).
    assert travel[2] > 0.9 * np.linalg.norm(travel[[0, 2]])
    assert (joints[0, [1, 13, 16]] - joints[0, [2, 14, 17]])[:, 0].min() > 0  # left joints on +X


def test_reader_matches_bvhio_world_positions(cmu_clip):
    positions = cmu_clip.world_positions()
    root = bvhio.readAsHierarchy(str(bvh_path("cmu_02_01")))
    worst = 0.0
    for frame in (0, 57, 300):
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            worst = max(worst, abs(np.array(joint.PositionWorld) - positions[frame, cmu_clip.names.index(joint.Name)]).max())
    assert worst < 2e-5  # bvhio computes in float32


def test_any_channel_order_and_position_channels_on_any_joint(tmp_path, cmu_clip):
    orders = {j: o for j, o in zip(range(len(cmu_clip.names)), ["XYZ", "ZXY", "YZX", "XZY", "YXZ", "ZYX"] * 10)}
    path = write_bvh(tmp_path / "orders.bvh", cmu_clip, orders=orders, positions_on=(2, 12, 17))
    clip = read_bvh(path)
    assert clip.channels[2][:3] == ("xposition", "yposition", "zposition")
    np.testing.assert_allclose(clip.world_positions(), cmu_clip.world_positions(), atol=1e-4)
    np.testing.assert_allclose(load_motion(path).joints, load_motion(bvh_path("cmu_02_01")).joints, atol=1e-5)


def test_z_up_files_are_turned_y_up(tmp_path, cmu_clip):
    y_to_z = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # (x, y, z) -> (x, -z, y)
    path = write_bvh(tmp_path / "zup.bvh", cmu_clip, root_pre=y_to_z)
    motion = load_motion(path)
    assert motion.meta["up_axis"] == "z"
    np.testing.assert_allclose(motion.joints, load_motion(bvh_path("cmu_02_01")).joints, atol=1e-4)


def test_units_detected_or_given(tmp_path, cmu_clip):
    metres = write_bvh(tmp_path / "metres.bvh", cmu_clip, trans_scale=UNIT_SCALES["cgspeed"])
    reference = load_motion(bvh_path("cmu_02_01")).joints
    motion = load_motion(metres)
    assert motion.meta["units"] == "m"
    np.testing.assert_allclose(motion.joints, reference, atol=1e-4)
    cm = write_bvh(tmp_path / "cm.bvh", cmu_clip, trans_scale=UNIT_SCALES["cgspeed"] * 100)
    assert load_motion(cm).meta["units"] == "cm"
    np.testing.assert_allclose(load_motion(cm, units=0.01).joints, reference, atol=1e-4)
    with pytest.raises(MocapFormatError, match="unknown units"):
        load_motion(cm, units="furlong")


def test_proper_resampling_versus_the_stride_shortcut(tmp_path, cmu_clip):
    # A 30 fps copy: interpolation keeps the timing; int(30/20) = 1 keeps every frame and plays 1.5x slower.
    path = write_bvh(tmp_path / "30fps.bvh", cmu_clip, frames=slice(0, None, 4))
    at_120 = load_motion(bvh_path("cmu_02_01"))
    resampled = load_motion(path)
    assert abs(resampled.num_frames - at_120.num_frames) <= 1
    n = min(resampled.num_frames, at_120.num_frames)
    assert np.abs(resampled.joints[:n] - at_120.joints[:n]).max() < 0.03  # 30 fps keys, slerp in between
    strided = load_motion(path, resample="stride")
    assert strided.num_frames == read_bvh(path).num_frames and strided.meta["resample"] == "stride"
    np.testing.assert_allclose(load_motion(bvh_path("cmu_02_01"), resample="stride").joints, at_120.joints, atol=1e-5)


def test_mixamo_and_smpl_name_maps(tmp_path, cmu_clip):
    renames = {"Neck": "Spine2", "Neck1": "Neck", "LowerBack": "Waist"}
    names = {n: "mixamorig:" + renames.get(n, n) for n in cmu_clip.names}
    motion = load_motion(write_bvh(tmp_path / "mixamo.bvh", cmu_clip, names=names), canonical=False)
    assert motion.meta["name_map"] == "mixamo"
    world = cmu_clip.world_positions()[::6] * motion.meta["units_scale"]
    np.testing.assert_allclose(motion.joints[:, 6], world[:, cmu_clip.names.index("Spine1")], atol=1e-6)
    np.testing.assert_allclose(motion.joints[:, 18], world[:, cmu_clip.names.index("LeftForeArm")], atol=1e-6)
    for names in (JOINT_NAMES, ("Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle",
                                "R_Ankle", "Spine3", "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head",
                                "L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist")):
        path = template_bvh(tmp_path / f"smpl_{names[1]}.bvh", names)
        motion = load_motion(path, canonical=False)
        assert motion.meta["name_map"] == "smpl" and motion.meta["units"] == "m"
        clip = read_bvh(path)
        np.testing.assert_allclose(motion.joints[0], clip.world_positions()[0, [clip.names.index(n) for n in names]],
                                   atol=1e-6)


def test_register_name_map_extends_the_loader(tmp_path):
    custom = tuple(f"bone{i}" for i in range(22))
    path = template_bvh(tmp_path / "custom.bvh", custom)
    with pytest.raises(MocapFormatError, match="bone0"):
        load_motion(path)
    register_name_map("test_bones", dict(zip(JOINT_NAMES, custom)))
    try:
        assert load_motion(path).meta["name_map"] == "test_bones"
    finally:
        NAME_MAPS.pop("test_bones")
    with pytest.raises(MocapFormatError, match="missing"):
        register_name_map("broken", {"pelvis": "Hips"})


# ------------------------------------------------------------------------------------------------- bad BVH input
def test_unknown_joints_are_listed(tmp_path, cmu_clip):
    path = write_bvh(tmp_path / "odd.bvh", cmu_clip, names={"LeftArm": "LArmThing", "LeftForeArm": "LFore"})
    with pytest.raises(MocapFormatError) as err:
        load_motion(path)
    message = str(err.value)
    assert "odd.bvh" in message and "LeftArm" in message and "LeftForeArm" in message and "'cmu'" in message


@pytest.mark.parametrize(
    "cut, message",
    [
        (lambda t: t[: t.index("MOTION")], "truncated"),
        (lambda t: t[: t.index("JOINT RightUpLeg")], "truncated"),
        (lambda t: t[: len(t) - 300], "truncated"),
        (lambda t: t.replace("OFFSET 2.59720 -7.13576 0.00000", "OFFSET 2.59720 oops 0.00000"), "malformed BVH at line"),
        (lambda t: t.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Yrotation", 1), "malformed"),
        (lambda t: t.replace("Frames: 344", "Frames: many"), "malformed"),
        (lambda t: "NOTBVH\n" + t, "HIERARCHY"),
        (lambda t: t.replace("\n10.4194 ", "\nnan ", 1), "NaN"),
        (lambda t: t.replace("\n10.4194 ", "\n10.4194 zz ", 1), "frame 0"),
    ],
)
def test_truncated_or_malformed_bvh_raise_clear_errors(tmp_path, cut, message):
    text = bvh_path("cmu_02_01").read_text()
    path = tmp_path / "bad.bvh"
    path.write_text(cut(text))
    with pytest.raises(MocapFormatError, match=message) as err:
        load_motion(path)
    assert "bad.bvh" in str(err.value)


def test_a_single_frame_is_too_short(tmp_path, cmu_clip):
    path = write_bvh(tmp_path / "one.bvh", cmu_clip, frames=slice(0, 1))
    with pytest.raises(MocapFormatError, match="at least 2 frames") as err:
        load_motion(path)
    assert "one.bvh" in str(err.value)


# ------------------------------------------------------------------------------------------------- npy, npz, MDM
def test_joints_npy_and_its_bad_forms(tmp_path):
    joints = np.load(shared_path("mocap", "joints22", "deepmimic_jump_joints22.npy"))
    motion = load_motion(shared_path("mocap", "joints22", "deepmimic_jump_joints22.npy"))
    np.testing.assert_array_equal(motion.joints, joints)
    assert motion.meta["format"] == "npy"
    smplh = np.concatenate([joints, np.zeros((len(joints), 30, 3), np.float32)], 1)
    np.save(tmp_path / "smplh.npy", smplh)
    np.testing.assert_array_equal(load_motion(tmp_path / "smplh.npy").joints, joints)
    bad = joints.copy()
    bad[3, 4, 1] = np.nan
    for name, arr, message in (("nan.npy", bad, "NaN"), ("shape.npy", joints[:, :21], r"\(T, 22, 3\)"),
                               ("short.npy", joints[:1], "at least 2 frames")):
        np.save(tmp_path / name, arr)
        with pytest.raises(MocapFormatError, match=message) as err:
            load_motion(tmp_path / name)
        assert name in str(err.value)


def test_joint_arrays_are_y_up_and_a_z_up_one_is_refused_or_converted(tmp_path):
    joints = np.load(shared_path("mocap", "joints22", "deepmimic_jump_joints22.npy")).astype(np.float64)
    z_up = np.stack([joints[..., 0], -joints[..., 2], joints[..., 1]], -1)  # lying on the floor if read as Y-up
    np.save(tmp_path / "zup.npy", z_up)
    np.savez(tmp_path / "zup.npz", joints=z_up, fps=20.0)
    for name in ("zup.npy", "zup.npz"):
        with pytest.raises(MocapFormatError, match="looks Z-up.*up_axis='z'") as err:
            load_motion(tmp_path / name)
        assert name in str(err.value)
        converted = load_motion(tmp_path / name, up_axis="z")
        np.testing.assert_allclose(converted.joints, joints, atol=1e-6)
        assert converted.meta["up_axis"] == "z"
        np.testing.assert_allclose(load_motion(tmp_path / name, up_axis="y").joints, z_up, atol=1e-6)  # as asked
    # A cartwheel spends frames upside down and is still read as it is.
    cartwheel = shared_path("mocap", "joints22", "deepmimic_cartwheel_joints22.npy")
    assert load_motion(cartwheel).meta["up_axis"] == "y"


def test_unreadable_arrays_and_folders_give_clear_errors(tmp_path):
    (tmp_path / "empty.npy").write_bytes(b"")
    (tmp_path / "walk.npy").write_text("HIERARCHY\nROOT Hips\n")  # a BVH with the wrong extension
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 not really a zip")
    (tmp_path / "takes.npy").mkdir()
    for name, message in (("empty.npy", "empty or cut short"), ("walk.npy", "neither a NumPy array file"),
                          ("broken.npz", "cannot read NPZ"), ("takes.npy", "is a folder")):
        with pytest.raises(MocapFormatError, match=message) as err:
            load_motion(tmp_path / name)
        assert name in str(err.value)


def test_our_npz_with_fps_and_metadata(tmp_path):
    joints = np.load(shared_path("mocap", "joints22", "cmu_02_01_joints22.npy"))[1:]
    at_40 = np.repeat(joints, 2, 0)[:-1]  # the same motion at 40 fps (every other frame duplicated)
    at_40[1::2] = (joints[:-1] + joints[1:]) / 2
    np.savez(tmp_path / "m.npz", joints=at_40, fps=40.0, text="a person walks", gravity=-9.81, wind=[1.0, 0.0], seed=3)
    motion = load_motion(tmp_path / "m.npz")
    np.testing.assert_allclose(motion.joints, joints, atol=1e-6)
    assert motion.text == "a person walks" and motion.gravity == -9.81 and motion.wind == (1.0, 0.0) and motion.seed == 3
    # The exporters' layout: physics as JSON text, an empty seed when unknown, rotations with root.
    from simdiff.ik import joints_to_rotations

    quats, root = joints_to_rotations(joints)
    np.savez(tmp_path / "ours.npz", joints=joints, fps=np.float64(20), text=np.str_("walk"), seed=np.zeros(0, np.int64),
             physics=np.str_('{"gravity": -3.7, "wind": [0.0, 2.0], "alpha": 0.1}'), rotations=quats, root=root)
    motion = load_motion(tmp_path / "ours.npz")
    assert (motion.gravity, motion.wind, motion.alpha, motion.seed, motion.text) == (-3.7, (0.0, 2.0), 0.1, None, "walk")
    np.testing.assert_array_equal(motion.rotations, quats)
    assert load_motion(tmp_path / "ours.npz", canonical=True).rotations is None
    np.savez(tmp_path / "amass.npz", poses=np.zeros((5, 156)), trans=np.zeros((5, 3)))
    with pytest.raises(MocapFormatError, match="no 'joints'.*SMPL body model"):
        load_motion(tmp_path / "amass.npz")


def test_mdm_results(tmp_path):
    joints = np.load(shared_path("mocap", "joints22", "deepmimic_jump_joints22.npy"))
    motion = np.zeros((2, 22, 3, 40), np.float32)
    motion[0, ..., :35] = np.transpose(joints[:35], (1, 2, 0))
    motion[1, ..., :20] = np.transpose(joints[:20], (1, 2, 0))
    np.save(tmp_path / "results.npy", {"motion": motion, "text": ["jump", "small jump"], "lengths": np.array([35, 20]),
                                       "num_samples": 2, "num_repetitions": 1})
    clips = load_mdm_results(tmp_path / "results.npy")
    assert [c.num_frames for c in clips] == [35, 20] and clips[1].text == "small jump"
    second = load_motion(tmp_path / "results.npy", sample=1)
    np.testing.assert_allclose(second.joints, joints[:20])
    with pytest.raises(MocapFormatError, match="out of range"):
        load_motion(tmp_path / "results.npy", sample=5)


def test_missing_and_unsupported_files(tmp_path):
    with pytest.raises(MocapFormatError, match="no such motion file"):
        load_motion(tmp_path / "nope.bvh")
    (tmp_path / "clip.fbx").write_text("x")
    with pytest.raises(MocapFormatError, match="unsupported motion file type"):
        load_motion(tmp_path / "clip.fbx")
