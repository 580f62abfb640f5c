"""simdiff.generate: frames, Motion contents, determinism across physics parameters, alpha, bad input."""
from __future__ import annotations

import numpy as np
import pytest

from simdiff import Motion
from simdiff.errors import ConfigError, InvalidEnvironmentError, MissingAssetError
from simdiff.generation import available_models, generate, load_model, seconds_to_frames
from simdiff.model import save_checkpoint
from tests.model.conftest import randomize_adapters, tiny_model

FAST = dict(sampler="ddim:4", model=None)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny model with non-zero adapters (as if trained), saved and loaded the way a user's checkpoint is."""
    root = tmp_path_factory.mktemp("models")
    rng = np.random.default_rng(0)
    stats = (rng.normal(size=263).astype(np.float32) * 0.1, np.full(263, 0.05, np.float32))
    model = randomize_adapters(tiny_model(default_alpha=0.3), scale=0.5)
    save_checkpoint(root / "tiny" / "model.pt", model, stats=stats, meta={"provisional": True})
    return load_model(root / "tiny")


def run(tiny, **kw):
    return generate("a person jumps forward", **{**FAST, "model": tiny, **kw})


def test_generate_returns_motions_with_features_joints_and_request_parameters(tiny):
    steps = []
    motions = run(tiny, gravity=-1.62, wind=(2.0, -1.0), seconds=1.5, seed=7, num_samples=2,
                  progress=lambda i, n: steps.append((i, n)))
    assert len(motions) == 2 and all(isinstance(m, Motion) for m in motions)
    m = motions[0]
    assert m.num_frames == 30 and m.joints.shape == (30, 22, 3) and m.features.shape == (30, 263)
    assert m.fps == 20 and m.text == "a person jumps forward"
    assert m.gravity == -1.62 and m.wind == (2.0, -1.0) and m.seed == 7 and m.alpha == 0.3  # checkpoint default
    assert m.meta["sampler"] == "ddim:4" and m.meta["model"] == "tiny" and m.meta["provisional"] is True
    assert steps == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert not np.allclose(motions[0].features, motions[1].features)  # two samples, two draws
    from simdiff.motion import features_to_joints

    np.testing.assert_allclose(m.joints, features_to_joints(m.features), atol=1e-5)


def test_same_seed_same_noise_whatever_the_physics(tiny):
    earth = run(tiny, seed=3, alpha=0.0)[0]
    moon = run(tiny, seed=3, alpha=0.0, gravity=-1.62, wind=(5.0, 0.0))[0]
    np.testing.assert_array_equal(earth.features, moon.features)  # alpha 0: physics cannot matter, noise is shared
    adapted_earth = run(tiny, seed=3, alpha=1.0)[0]
    adapted_moon = run(tiny, seed=3, alpha=1.0, gravity=-1.62)[0]
    assert not np.allclose(adapted_earth.features, adapted_moon.features)
    again = run(tiny, seed=3, alpha=1.0, gravity=-1.62)[0]
    np.testing.assert_array_equal(again.features, adapted_moon.features)
    assert not np.allclose(run(tiny, seed=4, alpha=0.0)[0].features, earth.features)


def test_an_environment_the_adapters_were_not_trained_on_is_made_with_a_warning_saying_so(tiny, caplog):
    """Gravity and wind past the trained ranges (but inside what the simulator accepts) are extrapolated: the motion
    is made, and its meta and the log say so; gravity and wind asked of alpha 0 change nothing, and that is said
    instead. Inside the ranges nothing is said."""
    from simdiff.generation import environment_warnings

    assert "warnings" not in run(tiny, gravity=-20.0, wind=(10.0, -10.0))[0].meta
    with caplog.at_level("WARNING", logger="simdiff.generation"):
        [m] = run(tiny, gravity=-30.0, wind=(3.0, 12.5))
    assert m.meta["warnings"] == [
        "gravity -30 m/s^2 is outside the range the adapters are trained on [-20, -1]: the model extrapolates "
        "there, so its response to gravity is not measured",
        "wind w_y 12.5 N is outside the range the adapters are trained on [-10, 10]: the model extrapolates "
        "there, so its response to wind is not measured"]
    assert [r.getMessage() for r in caplog.records] == [f"'a person jumps forward': {w}" for w in m.meta["warnings"]]
    [still] = run(tiny, gravity=-1.62, alpha=0.0)
    assert still.meta["warnings"] == ["alpha 0 is the backbone alone: gravity and wind do not change the motion "
                                      "(gravity -1.62, wind [0.0, 0.0] were asked for)"]
    assert "warnings" not in run(tiny, alpha=0.0)[0].meta  # Earth in still air: nothing was asked of the adapters
    assert environment_warnings(-0.5, (0.0, 0.0), has_adapters=False) == [
        "the model has no adapters: gravity and wind do not change the motion (gravity -0.5, wind [0.0, 0.0] were "
        "asked for)"]


def test_a_binary_setting_model_makes_earth_motion_and_refuses_any_other_environment(tmp_path):
    """The categorical encoder's one class is "tracked under Earth in still air": gravity and wind reach no
    input, so a Moon request must fail loudly instead of coming back as an Earth motion."""
    rng = np.random.default_rng(0)
    stats = (rng.normal(size=263).astype(np.float32) * 0.1, np.full(263, 0.05, np.float32))
    model = randomize_adapters(tiny_model(sim_encoder="categorical", num_classes=1, default_alpha=1.0), scale=0.5)
    binary = load_model(save_checkpoint(tmp_path / "binary" / "model.pt", model, stats=stats))
    earth = generate("a person jumps forward", sampler="ddim:4", model=binary, seed=1)[0]
    backbone = generate("a person jumps forward", sampler="ddim:4", model=binary, seed=1, alpha=0.0)[0]
    assert earth.gravity == -9.81 and earth.alpha == 1.0
    assert not np.allclose(earth.features, backbone.features)  # the adapters act
    for kw in ({"gravity": -1.62}, {"wind": (3.0, 0.0)}):
        with pytest.raises(InvalidEnvironmentError, match="binary-setting model .* got gravity"):
            generate("a person jumps forward", sampler="ddim:4", model=binary, **kw)


def test_guidance_defaults_to_the_checkpoints_own(tmp_path):
    """A checkpoint stores the guidance chosen for it; generate uses it unless the caller names one."""
    rng = np.random.default_rng(0)
    stats = (rng.normal(size=263).astype(np.float32) * 0.1, np.full(263, 0.05, np.float32))
    model = randomize_adapters(tiny_model(default_alpha=0.3), scale=0.5)
    chosen = load_model(save_checkpoint(tmp_path / "chosen" / "model.pt", model, stats=stats, default_guidance=1.5))
    assert chosen.default_guidance == 1.5
    by_default = run(chosen, seed=2)[0]
    assert by_default.meta["guidance"] == 1.5
    np.testing.assert_array_equal(by_default.features, run(chosen, seed=2, guidance=1.5)[0].features)
    assert not np.allclose(by_default.features, run(chosen, seed=2, guidance=2.5)[0].features)
    plain = load_model(save_checkpoint(tmp_path / "plain" / "model.pt", model, stats=stats))
    assert run(plain, seed=2)[0].meta["guidance"] == 2.5  # nobody chose: MDM's


@pytest.mark.parametrize("seconds, frames", [(0.1, 2), (1.0, 20), (2.53, 51), (9.8, 196)])
def test_seconds_give_exactly_round_s_times_20_frames(seconds, frames):
    assert seconds_to_frames(seconds) == frames


@pytest.mark.parametrize("kw, error, field", [
    ({"seconds": 9.9}, ConfigError, "seconds.*198 frames.*2..196"),
    ({"seconds": 0.0}, ConfigError, "seconds"),
    ({"seconds": float("nan")}, ConfigError, "seconds"),
    ({"gravity": float("nan")}, InvalidEnvironmentError, "gravity"),
    ({"wind": (1.0, float("inf"))}, InvalidEnvironmentError, "wind"),
    ({"wind": (1.0,)}, InvalidEnvironmentError, "wind"),
    ({"sampler": "euler"}, ConfigError, "sampler.*ddim50"),
    ({"alpha": -1.0}, ConfigError, "alpha"),
    ({"num_samples": 0}, ConfigError, "num_samples"),
    ({"guidance": float("nan")}, ConfigError, "guidance"),
])
def test_bad_input_names_the_field(tiny, kw, error, field):
    with pytest.raises(error, match=field):
        run(tiny, **kw)


def test_bad_prompt_and_unknown_model(tiny):
    with pytest.raises(ConfigError, match="prompt"):
        generate("", model=tiny)
    with pytest.raises(MissingAssetError, match="no-such-model"):
        load_model("no-such-model")


def test_official_mdm_file_loads_without_clip_and_samples_with_a_local_clip_folder(tmp_path, monkeypatch):
    from tests.model.conftest import write_clip_folder, write_official

    monkeypatch.delenv("SIMDIFF_CLIP_PATH", raising=False)
    path, _ = write_official(tmp_path)
    stats = tmp_path / "stats"
    stats.mkdir()
    np.save(stats / "Mean.npy", np.zeros(263, np.float32))
    np.save(stats / "Std.npy", np.ones(263, np.float32))
    with pytest.raises(MissingAssetError, match="normalisation stats"):
        load_model(path)
    loaded = load_model(path, stats_dir=stats)  # loading needs no CLIP weights
    assert not loaded.has_adapters and loaded.checkpoint.text_encoder == "clip-vit-b32"
    with pytest.raises(MissingAssetError, match="CLIP ViT-B/32"):
        generate("a person walks", model=loaded, seconds=0.5, sampler="ddim:2")
    with_clip = load_model(path, stats_dir=stats, text_encoder_path=write_clip_folder(tmp_path / "clip"))
    [m] = generate("a person walks", model=with_clip, seconds=0.5, sampler="ddim:2")
    assert m.num_frames == 10 and m.alpha == 0.0
    with pytest.raises(ConfigError, match="alpha.*backbone-only"):
        generate("a person walks", model=with_clip, seconds=0.5, sampler="ddim:2", alpha=0.5)
    # A model folder (simdiff-watch / simdiff-export --models) holding the official file and HumanML3D's stats.
    folder = tmp_path / "models" / "mdm"
    folder.mkdir(parents=True)
    (folder / "model.pt").write_bytes(path.read_bytes())
    (folder / "args.json").write_bytes((path.parent / "args.json").read_bytes())
    for name in ("Mean.npy", "Std.npy"):
        (folder / name).write_bytes((stats / name).read_bytes())
    np.save(folder / "Std.npy", np.full(263, 2.0, np.float32))
    beside = load_model(folder)
    assert beside.checkpoint.std is not None and float(beside.checkpoint.std[0]) == 2.0


def test_available_models_and_default_model():
    models = available_models()
    assert "simdiff-small" in models and models["simdiff-small"].is_file()
    default = load_model(None)
    assert default.name == "simdiff-small" and not default.provisional
    assert default.has_adapters and default.checkpoint.meta["mode"] == "adapters"  # trained on phi-labelled data
    assert load_model(None) is default  # cached
    [m] = generate("a person walks forward", seconds=1.0, sampler="ddim:3")
    assert m.num_frames == 20 and m.meta["model"] == "simdiff-small" and m.alpha == default.default_alpha
