"""examples/recipes/smoothness.py on the tiny model and library: one row per condition and pooled, the library's
clips as the reference row, the JSON equal to what it printed; a missing model is one line and rc 2."""
from __future__ import annotations

import json

import pytest
from tests.conftest import load_example

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def script():
    return load_example("examples/recipes/smoothness.py")


def test_rows_per_condition_and_the_library_reference(script, tiny_model, tiny_library, tmp_path, capsys):
    out = tmp_path / "smooth.json"
    model = str(tiny_model.checkpoint.path)
    assert script.main([model, "--seeds", "1", "--backbone", "--library", str(tiny_library), "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert list(data) == ["library test clips", model, f"{model} (alpha 0)"]
    assert set(data[model]) == {*script.CONDITIONS, "all"}
    for rows in data.values():
        for r in rows.values():
            assert 0.0 <= r["jitter_ratio"] <= 1.0 and r["acceleration"] > 0 and r["penetration"] >= 0
            assert 0.0 <= r["planted"] <= 1.0 and 0.0 <= r["planted_by_velocity"] <= 1.0
    printed = capsys.readouterr().out
    assert f"| {model} | moon | {data[model]['moon']['jitter_ratio']:.1%} |" in printed
    lib = data["library test clips"]["all"]  # recovered from its own features: both measures agree
    assert lib["planted"] == pytest.approx(lib["planted_by_velocity"], abs=0.02)


def test_prompts_can_be_chosen(script, tiny_model, tiny_library, tmp_path, capsys, monkeypatch):
    asked = []
    real = script.sample_model
    monkeypatch.setattr(script, "sample_model", lambda *a: asked.append(a[3]) or real(*a))
    model = str(tiny_model.checkpoint.path)
    assert script.main([model, "--seeds", "1", "--prompts", "a person walks forward", "--library",
                        str(tiny_library)]) == 0
    assert asked == [("a person walks forward",)]


def test_a_missing_model_is_one_line_and_rc_2(script, tmp_path, capsys, tiny_library):
    assert script.main([str(tmp_path / "nope.pt"), "--library", str(tiny_library)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("smoothness:") and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as exc:
        script.main(["simdiff-small", "--seeds", "0"])
    assert exc.value.code == 2 and "--seeds: expected at least 1" in capsys.readouterr().err


def _augmented(tiny_library, root, gravities):
    """A simulator-augmented dataset in miniature: library clips as rollouts, each with its phi/<id>.json, and the
    source clips' meta/ (a jump family and another) in a copy of the library."""
    import shutil

    library = root / "library"
    shutil.copytree(tiny_library, library)
    (library / "meta").mkdir()
    data = root / "aug"
    for sub in ("new_joint_vecs", "phi"):
        (data / sub).mkdir(parents=True)
    ids = []
    for k, (family, gravity) in enumerate(gravities):
        source = f"train_{k:03d}"
        (library / "meta" / f"{source}.json").write_text(json.dumps({"family": family}))
        shutil.copy(library / "new_joint_vecs" / f"{source}.npy", data / "new_joint_vecs" / f"{source}_00.npy")
        (data / "phi" / f"{source}_00.json").write_text(json.dumps({"gravity": gravity, "source_id": source}))
        ids.append(f"{source}_00")
    (data / "train.txt").write_text("".join(f"{i}\n" for i in ids))
    return library, data


def test_data_rows_split_the_rollouts_by_gravity_band_and_jump_family(script, tiny_model, tiny_library, tmp_path):
    library, data = _augmented(tiny_library, tmp_path, [("jump_forward", -1.62), ("broad_jump", -3.71),
                                                        ("walk", -1.62), ("walk", -9.81), ("hop", -15.0)])
    rows = script.dataset_reference(data, library)
    assert sorted(rows) == ["jumps, g < -12 (strong) (1 clips)", "jumps, g >= -5 (Moon-like) (2 clips)",
                            "other, -12 <= g < -5 (Earth-like) (1 clips)", "other, g >= -5 (Moon-like) (1 clips)"]
    assert all(0.0 <= r["jitter_ratio"] <= 1.0 and r["acceleration"] > 0 for r in rows.values())
    out = tmp_path / "smooth.json"
    assert script.main([str(tiny_model.checkpoint.path), "--seeds", "1", "--library", str(library), "--data",
                        str(data), "--out", str(out)]) == 0
    written = json.loads(out.read_text())[f"{data} (train)"]
    assert written.keys() == rows.keys()
    assert all(written[k] == pytest.approx(rows[k]) for k in rows)


def test_data_without_phi_is_one_line_and_rc_2(script, tiny_model, tiny_library, tmp_path, capsys):
    assert script.main([str(tiny_model.checkpoint.path), "--library", str(tiny_library), "--data",
                        str(tiny_library)]) == 2
    err = capsys.readouterr().err
    assert "phi" in err and "not a simulator-augmented dataset" in err and len(err.strip().splitlines()) == 1
