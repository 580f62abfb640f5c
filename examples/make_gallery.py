"""Make docs/gallery: previews of a few prompts under Earth, Moon and strong-wind settings, with measured numbers.

Every row is one prompt and one seed, so its cells start from the same noise and differ only by the environment
(``simdiff.generate`` draws no randomness for gravity or wind). Each cell is an animated GIF and a filmstrip PNG
(``exporters.write_preview``) captioned with ``simdiff.evaluation.environment_response`` numbers: pelvis apex,
flight time, pelvis drift, plus the change against the row's Earth cell. Re-run it after retraining the model:

    python examples/make_gallery.py                                # the bundled default model -> docs/gallery
    python examples/make_gallery.py --model runs/new/model.pt --out /tmp/gallery --seed 3
    python examples/make_gallery.py --prompts "a person jumps forward." --settings earth moon --seconds 2

Only the public API is used: simdiff.generate, simdiff.generation.load_model / available_models, the exporters'
preview writer and the evaluation helpers. Output is deterministic for a given model, seed and machine.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import hashlib
import json
import logging
import os
import re
import shlex
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

import simdiff
from exporters import write_preview
from simdiff.evaluation.environment_response import flight_time, horizontal_drift, pelvis_apex, wind_drift
from simdiff.generation import available_models, load_model
from simdiff.errors import InvalidMotionError, SimDiffError
from simdiff.model_registry import DEFAULT_MODEL
from simdiff.physics.projection import check_motion

log = logging.getLogger("make_gallery")

REPO = Path(__file__).resolve().parents[1]
EVAL_REPORT = REPO / "docs" / "eval" / "quick" / "README.md"


@dataclasses.dataclass(frozen=True)
class Setting:
    key: str
    label: str
    gravity: float
    wind: tuple[float, float]


#: The environments, in column order. Wind (w_x, w_y) in N: w_x pushes along +X, the body's left at frame 0.
SETTINGS = {
    "earth": Setting("earth", "Earth", -9.81, (0.0, 0.0)),
    "moon": Setting("moon", "Moon", -1.62, (0.0, 0.0)),
    "wind": Setting("wind", "Strong wind", -9.81, (10.0, 0.0)),
}
#: In-domain prompts (the built-in library's caption style: lower case, full stop).
DEFAULT_PROMPTS = ("a person jumps forward.", "a person jumps in place twice.", "a person walks forward.",
                   "a person performs a broad jump.")
#: The extra row at the training scale (alpha 1), where the response is strongest.
STRONG_PROMPT = "a person jumps in place twice."
STRONG_ALPHA = 1.0
GIF_SIZE, STRIP_SIZE, STRIP_FRAMES = 200, 200, 8  # 200 px: the corner caption still fits


@dataclasses.dataclass(frozen=True)
class Cell:
    """One generated motion, its preview files (names inside the output folder) and its measured numbers."""

    prompt: str
    setting: Setting
    alpha: float
    gif: str
    strip: str
    apex: float
    flight: float
    drift: tuple[float, float]
    apex_vs_earth: float | None = None  # apex minus the row's Earth apex (m)
    wind_added: float | None = None  # wind_drift against the row's Earth cell, along the wind (m)
    refused: str | None = None  # why the simulator's input check refuses the motion (not a rigid skeleton...)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["setting"] = self.setting.key
        return d


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="make_gallery.py", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  python examples/make_gallery.py --model simdiff-small --out docs/gallery --seed 0")
    parser.add_argument("--model", default=DEFAULT_MODEL,
                        help=f"bundled model name or checkpoint path (default: {DEFAULT_MODEL})")
    parser.add_argument("--out", type=Path, default=Path("docs/gallery"), help="output folder (default: docs/gallery)")
    parser.add_argument("--seed", type=int, default=0, help="one seed for every cell (default: 0)")
    parser.add_argument("--seconds", type=float, default=4.0, help="clip length (default: 4.0)")
    parser.add_argument("--prompts", nargs="+", default=list(DEFAULT_PROMPTS), metavar="PROMPT",
                        help="one row per prompt (default: four jump/walk prompts)")
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS),
                        help="columns (default: earth moon wind)")
    parser.add_argument("--strong-prompt", default=STRONG_PROMPT,
                        help=f"prompt of the extra alpha-{STRONG_ALPHA:g} row; '' for none (default: %(default)r)")
    parser.add_argument("--sampler", default="ddim50", help="sampler name (default: ddim50, the paper's)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    args = parser.parse_args(argv)
    if args.seed < 0:
        parser.error(f"--seed: expected an integer >= 0, got {args.seed}")
    if len(set(args.prompts)) != len(args.prompts):
        parser.error(f"--prompts: each prompt once, got {args.prompts}")
    args.settings = [k for k in SETTINGS if k in args.settings]  # column order fixed, duplicates dropped
    return args


def slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:60] or "prompt"


def make_row(prompt: str, settings: Sequence[Setting], alpha: float, args: argparse.Namespace, loaded,
             tag: str = "") -> list[Cell]:
    """Generate ``prompt`` under each setting from the same seed, write the previews, measure each motion."""
    motions = {}
    for s in settings:
        [motion] = simdiff.generate(prompt, gravity=s.gravity, wind=s.wind, alpha=alpha, seconds=args.seconds,
                                    seed=args.seed, sampler=args.sampler, model=loaded)  # the model's guidance
        motions[s.key] = motion
    earth = motions.get("earth")
    cells = []
    for s in settings:
        motion, stem = motions[s.key], f"{slug(prompt)}{tag}_{s.key}"
        write_preview(motion, args.out / f"{stem}.gif", size=GIF_SIZE)
        write_preview(motion, args.out / f"{stem}.png", size=STRIP_SIZE, columns=STRIP_FRAMES, rows=1)
        apex = pelvis_apex(motion.joints)
        vs_earth = wind_added = None
        if earth is not None and s.key != "earth":
            vs_earth = apex - pelvis_apex(earth.joints)
            if any(s.wind):
                wind_added = wind_drift(motion.joints, earth.joints, s.wind)
        cells.append(Cell(prompt, s, float(motion.alpha), f"{stem}.gif", f"{stem}.png", apex,
                          flight_time(motion.joints, fps=motion.fps),
                          tuple(float(v) for v in horizontal_drift(motion.joints)), vs_earth, wind_added,
                          _refusal(motion)))
    return cells


def _refusal(motion) -> str | None:
    """The simulator's reason to refuse the motion as input (broken skeleton, teleporting root), or None."""
    try:
        check_motion(motion.joints, motion.fps)
    except InvalidMotionError as exc:
        return str(exc)
    return None


def _signed(value: float) -> str:
    return f"{round(value, 2) or 0.0:+.2f}"  # `or 0.0` turns a rounded -0.0 into +0.00


def caption(cell: Cell) -> str:
    """The cell's numbers in one line (the test reads them back with the same format)."""
    parts = [f"apex {cell.apex:.2f} m", f"flight {cell.flight:.2f} s",
             f"drift x {_signed(cell.drift[0])} z {_signed(cell.drift[1])} m"]
    if cell.apex_vs_earth is not None:
        parts.append(f"apex vs Earth {_signed(cell.apex_vs_earth)} m")
    if cell.wind_added is not None:
        parts.append(f"wind added {_signed(cell.wind_added)} m")
    text = " · ".join(parts)
    return text + ("<br>**refused by the simulator's input check** (reason below)" if cell.refused else "")


def _link(target: Path, out: Path) -> str:
    return Path(os.path.relpath(target.resolve(), out.resolve())).as_posix()


def _model_card(model: str) -> Path | None:
    models = available_models()
    folder = models[model].parent if model in models else Path(model)
    folder = folder if folder.is_dir() else folder.parent
    card = folder / "MODEL_CARD.md"
    return card if card.is_file() else None


def _checkpoint_file(model: str) -> Path:
    models = available_models()
    path = models[model] if model in models else Path(model)
    return path / "model.pt" if path.is_dir() else path


def _summary(rows: list[list[Cell]]) -> list[str]:
    """Counts over the default-alpha rows: how often the environment moved the motion the expected way."""
    lines = []
    moon = [c.apex_vs_earth for row in rows for c in row if c.setting.key == "moon" and c.apex_vs_earth is not None]
    wind = [c.wind_added for row in rows for c in row if c.wind_added is not None]
    if moon:
        lines.append(f"- Moon vs Earth: the pelvis apex is higher in {sum(d > 0 for d in moon)} of {len(moon)} "
                     f"prompts (mean {np.mean(moon):+.2f} m).")
    if wind:
        lines.append(f"- Strong wind vs Earth: the wind added drift along +X in {sum(d > 0 for d in wind)} of "
                     f"{len(wind)} prompts (mean {np.mean(wind):+.2f} m).")
    return lines


def render_page(rows: list[list[Cell]], strong: list[Cell], args: argparse.Namespace, loaded, command: str,
                date: str) -> str:
    settings = [SETTINGS[k] for k in args.settings]
    card = _model_card(args.model)
    ckpt = _checkpoint_file(args.model)
    digest = hashlib.sha256(ckpt.read_bytes()).hexdigest()[:12] if ckpt.is_file() else "unknown"
    env = "; ".join(f"**{s.label}**: g {s.gravity:g} m/s², wind ({s.wind[0]:g}, {s.wind[1]:g}) N" for s in settings)
    card_link = f"[model card]({_link(card, args.out)})" if card else "model card (none found beside the checkpoint)"
    lines = [
        "# Gallery: the same prompts under Earth, Moon and strong wind",
        "",
        f"Previews from `{loaded.name}` (checkpoint sha256 `{digest}`), the model's default alpha "
        f"**{loaded.default_alpha:g}**, made on {date} by",
        "",
        "```bash",
        command,
        "```",
        "",
        f"**What this shows, honestly.** `{loaded.name}` is a small model trained on a CPU on the built-in "
        "motion library, its adapters on a small set of simulated rollouts. The numbers under each preview say "
        "how much the environment changed the motion at the default alpha (a real jump on the Moon would gain "
        "metres); the alpha-1 row, where there is one, shows the strong-response end, where the model card "
        f"reports broken skeletons in some samples. These are single samples (seed {args.seed}), not a "
        f"measurement: the numbers over several seeds are in the [evaluation report]({_link(EVAL_REPORT, args.out)}) "
        f"and the {card_link}.",
        "",
        f"Settings: {env}. Wind w_x pushes along +X, the body's left at frame 0 "
        f"([conventions]({_link(REPO / 'docs' / 'CONVENTIONS.md', args.out)})), which "
        "runs to the right of the picture. Each row is one prompt and one seed, so its cells start from the same "
        f"noise and differ only by the environment. {args.seconds:g} s clips, sampler `{args.sampler}`, "
        f"guidance {loaded.default_guidance:g} (the model's default).",
        "",
        "How to read a cell: the GIF plays the clip (left side blue, right side red, the pelvis's ground trace "
        "green, a 0.5 m grid); *filmstrip* links a PNG of 8 evenly spaced frames. **Each preview frames its own "
        "clip**, so compare heights and distances against the grid and the numbers, not the figure's size. "
        "Numbers (`simdiff.evaluation.environment_response`): *apex* = highest pelvis above the clip's lowest "
        "joint; *flight* = longest span with every foot joint 12 cm above that floor; *drift* = pelvis "
        "displacement from first to last frame (x = +X, z = +Z, forward at frame 0); *apex vs Earth* and "
        "*wind added* (drift along the wind minus the Earth cell's, `wind_drift`) compare with the row's Earth "
        "cell.",
        "",
        *_summary(rows),
        "",
        "| prompt | " + " | ".join(s.label for s in settings) + " |",
        "|---|" + "---|" * len(settings),
    ]
    for row in rows + ([strong] if strong else []):
        label = f"{row[0].prompt}<br>alpha {row[0].alpha:g}".replace("|", "\\|")
        if row is strong:
            label += " (the adapters' training scale: strongest response, skeletons may break)"
        cells = [f"![{c.prompt} {c.setting.label}]({c.gif})<br>{caption(c)}<br>[filmstrip]({c.strip})" for c in row]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    refused = [c for row in rows + [strong] for c in row if c.refused]
    lines += ["", f"Simulator input check (`simdiff.physics.projection.check_motion`: plausible, rigid bones and no "
              f"teleporting root, as the physics projection requires): {len(refused)} of "
              f"{sum(len(r) for r in rows + [strong])} motions refused."]
    lines += [f"- {c.prompt} alpha {c.alpha:g}, {c.setting.label}: {c.refused}" for c in refused]
    lines += ["", "Every number above, unrounded, is in [gallery.json](gallery.json).", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        return _make(args, argv)
    except SimDiffError as exc:  # bad model, length or prompt: say which, no traceback
        print(f"make_gallery.py: error: {exc}", file=sys.stderr)
        return 2


def _make(args: argparse.Namespace, argv: list[str]) -> int:
    import torch  # simdiff.generate loads it anyway; one thread keeps the output deterministic on a shared box

    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    loaded = load_model(args.model)
    settings = [SETTINGS[k] for k in args.settings]
    rows = []
    for prompt in args.prompts:
        log.info("gallery: %s", prompt)
        rows.append(make_row(prompt, settings, loaded.default_alpha, args, loaded))
    strong = []
    if args.strong_prompt and not (loaded.has_adapters and loaded.default_alpha != STRONG_ALPHA):
        log.info("gallery: no alpha-%g row (%s)", STRONG_ALPHA, "its default already" if loaded.has_adapters
                 else "a backbone-only model")
    elif args.strong_prompt:
        log.info("gallery: %s at alpha %g", args.strong_prompt, STRONG_ALPHA)
        strong = make_row(args.strong_prompt, settings, STRONG_ALPHA, args, loaded, tag=f"_alpha{STRONG_ALPHA:g}")
    command = shlex.join(["python", "examples/make_gallery.py", *argv])
    date = datetime.date.today().isoformat()
    (args.out / "README.md").write_text(render_page(rows, strong, args, loaded, command, date), encoding="utf-8")
    record = {"model": loaded.name, "default_alpha": loaded.default_alpha, "seed": args.seed,
              "seconds": args.seconds, "sampler": args.sampler, "command": command, "date": date,
              "cells": [c.to_dict() for row in rows + [strong] for c in row]}
    (args.out / "gallery.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    referenced = {name for row in rows + [strong] for c in row for name in (c.gif, c.strip)}
    stale = sorted(p.name for p in args.out.glob("*") if p.suffix in (".gif", ".png") and p.name not in referenced)
    if stale:
        log.warning("gallery: %s not on the page (left from an earlier run?): %s", args.out, ", ".join(stale))
    log.info("gallery: wrote %s (%d cells)", args.out / "README.md", len(referenced) // 2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
