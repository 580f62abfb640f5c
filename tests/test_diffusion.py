"""simdiff.diffusion against direct formulas, the official respacing loop worked by hand, and analytic models."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from simdiff.diffusion import (
    ChainState, GaussianDiffusion, ScheduleConfig, classifier_free_guidance, cosine_betas, make_sampler, masked_l2,
    respace, sample, space_timesteps,
)
from simdiff.errors import ConfigError

# "15,15,8,6,6" over T = 1000, worked by hand from the accumulated loop: five sections of 200 steps; strides
# 199/14, 199/14, 199/7, 199/5, 199/5. The exact values 7 * 199/14 = 99.5 accumulate to just below 99.5, so the
# loop keeps 99 and 299 where the closed form round(99.5) = 100 would keep 100 and 300.
DDIM50_TIMESTEPS = [
    0, 14, 28, 43, 57, 71, 85, 99, 114, 128, 142, 156, 171, 185, 199,
    200, 214, 228, 243, 257, 271, 285, 299, 314, 328, 342, 356, 371, 385, 399,
    400, 428, 457, 485, 514, 542, 571, 599,
    600, 640, 680, 719, 759, 799,
    800, 840, 880, 919, 959, 999,
]


# --- schedule -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("T", [1000, 50])
def test_cosine_betas_match_the_direct_float64_formula(T):
    u = np.arange(T + 1, dtype=np.float64) / T
    abar = np.cos((u + 0.008) / 1.008 * np.pi / 2) ** 2
    expected = np.minimum(1 - abar[1:] / abar[:-1], 0.999)
    betas = cosine_betas(T)
    assert betas.dtype == np.float64
    np.testing.assert_allclose(betas, expected, rtol=1e-12, atol=0)
    assert betas[-1] == 0.999  # the clip bites at the last step


def test_posterior_variance_is_fixed_small_with_log_clipped_at_t0():
    d = GaussianDiffusion.from_config()
    b, ab = d.betas, d.alphas_cumprod
    ab_prev = np.append(1.0, ab[:-1])
    np.testing.assert_allclose(d.posterior_variance, b * (1 - ab_prev) / (1 - ab), rtol=1e-12)
    assert d.posterior_variance[0] == 0.0
    assert d.posterior_log_variance_clipped[0] == math.log(d.posterior_variance[1])
    np.testing.assert_allclose(d.posterior_log_variance_clipped[1:], np.log(d.posterior_variance[1:]), rtol=1e-12)


def test_q_sample_and_masked_l2_by_hand():
    d = GaussianDiffusion.from_config()
    x0, noise = torch.randn(3, 5, 1, 4), torch.randn(3, 5, 1, 4)
    t = torch.tensor([0, 500, 999])
    xt = d.q_sample(x0, t, noise)
    for i, ti in enumerate(t.tolist()):
        ab = d.alphas_cumprod[ti]
        torch.testing.assert_close(xt[i], math.sqrt(ab) * x0[i] + math.sqrt(1 - ab) * noise[i])
    # prediction off by 2 on valid frames and by 10 on padding: the masked loss sees only the 2s.
    target = torch.zeros(2, 5, 1, 4)
    mask = torch.tensor([[1, 1, 0, 0], [1, 1, 1, 1]], dtype=torch.bool).reshape(2, 1, 1, 4)
    pred = torch.where(mask, torch.tensor(2.0), torch.tensor(10.0)).expand(2, 5, 1, 4)
    torch.testing.assert_close(masked_l2(pred, target, mask), torch.tensor([4.0, 4.0]))


def test_training_loss_is_zero_for_a_perfect_denoiser_and_uses_t_and_noise():
    d = GaussianDiffusion.from_config(ScheduleConfig(num_timesteps=100))
    x0 = torch.randn(4, 6, 1, 8)
    seen = {}

    def oracle(xt, t):  # inverts q_sample with the known noise: exact x0
        seen["t"] = t
        return (xt - d.q_sample(torch.zeros_like(x0), t, noise)) / torch.from_numpy(
            d.sqrt_alphas_cumprod[t.numpy()]).float().reshape(-1, 1, 1, 1)

    noise = torch.randn_like(x0)
    t = torch.tensor([1, 10, 50, 99])
    loss = d.training_loss(oracle, x0, torch.ones(4, 1, 1, 8, dtype=torch.bool), t=t, noise=noise)
    assert loss.shape == (4,) and float(loss.max()) < 1e-6  # float32 division by a tiny sqrt(abar) at t = 99
    assert torch.equal(seen["t"], t)
    drawn = d.training_loss(lambda xt, t: xt, x0, generator=torch.Generator().manual_seed(0))
    again = d.training_loss(lambda xt, t: xt, x0, generator=torch.Generator().manual_seed(0))
    assert torch.equal(drawn, again) and float(drawn.min()) > 0


def test_velocity_loss_costs_jitter_more_than_a_smooth_error_and_skips_padding():
    d = GaussianDiffusion.from_config(ScheduleConfig(num_timesteps=10))
    x0 = torch.zeros(2, 3, 1, 6)
    mask = torch.tensor([[1, 1, 1, 1, 1, 1], [1, 1, 1, 1, 0, 0]], dtype=torch.bool).reshape(2, 1, 1, 6)
    smooth = torch.full_like(x0, 0.5)  # off by 0.5 everywhere: no velocity error
    jitter = 0.5 * (-1.0) ** torch.arange(6.0).expand_as(x0)  # the same size, alternating every frame
    t = torch.tensor([3, 3])
    plain = {name: d.training_loss(lambda xt, t, p=p: p, x0, mask, t=t) for name, p in (("smooth", smooth),
                                                                                       ("jitter", jitter))}
    torch.testing.assert_close(plain["smooth"], plain["jitter"])  # MDM's loss cannot tell them apart
    weighted = {name: d.training_loss(lambda xt, t, p=p: p, x0, mask, t=t, velocity_weight=1.0)
                for name, p in (("smooth", smooth), ("jitter", jitter))}
    torch.testing.assert_close(weighted["smooth"], plain["smooth"])
    torch.testing.assert_close(weighted["jitter"], plain["jitter"] + 1.0)  # each difference is 1.0: squared 1
    # Padding frames take no part: a wild value after the clip's end changes nothing.
    wild = jitter.clone()
    wild[1, :, :, 4:] = 100.0
    torch.testing.assert_close(d.training_loss(lambda xt, t: wild, x0, mask, t=t, velocity_weight=1.0)[1],
                               weighted["jitter"][1])
    # An extra term (a geometric loss) sees the prediction, the target and the mask, and is added as it is.
    seen = []

    def extra(prediction, target, m):
        seen.append((prediction, target, m))
        return torch.tensor([0.25, 2.0])

    torch.testing.assert_close(d.training_loss(lambda xt, t: jitter, x0, mask, t=t, extra=extra),
                               plain["jitter"] + torch.tensor([0.25, 2.0]))
    assert seen[0][0] is jitter and seen[0][1] is x0 and seen[0][2] is mask


def test_schedule_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="cosine, linear"):
        ScheduleConfig(noise_schedule="sqrt")
    with pytest.raises(ConfigError, match="num_timesteps"):
        ScheduleConfig(num_timesteps=1)


# --- respacing ------------------------------------------------------------------------------------------------


def test_space_timesteps_matches_the_official_loop_worked_by_hand():
    kept = space_timesteps(1000, "15,15,8,6,6")
    assert kept == DDIM50_TIMESTEPS
    assert 99 in kept and 299 in kept and 100 not in kept and 300 not in kept
    # T % n != 0: sections of 6 and 5 steps; 2.5 rounds half-to-even to 2, as Python's round does.
    assert space_timesteps(11, "3,3") == [0, 2, 5, 6, 8, 10]
    assert space_timesteps(11, [3, 3]) == [0, 2, 5, 6, 8, 10]
    assert space_timesteps(10, "1,1") == [0, 5]  # c = 1 keeps the section start
    assert space_timesteps(1000, "1000") == list(range(1000))


def test_space_timesteps_ddimN_is_the_integer_stride():
    assert space_timesteps(1000, "ddim50") == list(range(0, 1000, 20))
    assert space_timesteps(1000, "ddim3") == [0, 334, 668]  # stride 334: range(0, 1000, 334)
    with pytest.raises(ConfigError, match="no integer stride"):
        space_timesteps(1000, "ddim999")


@pytest.mark.parametrize("spec", ["15,15,x", "", "600,600", "-1,5", "ddimx"])
def test_space_timesteps_rejects_bad_specs(spec):
    with pytest.raises(ConfigError, match="spec"):
        space_timesteps(1000, spec)


def test_respace_keeps_alpha_bar_and_maps_back():
    base = GaussianDiffusion.from_config()
    respaced, tmap = respace(base, DDIM50_TIMESTEPS)
    assert tmap.tolist() == DDIM50_TIMESTEPS
    np.testing.assert_allclose(respaced.alphas_cumprod, base.alphas_cumprod[DDIM50_TIMESTEPS], rtol=1e-9)
    full, identity = respace(base, range(1000))
    np.testing.assert_allclose(full.betas, base.betas, rtol=1e-9)
    assert identity.tolist() == list(range(1000))


# --- sampler names --------------------------------------------------------------------------------------------


def test_named_samplers():
    ddpm = make_sampler("ddpm1000")
    assert ddpm.method == "ddpm" and ddpm.num_steps == 1000 and ddpm.timestep_map.tolist() == list(range(1000))
    ddim = make_sampler("ddim50")
    assert ddim.method == "ddim" and ddim.eta == 0.0 and ddim.timestep_map.tolist() == DDIM50_TIMESTEPS
    assert make_sampler("ddim:15,15,8,6,6").timestep_map.tolist() == DDIM50_TIMESTEPS
    assert make_sampler("ddpm:ddim100").timestep_map.tolist() == list(range(0, 1000, 10))
    assert make_sampler("ddim:10", ScheduleConfig(num_timesteps=100), eta=0.5).eta == 0.5
    assert ddim.indices[0] == 49 and ddim.indices[-1] == 0


@pytest.mark.parametrize("name", ["ddim", "ddim100", "euler:50", "ddim:", "DDIM50", ""])
def test_unknown_sampler_names_list_the_allowed_forms(name):
    with pytest.raises(ConfigError) as info:
        make_sampler(name)
    for form in ("ddpm1000", "ddim50", "ddim:<spec>", "ddpm:<spec>"):
        assert form in str(info.value)


def test_sampler_argument_errors():
    with pytest.raises(ConfigError, match="only DDIM"):
        make_sampler("ddpm1000", eta=1.0)
    with pytest.raises(ConfigError, match="ddpm1000.*100-step"):
        make_sampler("ddpm1000", ScheduleConfig(num_timesteps=100))
    with pytest.raises(ConfigError, match="precision"):
        sample(lambda x, t: x, (1, 2), "ddim:5", precision="fp16")


# --- samplers with analytic denoisers -------------------------------------------------------------------------


def test_ddim_eta0_lands_exactly_on_a_fixed_x0():
    target = torch.randn(2, 7, 1, 5, generator=torch.Generator().manual_seed(3))
    out = sample(lambda x, t: target.clone(), target.shape, "ddim50", torch.Generator().manual_seed(0))
    assert torch.equal(out, target)
    ddpm = sample(lambda x, t: target.clone(), target.shape, "ddpm:100", torch.Generator().manual_seed(0))
    torch.testing.assert_close(ddpm, target, rtol=0, atol=1e-5)


MU, S = 0.7, 0.4  # data x0 ~ N(MU, S^2), independently per entry


def gaussian_denoiser(base: GaussianDiffusion):
    """The exact E[x0 | x_t] for Gaussian data; it reads abar at the ORIGINAL timestep it is given."""

    def denoise(x, t):
        ab = torch.from_numpy(base.alphas_cumprod[t.numpy()]).reshape(-1, *([1] * (x.ndim - 1)))
        gain = ab.sqrt() * S**2 / (ab * S**2 + 1 - ab)
        return (MU + gain * (x.double() - ab.sqrt() * MU)).float()

    return denoise


def ddim_affine_map(sampler, base):
    """x_final = A x_T + B for DDIM eta = 0 with the Gaussian denoiser, propagated in float64 by hand."""
    A, B = 1.0, 0.0
    for k in sampler.indices:
        ab_t = base.alphas_cumprod[sampler.timestep(k)]
        a, ap = sampler.schedule.alphas_cumprod[k], sampler.schedule.alphas_cumprod_prev[k]
        g = math.sqrt(ab_t) * S**2 / (ab_t * S**2 + 1 - ab_t)
        p, q = g, MU * (1 - g * math.sqrt(ab_t))  # x0_hat = p x + q
        r = math.sqrt(1 / a - 1)
        cx = math.sqrt(ap) * p + math.sqrt(1 - ap) * (1 / math.sqrt(a) - p) / r
        c0 = math.sqrt(ap) * q - math.sqrt(1 - ap) * q / r
        A, B = cx * A, cx * B + c0
    return A, B


def test_ddim_with_the_exact_gaussian_denoiser_matches_the_hand_propagated_map():
    base = GaussianDiffusion.from_config()
    sampler = make_sampler("ddim50", base)
    x_T = torch.randn(4, 3, 1, 6, generator=torch.Generator().manual_seed(1))
    out = sample(gaussian_denoiser(base), x_T.shape, sampler, noise=x_T)
    A, B = ddim_affine_map(sampler, base)
    torch.testing.assert_close(out, (A * x_T.double() + B).float(), rtol=1e-5, atol=1e-5)
    # ...and that map takes N(0, 1) to (nearly) the data distribution N(MU, S^2).
    assert abs(B - MU) < 1e-3 and abs(A - S) < 0.015  # 50 steps shrink the std by ~3%


def test_ddpm_with_the_exact_gaussian_denoiser_samples_the_data_distribution():
    base = GaussianDiffusion.from_config()
    sampler = make_sampler("ddpm1000", base)
    # The chain is linear-Gaussian: propagate its exact mean and variance by hand, in float64.
    m, v = 0.0, 1.0
    for k in sampler.indices:
        ab = base.alphas_cumprod[k]
        g = math.sqrt(ab) * S**2 / (ab * S**2 + 1 - ab)
        c1, c2 = base.posterior_mean_coef1[k], base.posterior_mean_coef2[k]
        var = math.exp(base.posterior_log_variance_clipped[k]) if k > 0 else 0.0
        m = c1 * (MU + g * (m - math.sqrt(ab) * MU)) + c2 * m
        v = (c1 * g + c2) ** 2 * v + var
    assert abs(m - MU) < 1e-3 and abs(math.sqrt(v) - S) < 0.01
    out = sample(gaussian_denoiser(base), (64, 50, 1, 20), sampler, torch.Generator().manual_seed(0)).double()
    n = out.numel()
    assert abs(out.mean().item() - m) < 4 * math.sqrt(v / n)
    assert abs(out.var().item() - v) < 4 * v * math.sqrt(2 / n)


def test_ddim_eta1_is_stochastic_and_still_samples_the_data_distribution():
    base = GaussianDiffusion.from_config()
    out = sample(gaussian_denoiser(base), (64, 50, 1, 20), make_sampler("ddim:100", base, eta=1.0),
                 torch.Generator().manual_seed(0)).double()
    assert abs(out.mean().item() - MU) < 0.01 and abs(out.std().item() - S) < 0.02


# --- determinism, hooks, progress, guidance, precision --------------------------------------------------------


def test_same_seed_same_draws_whatever_the_conditioning():
    shape = (2, 4, 1, 3)
    firsts, states = [], []
    for gravity in (-9.81, -1.62):  # two "conditions": different denoisers, same seed
        seen = []

        def denoiser(x, t, g=gravity, seen=seen):
            seen.append(x.clone())
            return torch.tanh(x) * g

        gen = torch.Generator().manual_seed(7)
        sample(denoiser, shape, "ddpm:20", gen)
        firsts.append(seen[0])
        states.append(gen.get_state())
    assert torch.equal(firsts[0], firsts[1])  # same initial noise
    assert torch.equal(states[0], states[1])  # same number and order of draws
    run = lambda seed: sample(lambda x, t: torch.tanh(x), shape, "ddpm:20", torch.Generator().manual_seed(seed))
    assert torch.equal(run(3), run(3)) and not torch.equal(run(3), run(4))


def test_hook_sees_every_step_with_its_index_and_original_timestep_and_can_replace_x0():
    calls, ticks = [], []
    replacement = torch.full((1, 3, 1, 4), 0.25)

    def hook(x0, index, t):
        calls.append((index, t))
        return replacement if index < 4 else None  # PhysDiff's End4/Space1: the last four steps

    out = sample(lambda x, t: torch.zeros_like(x), (1, 3, 1, 4), "ddim50", torch.Generator().manual_seed(0),
                 progress=lambda step, total: ticks.append((step, total)), x0_hook=hook)
    assert calls == [(i, DDIM50_TIMESTEPS[i]) for i in range(49, -1, -1)]
    assert ticks == [(s, 50) for s in range(1, 51)]
    assert torch.equal(out, replacement)  # DDIM eta 0 lands on the last x0, the hook's
    with pytest.raises(ConfigError, match="x0_hook"):
        sample(lambda x, t: x, (1, 3, 1, 4), "ddim:5", x0_hook=lambda x0, i, t: x0[:, :1])


def test_a_kept_chain_state_goes_on_to_the_same_sample_bit_for_bit():
    shape = (2, 4, 1, 3)
    denoiser = lambda x, t: torch.tanh(x) * 0.9 + 0.01 * t.float().view(-1, 1, 1, 1)
    whole = sample(denoiser, shape, "ddpm:20", torch.Generator().manual_seed(5))  # stochastic: draws every step
    kept: dict = {7: None, 19: None}
    again = sample(denoiser, shape, "ddpm:20", torch.Generator().manual_seed(5), states=kept)
    assert torch.equal(again, whole)  # keeping states changes nothing
    state = kept[7]
    assert isinstance(state, ChainState) and state.index == 7 and state.sampler == "ddpm:20"
    ticks, seen = [], []
    resumed = sample(lambda x, t: (seen.append(int(t[0])), denoiser(x, t))[1], shape, "ddpm:20",
                     torch.Generator().manual_seed(99), start=state,  # the state's generator wins
                     progress=lambda step, total: ticks.append(step))
    assert torch.equal(resumed, whole)
    assert len(seen) == 8 and ticks == list(range(13, 21))  # indices 7..0 only, counted as steps 13..20
    # the state before the first step is the initial noise
    assert torch.equal(kept[19].x, torch.randn(shape, generator=torch.Generator().manual_seed(5)))


def test_chain_state_refusals():
    shape = (1, 3, 1, 4)
    kept: dict = {2: None}
    sample(lambda x, t: x * 0.5, shape, "ddim:5", torch.Generator().manual_seed(0), states=kept)
    state = kept[2]
    with pytest.raises(ConfigError, match="does not belong"):
        sample(lambda x, t: x, shape, "ddim:10", torch.Generator(), start=state)
    with pytest.raises(ConfigError, match="shape"):
        sample(lambda x, t: x, (2, 3, 1, 4), "ddim:5", torch.Generator(), start=state)
    with pytest.raises(ConfigError, match="generator"):
        sample(lambda x, t: x, shape, "ddim:5", None, start=state)
    with pytest.raises(ConfigError, match="noise or start"):
        sample(lambda x, t: x, shape, "ddim:5", torch.Generator(), start=state, noise=torch.zeros(shape))


def test_classifier_free_guidance_batches_both_passes_into_one_forward():
    calls = []

    def model_fn(x, t, cond):
        calls.append((x.shape[0], t.clone(), cond))
        return x * cond["text"].reshape(-1, 1) + cond["sim"].reshape(-1, 1)

    x, t = torch.ones(2, 3), torch.tensor([5, 5])
    cond = {"text": torch.tensor([2.0, 3.0]), "sim": torch.tensor([0.5, 0.5]), "alpha": 0.1}
    uncond = {"text": torch.zeros(2), "sim": torch.tensor([0.5, 0.5]), "alpha": 0.1}
    out = classifier_free_guidance(model_fn, cond, uncond, 2.5)(x, t)
    assert len(calls) == 1 and calls[0][0] == 4 and calls[0][1].tolist() == [5, 5, 5, 5]
    c, u = torch.tensor([2.5, 3.5]), torch.tensor([0.5, 0.5])
    torch.testing.assert_close(out, (u + 2.5 * (c - u)).reshape(-1, 1).expand(2, 3))
    calls.clear()
    torch.testing.assert_close(classifier_free_guidance(model_fn, cond, uncond, 1.0)(x, t), c.reshape(-1, 1).expand(2, 3))
    assert calls[0][0] == 2
    with pytest.raises(ConfigError, match="alpha"):
        classifier_free_guidance(model_fn, cond, {**uncond, "alpha": 1.0}, 2.5)


def test_bf16_autocast_path_stays_close_to_fp32():
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(16, 64), torch.nn.GELU(), torch.nn.Linear(64, 16))
    denoiser = lambda x, t: net(x)
    runs = {p: sample(denoiser, (4, 16), "ddim:10", torch.Generator().manual_seed(0), precision=p)
            for p in ("fp32", "bf16")}
    assert runs["bf16"].dtype == torch.float32
    err = (runs["bf16"] - runs["fp32"]).abs().max().item()
    assert 0 < err < 0.05 * runs["fp32"].abs().max().item()


def test_auto_precision_is_bf16_only_where_the_device_has_it_natively(monkeypatch, caplog):
    from simdiff.diffusion import sampling

    for native, expected in ((True, "bf16"), (False, "fp32")):
        monkeypatch.setattr(sampling, "native_bf16", lambda device, native=native: native)
        assert sampling.resolve_precision("auto", "cpu") == expected
        assert sampling.resolve_precision("fp32", "cpu") == "fp32"
    monkeypatch.setattr(sampling, "_warned_emulated", set())
    with caplog.at_level("WARNING", logger="simdiff.diffusion.sampling"):
        assert sampling.resolve_precision("bf16", "cpu") == "bf16"  # asked for: kept, but said to be slow
        assert sampling.resolve_precision("bf16", "cpu") == "bf16"
    assert caplog.text.count("no native bf16") == 1  # once per device, not once per call
    with pytest.raises(ConfigError, match="fp32, bf16, auto"):
        sampling.resolve_precision("fp16", "cpu")
    # this machine's answer is a plain bool from torch's own CPU probes
    assert isinstance(sampling.native_bf16("cpu"), bool)
    x = sample(lambda x, t: 0.5 * x, (2, 3), "ddim:5", torch.Generator().manual_seed(0), precision="auto")
    assert x.dtype == torch.float32 and torch.isfinite(x).all()
