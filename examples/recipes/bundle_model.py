"""Last stage of ``examples/recipes/simdiff_small.sh``: choose the default alpha and bundle the model with its card.

    python examples/recipes/bundle_model.py --run runs/simdiff-small --dest simdiff/assets/models/simdiff-small

Reads the run folder the recipe wrote (``library/``, ``backbone/``, ``diverse/``, ``adapters/``, ``alpha_val/``,
``stages.log``) and writes into ``--dest``: ``model.pt`` + ``model.json`` (the adapter model with the chosen
default alpha stored in its config), ``backbone_loss.csv``/``.png``, ``adapters_loss.csv``/``.png`` and
``MODEL_CARD.md`` (configuration, data sizes, steps, wall times, loss curves, the alpha choice, GPU or not).

Alpha rule (on the validation split, Table 2 of ``simdiff-eval --split val``, and the environment response of
``probe_alpha.py`` in ``alpha_val/response.json`` when present): a probed scale whose jump samples the simulator's
input check refuses more often than ``MAX_REFUSED`` (broken skeletons) is never chosen, and when every probed scale
is refused that often the model is not bundled at all; of the rest, only the scales that meet the response targets
(apex-vs-gravity rho <= -0.9 on average over the series, drift with the wind's sign >= 95%, and every jump prompt's
flight longer in the weakest gravity than on Earth) are candidates, or if none does, the ones nearest to them (rho's
excess plus the wind share's shortfall plus the share of jump prompts whose flight is not longer); among the
candidates whose FID is at most 1.2x the backbone's and whose R-precision top-3 is at most 0.03 below it (the
issue's quality bounds), the one with the lowest penetration/backbone + sliding/backbone; if none keeps quality,
the candidate with the lowest FID. The probe's jitter share is shown beside them, not weighed.

An adapter retrain of the bundled model on its frozen backbone (a new recipe for the adapters only) is bundled with

    python examples/recipes/bundle_model.py --promote runs/X-adapters/model.pt \
        --dest simdiff/assets/models/simdiff-small --binary simdiff/assets/models/simdiff-small-binary \
        --alpha-val runs/X-alpha --note "what the adapters were trained on"

which checks the backbone is the bundled one tensor for tensor and re-points the binary variant at the new file.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from simdiff.evaluation.environment_response import GRAVITIES, RHO_TARGET, WIND_SIGN_TARGET
from simdiff.physics.environment import EARTH_GRAVITY


#: Share of a probe's jump samples that the simulator's input check may refuse (bones changing length, a
#: teleporting root) at a scale that can become the default: one in twenty (version 4's default: 4 of 108).
MAX_REFUSED = 0.05


def refused_share(probe: dict) -> float:
    """Share of one alpha's probed jump samples refused by the simulator's input check (0 for older probes)."""
    return probe.get("refused", 0) / max(probe.get("samples", 1), 1)


def flight_shortfall(probe: dict) -> float:
    """Share of one alpha's probed jump prompts whose flight in the weakest gravity is not longer than on Earth:
    the target's "flight lasts longer in low gravity", which rho (the apex's order) does not cover. Flights are
    listed per gravity of ``GRAVITIES`` (probe_alpha.py); a probe without them counts nothing."""
    flights = probe.get("flight", {})
    if not flights:
        return 0.0
    low, earth = GRAVITIES.index(max(GRAVITIES)), GRAVITIES.index(EARTH_GRAVITY)
    return sum(f[low] <= f[earth] for f in flights.values()) / len(flights)


def response_shortfall(probe: dict) -> float:
    """How far one alpha of probe_alpha.py's output is from the environment-response targets: rho above its
    target plus the wind-sign share below its own plus :func:`flight_shortfall` (0 when all are met; a scale with
    no response at all, NaN rho, counts rho as 1 short)."""
    rho = probe.get("rho_mean", float("nan"))
    rho_short = 1.0 if rho != rho else max(0.0, rho - RHO_TARGET)
    return rho_short + max(0.0, WIND_SIGN_TARGET - probe.get("wind_sign", 0.0)) + flight_shortfall(probe)


def meets_response(probe: dict) -> bool:
    """One alpha of probe_alpha.py's output: does it meet the environment-response targets?"""
    return response_shortfall(probe) == 0.0


def choose_alpha(results: dict, response: dict | None = None) -> tuple[float, list[str]]:
    """(alpha, the Markdown table lines explaining the choice) from simdiff-eval's results.json and, if given,
    probe_alpha.py's response JSON. ConfigError when every probed scale breaks skeletons too often."""
    from simdiff.errors import ConfigError

    rows = results["table2"]
    probes = {float(a): p for a, p in (response or {}).get("alphas", {}).items()}
    base = next(r for r in rows if r["alpha"] == 0.0)
    bt = base["text"]

    def score(r: dict) -> float:
        return (r["physics"]["penetration"] / max(base["physics"]["penetration"], 1e-9)
                + r["physics"]["sliding"] / max(base["physics"]["sliding"], 1e-9))

    def keeps_quality(r: dict) -> bool:
        t = r["text"]
        return (t["fid"]["mean"] <= 1.2 * bt["fid"]["mean"]
                and t["r_precision_top3"]["mean"] >= bt["r_precision_top3"]["mean"] - 0.03)

    candidates = [r for r in rows if r["alpha"] > 0.0]
    probed = [r for r in candidates if r["alpha"] in probes]
    broken = [r["alpha"] for r in probed if refused_share(probes[r["alpha"]]) > MAX_REFUSED]
    if probed and len(broken) == len(probed):
        shares = ", ".join(f"{a:g}: {refused_share(probes[a]):.0%}" for a in broken)
        raise ConfigError(f"alpha: every probed scale breaks skeletons too often to be bundled (jump samples "
                          f"refused by the simulator's input check, at most {MAX_REFUSED:.0%} allowed: {shares})")
    candidates = [r for r in candidates if r["alpha"] not in broken]
    probed = [r for r in probed if r["alpha"] not in broken]
    nearest = min((response_shortfall(probes[r["alpha"]]) for r in probed), default=None)
    responsive = [r for r in probed if response_shortfall(probes[r["alpha"]]) == nearest]
    if responsive:  # the response targets first: the scales meeting them, or if none does, the nearest
        candidates = responsive
    ok = [r for r in candidates if keeps_quality(r)]
    chosen = min(ok, key=score) if ok else min(candidates, key=lambda r: r["text"]["fid"]["mean"])
    def response_cells(alpha: float) -> str:
        p = probes.get(alpha)
        if p is None:
            return "- | - | - | - | -"
        jitter = f"{p['jitter_ratio']:.1%}" if "jitter_ratio" in p else "-"  # probes before 2026-12-18 lack it
        refused = f"{p['refused']}/{p['samples']}" if "refused" in p else "-"
        return f"{p['rho_mean']:.2f} | {p['wind_sign']:.0%} | {jitter} | {refused} | {meets_response(p)}"

    lines = ["| alpha | FID | R-prec top-3 | penetration mm | sliding mm | keeps quality | physics score | "
             "rho | wind sign | jitter frames | refused | meets response |",
             "|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        mark = " **(chosen)**" if r is chosen else ""
        lines.append(f"| {r['alpha']:g}{mark} | {r['text']['fid']['mean']:.3f} | "
                     f"{r['text']['r_precision_top3']['mean']:.3f} | {r['physics']['penetration']:.3f} | "
                     f"{r['physics']['sliding']:.3f} | {'-' if r is base else keeps_quality(r)} | {score(r):.2f} | "
                     f"{'- | - | - | - | -' if r is base else response_cells(r['alpha'])} |")
    if not responsive:
        among = "all scales"
    elif nearest == 0.0:
        among = "the scales meeting the response targets"
    else:
        among = (f"the scales nearest to the response targets (none meets them; shortfall {nearest:.2f}: rho above "
                 f"{RHO_TARGET:g} plus wind sign below {WIND_SIGN_TARGET:.0%} plus the share of jump prompts whose "
                 "flight is not longer in low gravity)")
    rule = "lowest physics score among those keeping quality" if ok else "none keeps quality: lowest FID"
    excluded = (f" Not candidates, for breaking skeletons (more than {MAX_REFUSED:.0%} of jump samples refused): "
                f"{', '.join(f'{a:g}' for a in broken)}." if broken else "")
    return float(chosen["alpha"]), lines + ["", f"Rule: {rule}, among {among}.{excluded}"]


def stage_minutes(log: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    if log.is_file():
        for line in log.read_text().splitlines():
            name, start, end = line.split()
            out[name] = (int(end) - int(start)) / 60.0
    return out


def _json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.is_file() else {}


def _with_default_alpha(trained, alpha: float):
    """The trained model's weights in a model whose adapter config stores ``alpha`` as its default."""
    from simdiff.model import SimDiffModel

    model = SimDiffModel(trained.config.backbone, dataclasses.replace(trained.config.adapters, default_alpha=alpha))
    model.load_state_dict(trained.model.state_dict())
    return model


def bundle(run: Path, dest: Path) -> Path:
    import torch

    from simdiff.model import load_checkpoint, save_checkpoint

    trained = load_checkpoint(run / "adapters" / "model.pt")
    alpha, alpha_lines = choose_alpha(_json(run / "alpha_val" / "results.json"),
                                      _json(run / "alpha_val" / "response.json") or None)
    model = _with_default_alpha(trained, alpha)
    backbone_meta = _json(run / "backbone" / "model.json").get("meta", {})
    library = _json(run / "library" / "library.json")
    augment = _json(run / "diverse" / "augment.json")
    if augment:
        data_line = (f"`simdiff-dataset augment --setting diverse`: {augment.get('units')} rollouts, "
                     f"{augment.get('kept')} kept ({augment.get('kept', 0) / max(augment.get('units', 1), 1):.0%}), "
                     f"mode {augment.get('mode')}")
    else:  # adapters trained on a dataset made outside the recipe (often a `simdiff-dataset merge`)
        dataset = trained.meta.get("dataset")
        merged = _json(Path(dataset) / "merge.json") if dataset else {}
        augment = {"kept": merged.get("clips", {}).get("train")}
        data_line = (f"`{dataset}`: {augment['kept']} train clips, merged from "
                     f"{', '.join(f'`{s}`' for s in merged['sources'])}" if merged else f"`{dataset}` (not recorded)")
    walls = stage_minutes(run / "stages.log")
    gpu = torch.cuda.is_available()
    meta = {**trained.meta, "provisional": False, "adapters_trained": True, "default_alpha_rule": "val Table 2 + response",
            "backbone_steps": backbone_meta.get("steps"), "adapter_steps": trained.meta.get("steps"),
            "augmented_pairs": augment.get("kept"), "gpu": gpu}
    dest.mkdir(parents=True, exist_ok=True)
    path = save_checkpoint(dest / "model.pt", model, schedule=trained.config.schedule,
                           stats=(trained.mean, trained.std), meta=meta,
                           default_guidance=trained.config.default_guidance)
    for stage in ("backbone", "adapters"):
        for ext in ("csv", "png"):
            src = run / stage / f"loss.{ext}"
            if src.is_file():
                shutil.copyfile(src, dest / f"{stage}_loss.{ext}")
    b, a = trained.config.backbone, trained.config.adapters
    card = [
        f"# {dest.name}", "",
        "SimDiff at small scale, trained on this project's built-in motion library with "
        "`examples/recipes/simdiff_small.sh` (both stages with `simdiff-train`; data with `simdiff-dataset`).", "",
        "| | |", "|---|---|",
        f"| backbone | MDM transformer encoder, d {b.latent_dim}, {b.num_layers} layers, {b.num_heads} heads, "
        f"ff {b.ff_size}, text {b.text_encoder} ({b.text_dim}-d) |",
        f"| adapters | {a.sim_encoder} Sim Encoder, placement {a.placement}, "
        f"**default alpha {alpha:g}** (chosen on the validation split, below) |",
        f"| backbone data | built-in library: {library.get('clips')} clips, splits {library.get('splits')} |",
        f"| adapter data | {data_line} |",
        f"| steps | backbone {backbone_meta.get('steps')}, adapters {trained.meta.get('steps')} (backbone frozen) |",
        f"| final loss | backbone {backbone_meta.get('final_loss')}, adapters {trained.meta.get('final_loss')} |",
        f"| wall time (min) | {', '.join(f'{k} {v:.0f}' for k, v in walls.items()) or 'not recorded'} |",
        f"| GPU | {'yes' if gpu else 'no (CPU only)'} |", "",
        "## Loss curves", "", "![backbone loss](backbone_loss.png)", "", "![adapter loss](adapters_loss.png)", "",
        "## Default alpha (validation split, `simdiff-eval --split val --quick`)", "", *alpha_lines, "",
        "## Metrics", "",
        "The test-split evaluation (Table 1 and 2 analogues, environment response, inference time, targets) is "
        "`docs/eval/` in the repository, made by `simdiff-eval --model " + dest.name + "`.", "",
        f"Bundled {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC from `{run}`.", ""]
    (dest / "MODEL_CARD.md").write_text("\n".join(card))
    return path


def bundle_binary(run: Path, dest: Path, backbone: Path) -> Path:
    """The binary-setting variant (``RUN/binary_adapters``): an adapter-only file on ``backbone`` (the bundled
    default's ``model.pt``, named by path and SHA-256, so the package holds the backbone once), its loss curve,
    and a card stub with the figures the stages recorded. Its default alpha is the training default, 1: the
    adapters are trained at alpha 1 and gravity and wind are not inputs, so no response rule applies."""
    from simdiff.model import load_checkpoint, save_checkpoint

    trained = load_checkpoint(run / "binary_adapters" / "model.pt")
    augment = _json(run / "binary" / "augment.json")
    dest.mkdir(parents=True, exist_ok=True)
    path = save_checkpoint(dest / "model.pt", trained.model, kind="adapters", schedule=trained.config.schedule,
                           stats=(trained.mean, trained.std), backbone_path=backbone, meta=trained.meta,
                           default_guidance=trained.config.default_guidance)
    for ext in ("csv", "png"):
        if (run / "binary_adapters" / f"loss.{ext}").is_file():
            shutil.copyfile(run / "binary_adapters" / f"loss.{ext}", dest / f"loss.{ext}")
    if not (dest / "MODEL_CARD.md").is_file():  # a written card is kept: it holds measurements
        walls = stage_minutes(run / "stages.log")
        (dest / "MODEL_CARD.md").write_text("\n".join([
            f"# {dest.name}", "",
            "The binary-setting SimDiff variant: a categorical Sim Encoder (one class, 'tracked under Earth in still "
            f"air') and Motion Adapters on the frozen backbone of `{backbone}`.", "",
            f"| data | `simdiff-dataset augment --setting binary`: {augment.get('units')} rollouts, "
            f"{augment.get('kept')} kept |",
            f"| steps, final loss | {trained.meta.get('steps')}, {trained.meta.get('final_loss')} |",
            f"| wall time (min) | {', '.join(f'{k} {v:.0f}' for k, v in walls.items()) or 'not recorded'} |", "",
            "![adapter loss](loss.png)", "",
            f"Measure it with `simdiff-eval --model {dest} --quick --split val`.", ""]))
    return path


_BACKBONE_META = ("backbone", "backbone_steps")


def promote(checkpoint: Path, dest: Path, binary: Path | None = None, note: str | None = None,
            alpha_val: Path | None = None, version: str | None = None) -> Path:
    """Bundle an adapter retrain of the bundled model (``simdiff-train --mode adapters --init-from DEST/model.pt``)
    in place of ``DEST/model.pt``, and re-point the adapter-only ``binary`` variant at the new file.

    Refused unless the retrain's frozen backbone and Mean/Std equal the bundled file's tensor for tensor: the
    binary variant's adapters were trained on that backbone, and its SHA-256 reference is only rewritten when the
    weights it names are unchanged. The loss curve is copied beside the model; the card (its measurements) is the
    author's to update, so it is left as it is. ``note`` goes into the checkpoint's meta as ``data`` and ``version``
    as ``version``; the bundled file's description of its backbone (``backbone``, ``backbone_steps``) is kept, since
    the weights it describes are the same. With
    ``alpha_val`` (a folder holding ``simdiff-eval --split val``'s ``results.json`` and probe_alpha.py's
    ``response.json``) the default alpha is chosen by the same rule as :func:`bundle` and its table printed; without
    it the retrain's own default alpha is kept."""
    import torch

    from simdiff.errors import CheckpointError
    from simdiff.model import load_checkpoint, save_checkpoint

    new, old = load_checkpoint(checkpoint), load_checkpoint(dest / "model.pt")
    old_variant = load_checkpoint(binary / "model.pt") if binary is not None else None  # checks the old SHA-256
    if new.kind != "full" or new.model.adapters is None:
        raise CheckpointError(f"{checkpoint}: expected a full checkpoint with adapters, got kind {new.kind!r}")
    if new.config.backbone != old.config.backbone:
        raise CheckpointError(f"{checkpoint}: backbone config differs from {dest / 'model.pt'}'s")
    theirs = old.model.backbone.state_dict()
    for key, value in new.model.backbone.state_dict().items():
        if not torch.equal(value, theirs[key]):
            raise CheckpointError(f"{checkpoint}: backbone tensor {key} differs from {dest / 'model.pt'}'s; "
                                  "only an adapter retrain on the frozen bundled backbone can be promoted")
    if not (np.array_equal(new.mean, old.mean) and np.array_equal(new.std, old.std)):
        raise CheckpointError(f"{checkpoint}: Mean/Std differ from {dest / 'model.pt'}'s")
    meta = {**new.meta, "provisional": False, "adapters_trained": True, "promoted_from": str(checkpoint)}
    for key in _BACKBONE_META:  # the same weights, checked above: their description still holds
        if key in old.meta:
            meta[key] = old.meta[key]
    if note:
        meta["data"] = note
    if version:
        meta["version"] = version
    model = new.model
    if alpha_val is not None:
        alpha, lines = choose_alpha(_json(alpha_val / "results.json"), _json(alpha_val / "response.json") or None)
        print("\n".join(lines))
        model = _with_default_alpha(new, alpha)
        meta["default_alpha_rule"] = "val Table 2 + response"
    path = save_checkpoint(dest / "model.pt", model, schedule=new.config.schedule, stats=(new.mean, new.std),
                           meta=meta, default_guidance=new.config.default_guidance)
    for ext in ("csv", "png"):
        if (checkpoint.parent / f"loss.{ext}").is_file():
            shutil.copyfile(checkpoint.parent / f"loss.{ext}", dest / f"loss.{ext}")
    if old_variant is not None:
        save_checkpoint(binary / "model.pt", old_variant.model, kind="adapters", schedule=old_variant.config.schedule,
                        stats=(old_variant.mean, old_variant.std), backbone_path=path, meta=old_variant.meta,
                        default_guidance=old_variant.config.default_guidance)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, help="the recipe's run folder")
    p.add_argument("--promote", type=Path, metavar="CKPT",
                   help="instead: bundle this adapter retrain of DEST/model.pt (same frozen backbone) in its place")
    p.add_argument("--binary", type=Path, metavar="DIR",
                   help="with --promote: the adapter-only variant to re-point at the new DEST/model.pt")
    p.add_argument("--note", help="with --promote: the checkpoint meta's 'data' line")
    p.add_argument("--version", help="with --promote: the checkpoint meta's 'version' (the model card's name for it)")
    p.add_argument("--alpha-val", type=Path, metavar="DIR",
                   help="with --promote: choose the default alpha from DIR/results.json and DIR/response.json")
    p.add_argument("--dest", type=Path, required=True, help="model folder to write (e.g. simdiff/assets/models/X)")
    p.add_argument("--binary-backbone", type=Path, default=None,
                   help="bundle RUN/binary_adapters instead, as an adapter-only file on this backbone checkpoint")
    args = p.parse_args(argv)
    if (args.run is None) == (args.promote is None):
        p.error("give one of --run and --promote")
    given = [f"--{n.replace('_', '-')}" for n in ("binary", "note", "alpha_val", "version")
             if getattr(args, n) is not None]
    if args.promote is None and given:
        p.error(f"{', '.join(given)}: only with --promote")
    from simdiff.errors import SimDiffError

    try:
        if args.promote is not None:
            print("bundled:", promote(args.promote, args.dest, args.binary, args.note, args.alpha_val, args.version))
        elif args.binary_backbone is not None:
            print("bundled:", bundle_binary(args.run, args.dest, args.binary_backbone))
        else:
            print("bundled:", bundle(args.run, args.dest))
    except SimDiffError as exc:  # a missing stage output or backbone: say which, no traceback
        print(f"bundle_model: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
