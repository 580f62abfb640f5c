"""Training: the optimizer's parameter set, frozen backbone, checkpoints + loss curve, resume, EMA, DDP, learning."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from simdiff.errors import ConfigError, DatasetError
from simdiff.model import load_checkpoint, save_checkpoint
from simdiff.train import TrainConfig, build_model, build_optimizer, train
from tests.model.conftest import TINY, tiny_model

TINY_TRAIN = dict(backbone=TINY, batch_size=2, log_every=1, pad_to="batch")


@pytest.fixture
def tiny_backbone_file(tmp_path):
    return save_checkpoint(tmp_path / "backbone" / "model.pt", tiny_model(adapters=False),
                           stats=(np.zeros(263, np.float32), np.ones(263, np.float32)))


def test_adapter_training_optimizes_only_sim_encoder_and_adapters(tmp_path, tiny_backbone_file):
    config = TrainConfig(data=str(tmp_path), out_dir=str(tmp_path / "out"), mode="adapters",
                         init_from=str(tiny_backbone_file))
    model = build_model(config)
    optimizer = build_optimizer(model, config)
    optimized = {id(p) for group in optimizer.param_groups for p in group["params"]}
    names = {n for n, p in model.named_parameters() if id(p) in optimized}
    expected = {n for n, _ in model.named_parameters() if n.startswith("adapters.")}
    assert names == expected and any(n.startswith("adapters.sim_encoder.") for n in names)
    assert not any(p.requires_grad for p in model.backbone.parameters())
    assert isinstance(optimizer, torch.optim.Adam) and optimizer.defaults["lr"] == 1e-4
    backbone_cfg = TrainConfig(data=str(tmp_path), out_dir=str(tmp_path / "o2"), backbone=TINY)
    bb_model = build_model(backbone_cfg)
    bb_opt = build_optimizer(bb_model, backbone_cfg)
    assert isinstance(bb_opt, torch.optim.AdamW)
    assert sum(len(g["params"]) for g in bb_opt.param_groups) == len(list(bb_model.parameters()))


def test_adapter_run_keeps_backbone_bitwise_and_writes_both_checkpoint_kinds(tiny_phi_dataset, tiny_backbone_file,
                                                                              tmp_path):
    out = tmp_path / "adapters"
    result = train(TrainConfig(data=str(tiny_phi_dataset), out_dir=str(out), mode="adapters",
                               init_from=str(tiny_backbone_file), steps=3, lr=1e-3, **TINY_TRAIN))
    assert result.steps == 3
    base = load_checkpoint(tiny_backbone_file).model
    full = load_checkpoint(out / "model.pt")
    adapters_only = load_checkpoint(out / "adapters.pt")
    for a, b in zip(base.backbone.state_dict().values(), full.model.backbone.state_dict().values()):
        assert torch.equal(a, b)
    assert adapters_only.kind == "adapters" and full.kind == "full"
    assert any(p.abs().sum() > 0 for n, p in full.model.adapters.named_parameters() if ".up." in n)  # W_up moved
    for a, b in zip(full.model.state_dict().values(), adapters_only.model.state_dict().values()):
        assert torch.equal(a, b)


def test_velocity_loss_is_validated_and_recorded_in_the_checkpoint(tiny_phi_dataset, tiny_backbone_file, tmp_path):
    with pytest.raises(ConfigError, match="velocity_weight"):
        TrainConfig(data=".", out_dir=".", velocity_weight=-1.0)
    out = tmp_path / "smooth"
    result = train(TrainConfig(data=str(tiny_phi_dataset), out_dir=str(out), mode="adapters", velocity_weight=1.0,
                               init_from=str(tiny_backbone_file), steps=2, lr=1e-3, **TINY_TRAIN))
    assert result.steps == 2 and np.isfinite(result.final_loss)
    assert load_checkpoint(out / "model.pt").meta["velocity_weight"] == 1.0
    plain = tmp_path / "plain"
    train(TrainConfig(data=str(tiny_phi_dataset), out_dir=str(plain), mode="adapters",
                      init_from=str(tiny_backbone_file), steps=1, lr=1e-3, **TINY_TRAIN))
    assert "velocity_weight" not in load_checkpoint(plain / "model.pt").meta


def test_foot_contact_loss_and_default_guidance_are_validated_and_reach_the_checkpoint(tiny_dataset, tmp_path):
    for bad in (dict(foot_contact_weight=-1.0), dict(foot_contact_weight=float("nan")),
                dict(default_guidance=float("inf"))):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            TrainConfig(data=".", out_dir=".", **bad)
    out = tmp_path / "feet"
    result = train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), foot_contact_weight=50.0,
                               default_guidance=1.5, steps=2, lr=1e-3, **TINY_TRAIN))
    assert result.steps == 2 and np.isfinite(result.final_loss)
    ckpt = load_checkpoint(out / "model.pt")
    assert ckpt.meta["foot_contact_weight"] == 50.0 and ckpt.config.default_guidance == 1.5


def test_the_foot_contact_term_works_on_the_networks_layout():
    """Normalised [B, 263, 1, T] features and a [B, 1, 1, T] mask in, weight x the loss on raw features out."""
    from simdiff.geometric_losses import foot_contact_loss
    from simdiff.train import _foot_contact_term

    gen = torch.Generator().manual_seed(0)
    mean, std = torch.randn(263, generator=gen) * 0.1, torch.rand(263, generator=gen) + 0.5
    x0, pred = torch.randn(2, 263, 1, 12, generator=gen), torch.randn(2, 263, 1, 12, generator=gen)
    mask = torch.ones(2, 1, 1, 12, dtype=torch.bool)
    mask[1, ..., 7:] = False
    term = _foot_contact_term(3.0, (mean.numpy(), std.numpy()), torch.device("cpu"))

    def raw(x):
        return x[:, :, 0, :].transpose(1, 2) * std + mean

    torch.testing.assert_close(term(pred, x0, mask), 3.0 * foot_contact_loss(raw(pred), raw(x0), mask[:, 0, 0]))


def test_adapter_training_without_phi_is_refused(tiny_dataset, tiny_backbone_file, tmp_path):
    with pytest.raises(DatasetError, match="phi"):
        train(TrainConfig(data=str(tiny_dataset), out_dir=str(tmp_path / "o"), mode="adapters",
                          init_from=str(tiny_backbone_file), steps=1, **TINY_TRAIN))
    assert not (tmp_path / "o").exists()  # a refused run leaves no empty folder
    with pytest.raises(ConfigError, match="init_from"):
        TrainConfig(data="d", out_dir="o", mode="adapters")
    with pytest.raises(ConfigError, match="precision: expected one of fp32, bf16, auto"):
        TrainConfig(data="d", out_dir="o", precision="fp16")
    assert TrainConfig(data="d", out_dir="o", precision="auto").precision == "auto"  # resolved on the device


def test_backbone_run_writes_checkpoint_loss_curve_and_resumes(tiny_dataset, tmp_path):
    out = tmp_path / "bb"
    first = train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=3, ema_decay=0.9, **TINY_TRAIN))
    assert first.steps == 3
    for name in ("model.pt", "model.json", "train_state.pt", "loss.csv", "loss.png"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "loss.csv")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3] and all(float(r["loss"]) > 0 for r in rows)
    side = json.loads((out / "model.json").read_text())
    assert side["config"]["backbone"]["latent_dim"] == TINY.latent_dim and side["meta"]["steps"] == 3
    # the saved model holds the EMA weights, train_state the raw ones
    state = torch.load(out / "train_state.pt", weights_only=True)
    saved = load_checkpoint(out / "model.pt").model.state_dict()
    for name, ema_value in state["ema"].items():
        assert torch.equal(saved[name], ema_value)
    assert any(not torch.equal(state["trainable"][n], state["ema"][n]) for n in state["ema"])
    resumed = train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=5, ema_decay=0.9, resume=True,
                                **TINY_TRAIN))
    assert resumed.steps == 5
    assert [int(r["step"]) for r in csv.DictReader(open(out / "loss.csv"))] == [1, 2, 3, 4, 5]


def test_periodic_checkpoints_and_interrupt_leave_a_resumable_state(tiny_dataset, tmp_path):
    out = tmp_path / "periodic"
    seen = []

    def progress(step, total, loss):
        seen.append((step, (out / "train_state.pt").is_file()))
        if step == 3:
            raise KeyboardInterrupt  # as Ctrl-C would, mid-run

    with pytest.raises(KeyboardInterrupt):
        train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=10, checkpoint_minutes=1e-9,
                          precision="bf16", **TINY_TRAIN), progress=progress)
    assert seen == [(1, False), (2, True), (3, True)]  # saved after every step (checkpoint_minutes ~ 0)
    state = torch.load(out / "train_state.pt", weights_only=True)
    assert state["step"] == 3 and all(np.isfinite(h[1]) for h in state["history"])  # bf16 losses are finite
    assert train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=4, resume=True,
                             **TINY_TRAIN)).steps == 4


def test_cli_help_and_bad_arguments(capsys):
    from simdiff.cli.train import main

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0 and "torchrun" in capsys.readouterr().out
    assert main(["--data", "nowhere", "--out", "x", "--mode", "adapters"]) == 2
    assert "init_from" in capsys.readouterr().err


@pytest.mark.slow
def test_ddp_two_cpu_processes_on_gloo_stay_in_sync(tiny_dataset, tmp_path):
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "CUDA_VISIBLE_DEVICES": ""}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "simdiff.cli.train", "--data", str(tiny_dataset), "--out", str(out), "--steps", "4",
           "--batch-size", "1", "--latent-dim", "32", "--layers", "2", "--ff-size", "64", "--heads", "2",
           "--log-every", "1", "--pad-to", "batch", "--threads", "1"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    import re

    sums = dict(re.findall(r"rank (\d)/2 finished at step 4, parameter checksum (\S+)", proc.stderr))
    assert set(sums) == {"0", "1"} and sums["0"] == sums["1"], proc.stderr[-2000:]
    ckpt = load_checkpoint(out / "model.pt")
    assert ckpt.meta["steps"] == 4
    assert [int(r["step"]) for r in csv.DictReader(open(out / "loss.csv"))] == [1, 2, 3, 4]


def _sample_error(ckpt_path: Path, clips: dict[str, tuple[np.ndarray, str]], stats) -> float:
    """Mean over captions of the normalised RMS error between a sample for the caption and its training clip."""
    from simdiff.generation import load_model, generate

    mean, std = stats
    model = load_model(ckpt_path)
    errors = []
    for i, (feats, caption) in enumerate(clips.values()):
        [motion] = generate(caption, seconds=len(feats) / 20, seed=i, sampler="ddim:20", guidance=1.0, model=model)
        errors.append(float(np.sqrt((((motion.features - feats) / std) ** 2).mean())))
    return float(np.mean(errors))


@pytest.mark.slow
def test_a_tiny_model_learns_its_training_motions(tmp_path):
    """Samples of a briefly trained tiny model approach its training clips: the error falls with training."""
    from simdiff.model import BackboneConfig
    from tests.model.conftest import smooth_clip, write_dataset

    torch.set_num_threads(1)
    clips = {"walk": (smooth_clip(40, 1), "a person walks forward"), "jump": (smooth_clip(40, 2), "a person jumps")}
    data = write_dataset(tmp_path / "data", clips)
    stats = (np.load(data / "Mean.npy"), np.load(data / "Std.npy"))
    cfg = dict(data=str(data), out_dir=str(tmp_path / "run"), batch_size=2, lr=1e-3, log_every=50, pad_to="batch",
               backbone=BackboneConfig(latent_dim=64, ff_size=128, num_layers=2, num_heads=2, dropout=0.0,
                                       text_encoder="all-minilm-l6-v2", text_dim=384), seed=0)
    errors = []
    for steps in (1, 300, 600):
        train(TrainConfig(steps=steps, resume=True, **cfg))
        errors.append(_sample_error(tmp_path / "run" / "model.pt", clips, stats))
    assert errors[1] < errors[0] and errors[2] < 0.5 * errors[0], errors


def test_a_run_is_never_overwritten_and_resumes_only_as_it_was_started(tiny_dataset, tmp_path, caplog):
    import dataclasses

    out = tmp_path / "run"
    train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=2, **TINY_TRAIN))
    with pytest.raises(ConfigError, match="already holds a training run.*--resume.*--overwrite"):
        train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=2, **TINY_TRAIN))
    wider = {**TINY_TRAIN, "backbone": dataclasses.replace(TINY, latent_dim=TINY.latent_dim * 2)}
    with pytest.raises(ConfigError, match=f"other settings.*backbone.latent_dim: {TINY.latent_dim} there"):
        train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=3, resume=True, **wider))
    # The same run goes on, at the learning rate asked for now.
    train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=3, resume=True, lr=5e-4, **TINY_TRAIN))
    state = torch.load(out / "train_state.pt", weights_only=True)
    assert state["step"] == 3 and state["optimizer"]["param_groups"][0]["lr"] == 5e-4
    train(TrainConfig(data=str(tiny_dataset), out_dir=str(out), steps=1, overwrite=True, **TINY_TRAIN))
    assert [int(r["step"]) for r in csv.DictReader(open(out / "loss.csv"))] == [1]  # started again
    with caplog.at_level("WARNING", logger="simdiff.train"):
        train(TrainConfig(data=str(tiny_dataset), out_dir=str(tmp_path / "new"), steps=1, resume=True, **TINY_TRAIN))
    assert "nothing to resume" in caplog.text


def test_bad_training_numbers_are_refused(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for bad, message in (({"weight_decay": float("nan")}, "weight_decay"), ({"weight_decay": -1.0}, "weight_decay"),
                         ({"max_minutes": 0.0}, "max_minutes"), ({"max_minutes": float("nan")}, "max_minutes"),
                         ({"num_workers": -1}, "num_workers"), ({"default_guidance": -1.0}, "default_guidance"),
                         ({"out_dir": str(a_file)}, "is a file"), ({"resume": True, "overwrite": True}, "pick one")):
        with pytest.raises(ConfigError, match=message):
            TrainConfig(**{"data": "d", "out_dir": str(tmp_path / "o"), **bad})


def test_cli_threads_and_interrupt(capsys, monkeypatch, tiny_dataset, tmp_path):
    import simdiff.train
    from simdiff.cli.train import main

    with pytest.raises(SystemExit) as exc:
        main(["--data", str(tiny_dataset), "--out", str(tmp_path / "o"), "--threads", "0"])
    assert exc.value.code == 2

    def interrupted(config, progress=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(simdiff.train, "train", interrupted)
    assert main(["--data", str(tiny_dataset), "--out", str(tmp_path / "o")]) == 130
    assert "--resume" in capsys.readouterr().err


def test_cli_resume_takes_the_runs_own_shape(tiny_dataset, tmp_path, caplog):
    from simdiff.cli.train import main

    out = tmp_path / "run"
    common = ["--data", str(tiny_dataset), "--out", str(out), "--batch-size", "2", "--pad-to", "batch",
              "--min-frames", "24", "--log-every", "1"]
    shape = ["--latent-dim", "32", "--ff-size", "64", "--layers", "2", "--heads", "2", "--diffusion-steps", "100"]
    assert main(common + shape + ["--steps", "2"]) == 0
    with caplog.at_level("INFO", logger="simdiff.train"):
        assert main(common + ["--steps", "3", "--resume"]) == 0  # as the help's example: no size options
    assert "the run's own --latent-dim 32" in caplog.text
    assert torch.load(out / "train_state.pt", weights_only=True)["step"] == 3
    assert main(common + ["--steps", "4", "--resume", "--layers", "3"]) == 2  # given, and not the run's: refused
