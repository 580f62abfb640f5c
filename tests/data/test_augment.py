"""Simulator augmentation: environments, frames, the kept folder, resuming, bad input (real MuJoCo, tiny clips)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from simdiff.data.augment import AugmentConfig, augment, canonical_yaw, rotate_wind, sample_units
from simdiff.data.humanml3d import HumanML3D
from simdiff.data.library import build_library
from simdiff.data.library.body import rot_y
from simdiff.errors import ConfigError, DatasetError
from simdiff.motion import canonicalize


def test_binary_setting_is_earth_without_wind():
    (u,) = sample_units("000123", AugmentConfig(setting="binary"))
    assert (u.gravity, u.wind, u.env_bin, u.out_id) == (-9.81, (0.0, 0.0), "earth", "000123")


def test_diverse_setting_changes_one_parameter_at_a_time():
    cfg = AugmentConfig(setting="diverse", conditions=300, seed=4)
    units = sample_units("000007", cfg)
    assert units == sample_units("000007", cfg)  # deterministic
    assert units != sample_units("000008", cfg)
    assert len({u.out_id for u in units}) == 300
    kinds = {u.varied for u in units}
    assert kinds == {"gravity", "wind_x", "wind_y"}
    for u in units:
        if u.varied == "gravity":
            assert -20 <= u.gravity <= -1 and u.wind == (0.0, 0.0) and u.env_bin.startswith("gravity[")
        else:
            assert u.gravity == -9.81 and -10 <= max(u.wind, key=abs) <= 10
            assert (u.wind[1] == 0.0) if u.varied == "wind_x" else (u.wind[0] == 0.0)
    assert len({u.env_bin for u in units}) == 12  # 4 gravity bins + 4 + 4 wind bins


def test_the_default_draws_are_those_every_earlier_dataset_was_made_with():
    """Adding ``vary`` changed no environment, seed or id of the default (these are the values before it)."""
    units = sample_units("000007", AugmentConfig(setting="diverse", conditions=4))
    assert [(u.out_id, u.varied, u.gravity, u.wind, u.seed) for u in units] == [
        ("000007_00", "wind_y", -9.81, (0.0, 7.2004), 399114439),
        ("000007_01", "wind_y", -9.81, (0.0, -6.7362), 1780473870),
        ("000007_02", "wind_y", -9.81, (0.0, 9.6256), 1600800390),
        ("000007_03", "gravity", -1.3697, (0.0, 0.0), 991482969)]


def test_vary_narrows_the_changed_parameter_and_another_seed_names_its_clips_apart():
    wind = sample_units("000007", AugmentConfig(setting="diverse", conditions=200, vary=("wind_x", "wind_y")))
    assert {u.varied for u in wind} == {"wind_x", "wind_y"} and all(u.gravity == -9.81 for u in wind)
    only_x = sample_units("000007", AugmentConfig(setting="diverse", conditions=20, vary=("wind_x",)))
    assert {u.varied for u in only_x} == {"wind_x"}
    first = sample_units("000007", AugmentConfig(setting="diverse", conditions=4))
    second = sample_units("000007", AugmentConfig(setting="diverse", conditions=4, seed=3))
    assert [u.out_id for u in second] == ["000007_s3_00", "000007_s3_01", "000007_s3_02", "000007_s3_03"]
    assert not {u.out_id for u in first} & {u.out_id for u in second}  # the two runs merge
    (earth,) = sample_units("000007", AugmentConfig(setting="binary", seed=3))
    assert earth.out_id == "000007_s3"
    for bad, match in (((), "vary: expected distinct"), (("wind",), "vary: expected distinct"),
                       (("gravity", "gravity"), "vary: expected distinct")):
        with pytest.raises(ConfigError, match=match):
            AugmentConfig(setting="diverse", vary=bad)
    with pytest.raises(ConfigError, match="binary setting varies nothing"):
        AugmentConfig(setting="binary", vary=("wind_x",))


def test_config_errors_list_every_problem():
    with pytest.raises(ConfigError, match="setting.*mode"):
        AugmentConfig(setting="mars", mode="slow")


def test_wind_turns_with_the_recanonicalised_clip():
    from simdiff.data.library import generate_clip

    can = canonicalize(generate_clip(21, 0).joints)  # a walk
    theta = 0.9
    turned = (can @ rot_y(theta).T + np.array([1.0, 0.0, -2.0])).astype(np.float32)
    yaw = canonical_yaw(turned, canonicalize(turned))
    assert np.isclose(np.cos(yaw), np.cos(-theta), atol=1e-3) and np.isclose(np.sin(yaw), np.sin(-theta), atol=1e-3)
    # a wind along the turned clip's world +X is, in the canonical frame, that axis turned back by theta
    w = rotate_wind((4.0, 0.0), yaw)
    expected = rot_y(-theta) @ np.array([4.0, 0.0, 0.0])
    np.testing.assert_allclose(w, expected[[0, 2]], atol=1e-2)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A two-clip library, the clips cut to 2 s so the simulator runs quickly, plus one corrupt clip."""
    root = tmp_path_factory.mktemp("src")
    build_library(root, clips=6, seed=0, progress=False)
    keep = ["000005", "000001"]  # idle, bow
    for clip_id in keep:
        path = root / "new_joints" / f"{clip_id}.npy"
        np.save(path, np.load(path)[:41])
    np.save(root / "new_joints" / "000002.npy", np.full((41, 22, 3), np.nan, np.float32))
    (root / "train.txt").write_text("\n".join(keep + ["000002"]) + "\n")
    (root / "val.txt").write_text("")
    (root / "test.txt").write_text("")
    return root


def test_binary_augmentation_end_to_end_and_resume(source, tmp_path):
    out = tmp_path / "binary"
    cfg = AugmentConfig(setting="binary", mode="fast")
    summary = augment(source, out, cfg, workers=1, progress=False)
    assert summary.units == 3 and summary.errors == 1 and summary.resumed == 0
    assert summary.kept + summary.filtered == 3 and summary.kept >= 1
    assert set(summary.per_bin) == {"earth"} and set(summary.per_family) == {"idle", "bow", "broad_jump"}
    kept_ids = (out / "train.txt").read_text().split()
    assert len(kept_ids) == summary.kept
    for clip_id in kept_ids:
        phi = json.loads((out / "phi" / f"{clip_id}.json").read_text())
        assert phi["gravity"] == -9.81 and phi["wind"] == [0.0, 0.0] and phi["setting"] == "binary"
        assert phi["source_id"] == clip_id and phi["d_l2"] <= 7.0 and phi["tracked"]
        assert phi["retimed_s"] == 0.0  # Earth: nothing to retime, and retiming is off by default
        assert (out / "texts" / f"{clip_id}.txt").read_text() == (source / "texts" / f"{clip_id}.txt").read_text()
    assert (out / "Mean.npy").read_bytes() == (source / "Mean.npy").read_bytes()
    ds = HumanML3D(out, "train", min_frames=36)
    motion, mask, caption, length, phi = ds[0]
    assert phi.tolist() == pytest.approx([-9.81, 0.0, 0.0]) and motion.shape == (263, 1, 196)
    again = augment(source, out, cfg, workers=1, progress=False)  # everything recorded: nothing re-simulated
    assert again.resumed == 3 and again.kept == summary.kept
    # an interrupted run: the unit without a record is simulated again, identically (deterministic per seed)
    record = out / "progress" / "000001.json"
    before = json.loads(record.read_text())
    record.unlink()
    third = augment(source, out, cfg, workers=1, progress=False)
    assert third.resumed == 2 and third.kept == summary.kept
    assert json.loads(record.read_text())["d_l2"] == before["d_l2"]
    with pytest.raises(ConfigError, match="other settings"):
        augment(source, out, AugmentConfig(setting="binary", mode="quality"), workers=1, progress=False)
    with pytest.raises(ConfigError, match="other settings"):
        augment(source, out, AugmentConfig(setting="binary", mode="fast", retime_flights=True), workers=1,
                progress=False)
    # a folder started before ``vary`` existed has no such key in its settings: it ran with the default, resumes
    settings = out / "augment_config.json"
    started = json.loads(settings.read_text())
    del started["vary"]
    settings.write_text(json.dumps(started))
    assert augment(source, out, cfg, workers=1, progress=False).resumed == 3


def test_bad_sources(tmp_path, source):
    with pytest.raises(DatasetError, match="does not exist"):
        augment(tmp_path / "nothing", tmp_path / "o", AugmentConfig(), progress=False)
    broken = tmp_path / "nostats"
    shutil.copytree(source, broken)
    (broken / "Std.npy").unlink()
    with pytest.raises(DatasetError, match="Std.npy"):
        augment(broken, tmp_path / "o2", AugmentConfig(), progress=False)


@pytest.mark.slow
def test_diverse_setting_in_a_process_pool(source, tmp_path):
    out = tmp_path / "diverse"
    summary = augment(source, out, AugmentConfig(setting="diverse", conditions=3, mode="fast", limit=2, shard_size=1),
                      workers=2, progress=False)
    assert summary.units == 6
    for clip_id in (out / "train.txt").read_text().split():
        phi = json.loads((out / "phi" / f"{clip_id}.json").read_text())
        assert phi["source_id"] == clip_id.split("_")[0] and phi["setting"] == "diverse"
        changed = [phi["gravity"] != -9.81, phi["wind_source_frame"][0] != 0, phi["wind_source_frame"][1] != 0]
        assert sum(changed) == 1


@pytest.mark.slow
def test_ray_runs_the_same_code(source, tmp_path):
    pytest.importorskip("ray")
    local = augment(source, tmp_path / "local", AugmentConfig(setting="binary", mode="fast", limit=1), workers=1,
                    progress=False)
    on_ray = augment(source, tmp_path / "ray", AugmentConfig(setting="binary", mode="fast", limit=1),
                     ray_address="local", progress=False)
    assert on_ray.units == local.units and on_ray.kept == local.kept
    a = json.loads((tmp_path / "local" / "progress" / "000005.json").read_text())
    b = json.loads((tmp_path / "ray" / "progress" / "000005.json").read_text())
    assert a["d_l2"] == b["d_l2"]


def test_cli_reports_bad_input_without_a_traceback(tmp_path, capsys):
    from simdiff.cli.dataset import main

    assert main(["augment", str(tmp_path / "missing"), "--out", str(tmp_path / "o"), "--setting", "binary"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["augment", str(tmp_path / "missing"), "--out", str(tmp_path / "o"), "--setting", "diverse",
                 "--vary", "wind_x,wind"]) == 2
    assert "vary: expected distinct names among gravity, wind_x, wind_y, got ['wind_x', 'wind']" in \
        capsys.readouterr().err


def test_a_clip_the_simulator_refuses_is_counted_not_fatal(source, tmp_path):
    """project() raises InvalidMotionError for a teleporting root; augment records it like a corrupt file."""
    broken = tmp_path / "teleport"
    shutil.copytree(source, broken)
    path = broken / "new_joints" / "000001.npy"
    joints = np.load(path)
    joints[20:] += np.array([5.0, 0.0, 0.0], np.float32)  # a 5 m jump between two frames
    np.save(path, joints)
    (broken / "train.txt").write_text("000001\n000002\n")
    summary = augment(broken, tmp_path / "out", AugmentConfig(setting="binary", mode="fast"), workers=1, progress=False)
    assert summary.units == 2 and summary.errors == 2 and summary.kept == 0
    record = json.loads((tmp_path / "out" / "progress" / "000001.json").read_text())
    assert "corrupt source clip" in record["reason"]


def test_sources_can_be_chosen_by_family_count_and_length(tmp_path):
    from simdiff.data.augment import select_sources

    root = tmp_path / "lib"
    build_library(root, clips=40, seed=0, progress=False)
    family = {i: json.loads((root / "meta" / f"{i}.json").read_text())["family"]
              for i in (root / "train.txt").read_text().split()}
    chosen = sorted(set(family.values()))[:2]
    picked = select_sources(root, AugmentConfig(splits=("train",), families=tuple(chosen), per_family=1))["train"]
    assert sorted(family[i] for i in picked) == chosen  # one clip of each chosen family, the first by id
    assert all(i == min(j for j in family if family[j] == family[i]) for i in picked)
    seconds = {i: (len(np.load(root / "new_joints" / f"{i}.npy")) - 1) / 20 for i in family}
    short = select_sources(root, AugmentConfig(splits=("train",), max_seconds=4.0))["train"]
    assert short and set(short) == {i for i in family if seconds[i] <= 4.0}
    with pytest.raises(DatasetError, match="not_a_family not in"):
        select_sources(root, AugmentConfig(families=("not_a_family",)))
    (root / "meta" / f"{picked[0]}.json").unlink()
    with pytest.raises(DatasetError, match="meta file"):
        select_sources(root, AugmentConfig(splits=("train",), per_family=2))
    with pytest.raises(ConfigError, match="per_family"):
        AugmentConfig(per_family=0)
