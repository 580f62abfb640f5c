"""Sim Encoder and Motion Adapters: exact identity at alpha 0 and at init, effect once trained, CFG batching."""
from __future__ import annotations

import pytest
import torch

from simdiff.errors import ConfigError
from simdiff.model import AdapterConfig, CFGDenoiser, SimEncoder
from simdiff.model.simdiff_model import unfolded_forward
from tests.model.conftest import TINY, randomize_adapters, tiny_model

B, FRAMES = 3, 14


def inputs(seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(B, 263, 1, FRAMES, generator=gen)
    t = torch.tensor([3, 400, 999])
    text = torch.randn(B, TINY.text_dim, generator=gen)
    phi = torch.tensor([[-9.81, 0.0, 0.0], [-1.62, 0.0, 0.0], [-9.81, 4.0, -2.0]])
    return x, t, text, phi


@pytest.mark.parametrize("placement", ["after", "parallel"])
def test_alpha_zero_gives_exactly_the_backbone(placement):
    model = randomize_adapters(tiny_model(placement=placement))
    x, t, text, phi = inputs()
    with torch.no_grad():
        backbone = model.backbone(x, t, text)
        out = model(x, t, text, phi=phi, alpha=0.0)
        adapted = model(x, t, text, phi=phi, alpha=1.0)
    assert torch.equal(out, backbone)
    assert not torch.allclose(adapted, backbone)  # the adapters are non-trivial here


@pytest.mark.parametrize("placement", ["after", "parallel"])
@pytest.mark.parametrize("alpha", [0.1, 1.0, 7.5])
def test_fresh_model_gives_exactly_the_backbone_for_any_alpha(placement, alpha):
    model = tiny_model(placement=placement)
    x, t, text, phi = inputs(1)
    with torch.no_grad():
        assert torch.equal(model(x, t, text, phi=phi, alpha=alpha), model.backbone(x, t, text))


def test_trained_adapters_change_output_and_respond_to_phi():
    model = tiny_model()
    x, t, text, phi = inputs(2)
    optimizer = torch.optim.Adam(model.adapter_parameters(), lr=1e-2)
    target = torch.randn_like(x)
    model.train()
    for _ in range(5):
        loss = ((model(x, t, text, phi=phi, alpha=1.0) - target) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        base = model.backbone(x, t, text)
        out = model(x, t, text, phi=phi, alpha=1.0)
        moon = model(x, t, text, phi=torch.tensor([[-1.62, 0.0, 0.0]]).repeat(B, 1), alpha=1.0)
        earth = model(x, t, text, phi=torch.tensor([[-9.81, 0.0, 0.0]]).repeat(B, 1), alpha=1.0)
        half = model(x, t, text, phi=phi, alpha=0.5)
    assert (out - base).abs().max() > 1e-3
    assert (moon - earth).abs().max() > 1e-4
    assert (half - base).abs().max() < (out - base).abs().max()  # alpha scales the adapters' effect


def test_sim_projection_is_computed_once_per_sample_not_per_frame():
    model = randomize_adapters(tiny_model())
    x, t, text, phi = inputs()
    shapes = []
    hooks = [layer[site].sim.register_forward_hook(lambda m, i, o: shapes.append(tuple(i[0].shape)))
             for layer in model.adapters.layers for site in layer]
    with torch.no_grad():
        model(x, t, text, phi=phi, alpha=1.0)
    for h in hooks:
        h.remove()
    sim_dim = model.adapter_config.resolved_sim_dim(TINY.latent_dim)
    assert shapes == [(B, sim_dim)] * model.adapters.num_adapters


def test_sim_encoders_shapes_and_bad_input():
    cont = SimEncoder(AdapterConfig(), 512)
    assert cont(torch.zeros(4, 3)).shape == (4, 512)
    assert cont.embed.in_features == 3 and cont.embed.out_features == 64
    cat = SimEncoder(AdapterConfig(sim_encoder="categorical", num_classes=1), 512)
    assert cat(torch.zeros(2, dtype=torch.long)).shape == (2, 512)
    with pytest.raises(ConfigError, match="phi"):
        cont(torch.zeros(4, 2))
    with pytest.raises(ConfigError, match="phi"):
        cat(torch.ones(2, dtype=torch.long))  # class 1 of a one-class encoder
    with pytest.raises(ConfigError, match="alpha"):
        tiny_model()(*inputs()[:3], phi=inputs()[3], alpha=float("nan"))
    with pytest.raises(ConfigError, match="placement"):
        AdapterConfig(placement="inside")


def test_cfg_denoiser_batches_both_passes_into_one_forward_with_adapters_in_both():
    model = randomize_adapters(tiny_model())
    x, t, text, phi = inputs(3)
    calls = []
    hook = model.backbone.input_process.register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    denoiser = CFGDenoiser(model, text, phi=phi, alpha=0.7, guidance=2.5)
    with torch.no_grad():
        guided = denoiser(x, t)
    hook.remove()
    assert calls == [2 * B]
    with torch.no_grad():
        cond = model(x, t, text, phi=phi, alpha=0.7)
        uncond = model(x, t, torch.zeros_like(text), phi=phi, alpha=0.7)
    torch.testing.assert_close(guided, uncond + 2.5 * (cond - uncond), rtol=1e-5, atol=1e-5)
    with torch.no_grad():
        single = CFGDenoiser(model, text, phi=phi, alpha=0.7, guidance=1.0)(x, t)
    torch.testing.assert_close(single, cond, rtol=1e-6, atol=1e-6)
    with pytest.raises(ConfigError, match="guidance"):
        CFGDenoiser(model, text, phi=phi, guidance=float("inf"))
    with pytest.raises(ConfigError, match="phi"):
        CFGDenoiser(tiny_model(adapters=False), text, phi=phi)


def _rms(a: torch.Tensor) -> float:
    return float(a.float().pow(2).mean().sqrt())


@pytest.mark.parametrize("placement", ["after", "parallel"])
def test_folded_adapters_match_the_unfolded_formula_in_fp32_and_bf16(placement):
    """W_down (e_sim W_sim) folded into a per-sample bias and alpha into W_up give the paper's formula computed term
    by term, up to float rounding; in bf16 the fold costs no accuracy against the fp32 result."""
    model = randomize_adapters(tiny_model(placement=placement, seed=4), seed=5)
    x, t, text, phi = inputs(4)
    alpha = 0.7
    with torch.no_grad():
        projections = model.adapters.sim_projections(phi)
        ref = unfolded_forward(model, x, t, text, sim_projections=projections, alpha=alpha)
        folded = model(x, t, text, phi=phi, alpha=alpha)
        backbone = model.backbone(x, t, text)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            ref_bf16 = unfolded_forward(model, x, t, text, sim_projections=projections, alpha=alpha)
            folded_bf16 = model(x, t, text, phi=phi, alpha=alpha)
    effect = _rms(ref - backbone)
    assert effect > 1e-2  # the adapters matter here, so agreeing is not trivial
    torch.testing.assert_close(folded, ref, rtol=1e-5, atol=1e-5)  # measured: max 6e-7 against outputs ~0.6 RMS
    # bf16 (eps 2^-8): a few units in the last place apart, and no further from fp32 than the unfolded formula is
    torch.testing.assert_close(folded_bf16.float(), ref_bf16.float(), rtol=0.02, atol=0.03)
    assert _rms(folded_bf16.float() - ref) < 1.5 * _rms(ref_bf16.float() - ref)


def test_folded_gradients_match_the_unfolded_ones():
    """Training through the fold gives the same gradients to every adapter parameter and the Sim Encoder."""
    model = randomize_adapters(tiny_model(seed=6), seed=7)
    model.freeze_backbone()
    x, t, text, phi = inputs(5)
    target = torch.zeros_like(x)

    def grads(forward) -> dict[str, torch.Tensor]:
        model.zero_grad()
        ((forward() - target) ** 2).mean().backward()
        return {n: p.grad.clone() for n, p in model.adapters.named_parameters()}

    folded = grads(lambda: model(x, t, text, phi=phi, alpha=1.3))
    ref = grads(lambda: unfolded_forward(model, x, t, text, sim_projections=model.adapters.sim_projections(phi),
                                         alpha=1.3))
    assert folded.keys() == ref.keys() and all(g.abs().max() > 0 for g in ref.values())
    for name in ref:
        torch.testing.assert_close(folded[name], ref[name], rtol=1e-4, atol=1e-6, msg=name)


def test_cfg_denoiser_folds_once_per_chain_and_checks_alpha():
    model = randomize_adapters(tiny_model(seed=8), seed=9)
    x, t, text, phi = inputs(6)
    calls = []
    hooks = [layer[site].down.register_forward_hook(lambda m, i, o: calls.append(tuple(i[0].shape)))
             for layer in model.adapters.layers for site in layer]
    denoiser = CFGDenoiser(model, text, phi=phi, alpha=0.4, guidance=2.5)
    folds = list(calls)
    with torch.no_grad():
        outs = [denoiser(x, t) for _ in range(3)]
    for h in hooks:
        h.remove()
    d = TINY.latent_dim
    assert folds == [(1, 2 * B, d)] * model.adapters.num_adapters  # W_down s: once per sample, at construction
    assert len(calls) == len(folds)  # the steps never call the biased W_down Linear again
    assert all(torch.equal(o, outs[0]) for o in outs)
    with torch.no_grad():
        projections = model.adapters.sim_projections(torch.cat((phi, phi)))
        both = unfolded_forward(model, torch.cat((x, x)), torch.cat((t, t)), torch.cat((text, text)),
                                sim_projections=projections, alpha=0.4, text_drop=denoiser.text_drop)
    cond, uncond = both[:B], both[B:]
    torch.testing.assert_close(outs[0], uncond + 2.5 * (cond - uncond), rtol=1e-5, atol=1e-5)
    with pytest.raises(ConfigError, match="folded for alpha 0.4"):
        model(x, t, text, alpha=0.5, sim_context=model.sim_context(phi, alpha=0.4))
