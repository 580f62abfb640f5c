"""The built-in library: determinism, kinematic soundness, captions, artifacts, and the folder it writes."""
from __future__ import annotations

import filecmp

import numpy as np
import pytest

from simdiff.cli.dataset import main as dataset_main
from simdiff.data.folder import read_captions, read_json
from simdiff.data.humanml3d import HumanML3D
from simdiff.data.library import FAMILIES, build_library, family_names, generate_clip
from simdiff.data.library.artifacts import apply_artifacts
from simdiff.data.library.body import assemble
from simdiff.data.library.curves import GRAVITY
from simdiff.errors import DatasetError
from simdiff.skeleton import FOOT_JOINTS, FPS, MAX_FRAMES, TEMPLATE_BONE_LENGTHS, bone_lengths

SEEDS = (0, 1, 2)


def clean_clips():
    """(family, seed, joints, flight mask) for every family and a few seeds, without artifacts."""
    for name in sorted(FAMILIES):
        for seed in SEEDS:
            made = FAMILIES[name](np.random.default_rng([seed, 99]))
            yield name, seed, assemble(made.tracks), made.tracks.flight.copy()


CLEAN = list(clean_clips())


def test_at_least_twenty_families_with_captions():
    assert len(family_names()) >= 20
    for name in family_names():
        made = FAMILIES[name](np.random.default_rng(0))
        assert len(made.captions) >= 3 and len({c.text for c in made.captions}) == len(made.captions)


def test_generation_is_deterministic():
    a, b = generate_clip(7, seed=3), generate_clip(7, seed=3)
    np.testing.assert_array_equal(a.joints, b.joints)
    assert [c.to_line() for c in a.captions] == [c.to_line() for c in b.captions] and a.meta == b.meta
    assert generate_clip(7, seed=4).meta["params"] != a.meta["params"]


@pytest.mark.parametrize("name, seed, joints, flight", CLEAN, ids=[f"{n}-{s}" for n, s, _, _ in CLEAN])
def test_clip_is_kinematically_sound(name, seed, joints, flight):
    frames = len(joints)
    assert 40 <= frames <= MAX_FRAMES
    # template bone lengths, every frame
    np.testing.assert_allclose(bone_lengths(joints), np.broadcast_to(TEMPLATE_BONE_LENGTHS, (frames, 22)), atol=1e-6)
    # within human limits: joints under 12 m/s, the pelvis under 6 m/s
    speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1) * FPS
    assert speed.max() < 12.0 and speed[:, 0].max() < 6.0
    # ground contact: nothing below the floor; off the floor only in the generator's ballistic flights
    feet_y = joints[:, list(FOOT_JOINTS), 1]
    assert joints[..., 1].min() > -1e-6
    grounded = feet_y.min(axis=1) < 1e-4
    assert np.all(grounded | flight)
    # planted feet stay put: a foot joint on the floor in two consecutive frames has not moved
    for j in (10, 11):
        down = (joints[1:, j, 1] < 1e-6) & (joints[:-1, j, 1] < 1e-6)
        slide = np.linalg.norm(np.diff(joints[:, j], axis=0), axis=-1)[down]
        assert slide.size == 0 or slide.max() < 1e-6
    # ballistic flight: within a flight the pelvis falls with exactly g and keeps its horizontal velocity
    inner = flight[:-2] & flight[1:-1] & flight[2:]
    if inner.any():
        acc = np.diff(joints[:, 0], 2, axis=0)[inner] * FPS**2
        np.testing.assert_allclose(acc[:, 1], -GRAVITY, atol=1e-6)
        np.testing.assert_allclose(acc[:, [0, 2]], 0.0, atol=1e-6)


def test_families_with_flights_have_them():
    flying = {name for name, _, _, flight in CLEAN if flight.sum() >= 3}
    assert {"run", "jump_in_place", "jump_forward", "broad_jump", "hop", "jumping_jacks", "skip"} <= flying
    assert not flying & {"walk", "squat", "idle", "bow", "wave"}


def test_jump_height_follows_flight_time():
    # a level jump of flight time T rises g T^2 / 8
    name, _, joints, flight = next(c for c in CLEAN if c[0] == "jump_in_place")
    edges = np.flatnonzero(np.diff(flight.astype(int)))
    start, end = edges[0] + 1, edges[1] + 1
    apex = joints[start:end, 0, 1].max() - joints[start - 1, 0, 1]
    duration = (end - start + 1) / FPS
    assert 0.5 * GRAVITY * duration**2 / 8 < apex < 1.5 * GRAVITY * duration**2 / 8


def test_artifacts_stay_at_humanml3d_levels():
    made = FAMILIES["walk"](np.random.default_rng(5))
    clean = assemble(made.tracks)
    done = apply_artifacts(made.tracks, np.random.default_rng(1), ("sliding", "penetration", "jitter"))
    dirty = assemble(made.tracks)
    np.testing.assert_allclose(bone_lengths(dirty), np.broadcast_to(TEMPLATE_BONE_LENGTHS, dirty.shape[:2]), atol=1e-6)
    assert 0.3 <= done["sliding"]["mm_per_frame"] <= 1.0
    assert 10 <= done["penetration"]["depth_mm"] <= 25
    assert -0.026 < dirty[..., 1].min() < -0.009  # sinks into the floor before the floor rule
    assert 2 <= done["jitter"]["root_sigma_mm"] <= 4
    assert np.abs(dirty - clean).max() < 0.1


def test_artifact_share_and_meta_flags():
    metas = [generate_clip(i, seed=0).meta for i in range(300)]
    share = np.mean([bool(m["artifacts"]) for m in metas])
    assert 0.22 < share < 0.38
    assert all(m["clean"] == (not m["artifacts"]) for m in metas)


def test_library_folder_loads_and_is_reproducible(tmp_path):
    summary = build_library(tmp_path / "a", clips=60, seed=2, progress=False)
    assert summary["clips"] == 60 and not summary["skipped"]
    build_library(tmp_path / "b", clips=60, seed=2, progress=False)
    for sub in ("new_joints", "new_joint_vecs", "texts", "meta"):
        cmp = filecmp.dircmp(tmp_path / "a" / sub, tmp_path / "b" / sub)
        assert not cmp.diff_files and not cmp.left_only and not cmp.right_only
    root = tmp_path / "a"
    assert (root / "Mean.npy").read_bytes() == (tmp_path / "b" / "Mean.npy").read_bytes()
    std = np.load(root / "Std.npy")
    for block in ((0, 1), (1, 3), (3, 4), (4, 67), (67, 193), (193, 259), (259, 263)):
        assert np.ptp(std[block[0] : block[1]]) == 0  # group-std convention
    ids = [ln for split in ("train", "val", "test") for ln in (root / f"{split}.txt").read_text().split()]
    assert sorted(ids) == sorted(f"{i:06d}" for i in range(60))
    for clip_id in ids:
        caps = read_captions(root / "texts" / f"{clip_id}.txt")
        assert all(len(c.tokens) == len(c.text.rstrip(".").split()) for c in caps)
        assert all(c.whole_clip for c in caps)
        feats = np.load(root / "new_joint_vecs" / f"{clip_id}.npy")
        joints = np.load(root / "new_joints" / f"{clip_id}.npy")
        assert feats.shape == (len(joints), 263) and joints.shape[1:] == (22, 3)
        meta = read_json(root / "meta" / f"{clip_id}.json")
        assert meta["family"] in FAMILIES and meta["frames"] == len(joints) + 1
    ds = HumanML3D(root, "train")
    assert len(ds) == len((root / "train.txt").read_text().split()) and not ds.report.skipped


def test_cli_library_and_unknown_family(tmp_path, capsys):
    assert dataset_main(["library", "--out", str(tmp_path / "lib"), "--clips", "5", "--seed", "1"]) == 0
    assert '"clips": 5' in capsys.readouterr().out
    with pytest.raises(DatasetError, match="family"):
        generate_clip(0, family="moonwalk")
