"""Previews that sit beside every job: an animated stick figure (.gif, or .mp4 where imageio-ffmpeg is
installed) and a PNG contact sheet, drawn directly with Pillow (no matplotlib).

Each frame shows a ground grid (0.5 m squares), the root's trace on the ground, the skeleton (left side blue,
right side red) and, in the top-left corner, the prompt and the physics parameters. The camera is orthographic,
looking at the whole clip from the front-right and a little above, fixed for the clip so motion reads as motion.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from exporters.atomic import atomic_path, check_output_path
from exporters.motion_input import check_motion
from simdiff import Motion
from simdiff.errors import ExportError
from simdiff.skeleton import PARENTS

SUFFIXES = (".gif", ".mp4", ".png")
GRID_STEP_M = 0.5
_LEFT, _RIGHT = {1, 4, 7, 10, 13, 16, 18, 20}, {2, 5, 8, 11, 14, 17, 19, 21}
_COLOURS = {"left": (40, 90, 200), "right": (200, 50, 50), "centre": (40, 40, 40), "grid": (215, 215, 215),
            "trace": (120, 170, 120), "text": (20, 20, 20), "background": (250, 250, 250)}


class _Camera:
    """Orthographic view of the clip's bounding box from azimuth 30 deg, elevation 20 deg, Y up."""

    def __init__(self, joints: np.ndarray, size: int, margin: float = 0.08):
        az, el = np.radians(30.0), np.radians(20.0)
        self.right = np.array([np.cos(az), 0.0, -np.sin(az)])
        forward = np.array([np.sin(az) * np.cos(el), -np.sin(el), np.cos(az) * np.cos(el)])
        self.up = np.cross(forward, self.right)
        pts = np.concatenate([joints.reshape(-1, 3), joints[:, 0] * [1, 0, 1]])
        u, v = pts @ self.right, pts @ self.up
        self.centre = np.array([(u.min() + u.max()) / 2, (v.min() + v.max()) / 2])
        self.scale = size * (1 - 2 * margin) / max(u.max() - u.min(), v.max() - v.min(), 1.0)
        self.size = size

    def __call__(self, points: np.ndarray) -> np.ndarray:
        uv = np.stack([points @ self.right, points @ self.up], axis=-1) - self.centre
        return np.stack([self.size / 2 + uv[..., 0] * self.scale, self.size / 2 - uv[..., 1] * self.scale], axis=-1)


def _caption(motion: Motion) -> list[str]:
    lines = textwrap.wrap(motion.text, 40)[:2] if motion.text else []
    physics = []
    if motion.gravity is not None:
        physics.append(f"g {motion.gravity:+.2f}")
    if motion.wind is not None:
        physics.append(f"wind ({motion.wind[0]:+.1f}, {motion.wind[1]:+.1f})")
    if motion.alpha is not None:
        physics.append(f"alpha {motion.alpha:.2f}")
    return lines + ([", ".join(physics)] if physics else [])


def _grid_lines(joints: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    lo = np.floor((joints[..., [0, 2]].min(axis=(0, 1)) - 0.5) / GRID_STEP_M) * GRID_STEP_M
    hi = np.ceil((joints[..., [0, 2]].max(axis=(0, 1)) + 0.5) / GRID_STEP_M) * GRID_STEP_M
    lines = []
    for x in np.arange(lo[0], hi[0] + 1e-9, GRID_STEP_M):
        lines.append((np.array([x, 0, lo[1]]), np.array([x, 0, hi[1]])))
    for z in np.arange(lo[1], hi[1] + 1e-9, GRID_STEP_M):
        lines.append((np.array([lo[0], 0, z]), np.array([hi[0], 0, z])))
    return lines


def render_frames(motion: Motion, *, size: int = 320, frames: list[int] | None = None) -> list[Image.Image]:
    """RGB images of ``frames`` (default: all) of ``motion``."""
    joints = np.asarray(motion.joints, dtype=np.float64)
    camera = _Camera(joints, size)
    font = ImageFont.load_default()
    grid = [camera(np.stack(line)) for line in _grid_lines(joints)]
    trace = camera(joints[:, 0] * [1, 0, 1])
    caption = _caption(motion)
    images = []
    for t in range(len(joints)) if frames is None else frames:
        image = Image.new("RGB", (size, size), _COLOURS["background"])
        draw = ImageDraw.Draw(image)
        for line in grid:
            draw.line([tuple(p) for p in line], fill=_COLOURS["grid"], width=1)
        draw.line([tuple(p) for p in trace], fill=_COLOURS["trace"], width=2)
        px = camera(joints[t])
        width = max(2, size // 100)
        for j in range(1, len(PARENTS)):
            side = "left" if j in _LEFT else "right" if j in _RIGHT else "centre"
            draw.line([tuple(px[PARENTS[j]]), tuple(px[j])], fill=_COLOURS[side], width=width)
        for x, y in px:
            draw.ellipse([x - width, y - width, x + width, y + width], fill=_COLOURS["centre"])
        for i, line in enumerate(caption + [f"frame {t + 1}/{len(joints)}  {t / motion.fps:.2f} s"]):
            draw.text((6, 4 + 12 * i), line, fill=_COLOURS["text"], font=font)
        images.append(image)
    return images


def write(motion: Motion, path: str | Path, *, size: int = 320, columns: int = 4, rows: int = 2) -> Path:
    """Write a preview; the suffix picks the kind: .gif / .mp4 (animation at the motion's fps) or .png (sheet).

    Args:
        size: width and height of one frame in pixels (64 to 1024).
        columns, rows: the contact sheet's grid (.png only); frames are spread evenly over the clip.
    """
    motion = check_motion(motion)
    if isinstance(size, bool) or not isinstance(size, int) or not 64 <= size <= 1024:
        raise ExportError(f"size: expected an integer from 64 to 1024 pixels, got {size!r}")
    for name, value in (("columns", columns), ("rows", rows)):
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 16:
            raise ExportError(f"{name}: expected an integer from 1 to 16, got {value!r}")
    path = check_output_path(path, SUFFIXES)
    suffix = path.suffix.lower()
    if suffix == ".mp4":
        try:
            import imageio.v3 as iio
            import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary imageio needs for .mp4)
        except ImportError as exc:
            raise ExportError("path: .mp4 previews need the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                              ".gif works without it") from exc
    if suffix == ".png":
        count = min(columns * rows, motion.num_frames)
        picks = np.linspace(0, motion.num_frames - 1, count).round().astype(int).tolist()
        sheet = Image.new("RGB", (columns * size, rows * size), _COLOURS["background"])
        for i, image in enumerate(render_frames(motion, size=size, frames=picks)):
            sheet.paste(image, ((i % columns) * size, (i // columns) * size))
        with atomic_path(path) as tmp:
            sheet.save(tmp, format="PNG", optimize=True)
        return path
    images = render_frames(motion, size=size)
    with atomic_path(path) as tmp:
        if suffix == ".gif":
            # One palette for the clip (the colours never change): faster than quantising every frame afresh.
            palette = images[0].quantize(colors=32, method=Image.Quantize.MEDIANCUT)
            indexed = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
            indexed[0].save(tmp, format="GIF", save_all=True, append_images=indexed[1:],
                            duration=round(1000.0 / motion.fps), loop=0, optimize=True)
        else:
            iio.imwrite(tmp, np.stack([np.asarray(im) for im in images]), fps=motion.fps, codec="libx264")
    return path
