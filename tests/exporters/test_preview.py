"""Previews: the GIF has every frame at the motion's rate, the contact sheet its grid, and both stay small."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from exporters import write_preview
from exporters.preview import render_frames
from simdiff.errors import ExportError


def test_gif_frames_timing_and_size(walk, tmp_path):
    path = write_preview(walk, tmp_path / "walk.gif", size=160)
    with Image.open(path) as gif:
        assert gif.size == (160, 160) and gif.n_frames == walk.num_frames
        assert gif.info["duration"] == 50
    assert path.stat().st_size < 200_000


def test_contact_sheet(walk, tmp_path):
    path = write_preview(walk, tmp_path / "walk.png", size=128, columns=3, rows=2)
    with Image.open(path) as sheet:
        assert sheet.size == (3 * 128, 2 * 128)


def test_the_figure_moves_and_the_caption_shows(walk):
    first, last = render_frames(walk, size=160, frames=[0, walk.num_frames - 1])
    a, b = np.asarray(first, dtype=int), np.asarray(last, dtype=int)
    assert np.abs(a - b).sum() > 1000  # the figure moved
    assert (a[:40, :120] < 100).any()  # dark caption pixels in the top-left corner


def test_bad_options(walk, tmp_path):
    with pytest.raises(ExportError, match="size"):
        write_preview(walk, tmp_path / "x.gif", size=10)
    with pytest.raises(ExportError, match="columns"):
        write_preview(walk, tmp_path / "x.png", columns=0)
    with pytest.raises(ExportError, match=".gif"):
        write_preview(walk, tmp_path / "x.jpg")
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        with pytest.raises(ExportError, match="imageio-ffmpeg"):
            write_preview(walk, tmp_path / "x.mp4")
    assert not list(tmp_path.iterdir())
