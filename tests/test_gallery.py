"""examples/make_gallery.py on a tiny configuration: the page, its images and its numbers agree.

The numbers are checked against an independent regeneration through the public API (same seed, same sampler),
so a page that drifted from the motions it shows, or a non-deterministic script, fails here.
"""
from __future__ import annotations

import datetime
import re
import sys
from pathlib import Path

import pytest
from PIL import Image

import simdiff
from simdiff.evaluation.environment_response import flight_time, horizontal_drift, pelvis_apex, wind_drift
from simdiff.generation import load_model
from tests.conftest import load_example

PROMPT = "a person jumps forward."
SECONDS, SAMPLER = 1.0, "ddim:5"  # 20 frames, 5 denoising steps: seconds for the whole test


@pytest.fixture(scope="module")
def gallery():
    yield load_example("examples/make_gallery.py")
    sys.modules.pop("make_gallery", None)


def _fmt(value: float) -> str:
    return f"{round(value, 2) or 0.0:+.2f}"


def test_help_shows_an_example(gallery, capsys):
    with pytest.raises(SystemExit) as exit_info:
        gallery.main(["--help"])
    assert exit_info.value.code == 0
    assert "python examples/make_gallery.py --model" in capsys.readouterr().out


def test_page_lists_its_images_and_the_numbers_of_its_motions(gallery, tmp_path):
    out = tmp_path / "gallery"
    argv = ["--prompts", PROMPT, "--settings", "wind", "earth", "--seconds", str(SECONDS), "--sampler", SAMPLER,
            "--strong-prompt", PROMPT, "--out", str(out)]
    assert gallery.main(argv) == 0
    page = (out / "README.md").read_text(encoding="utf-8")
    loaded = load_model(None)
    alphas = [loaded.default_alpha] + ([1.0] if loaded.default_alpha != 1.0 else [])  # no alpha-1 row at default 1

    # every image on the page exists and decodes; every image written is on the page
    refs = re.findall(r"\]\(([^)\s]+\.(?:gif|png))\)", page)
    written = sorted(p.name for p in out.iterdir() if p.suffix in (".gif", ".png"))
    assert sorted(refs) == written and len(written) == 2 * 2 * len(alphas)  # (GIF + strip) x 2 settings x rows
    for name in refs:
        with Image.open(out / name) as image:
            image.load()
            if name.endswith(".gif"):
                assert image.n_frames == round(SECONDS * 20)
            else:
                assert image.size == (gallery.STRIP_FRAMES * gallery.STRIP_SIZE, gallery.STRIP_SIZE)

    # the provenance a reader needs: the exact command, the model, its default alpha, the date
    assert "python examples/make_gallery.py --prompts 'a person jumps forward.' --settings wind earth" in page
    assert f"`{loaded.name}`" in page and f"default alpha **{loaded.default_alpha:g}**" in page
    assert datetime.date.today().isoformat() in page
    docs = re.findall(r"\]\(([^)\s]+\.md)\)", page)  # evaluation report, model card, conventions
    assert {Path(d).name for d in docs} == {"README.md", "MODEL_CARD.md", "CONVENTIONS.md"}
    assert all((out / d).resolve().is_file() for d in docs)  # relative to --out, wherever it is

    # each row's numbers equal the public helpers' on an independent regeneration (columns in Earth, wind order)
    rows = [line for line in page.splitlines() if line.startswith(f"| {PROMPT}<br>alpha ")]
    assert len(rows) == len(alphas)
    for row, alpha in zip(rows, alphas):
        assert f"alpha {alpha:g}" in row
        earth, windy = (simdiff.generate(PROMPT, gravity=-9.81, wind=w, alpha=alpha, seconds=SECONDS, seed=0,
                                         sampler=SAMPLER)[0].joints for w in ((0.0, 0.0), (10.0, 0.0)))
        cells = row.split(" | ")[1:]
        assert len(cells) == 2 and "Earth" in cells[0] and "Strong wind" in cells[1]
        for cell, joints in zip(cells, (earth, windy)):
            dx, dz = horizontal_drift(joints)
            assert (f"apex {pelvis_apex(joints):.2f} m · flight {flight_time(joints):.2f} s · "
                    f"drift x {_fmt(dx)} z {_fmt(dz)} m") in cell
        assert f"apex vs Earth {_fmt(pelvis_apex(windy) - pelvis_apex(earth))} m" in cells[1]
        assert f"wind added {_fmt(wind_drift(windy, earth, (10.0, 0.0)))} m" in cells[1]
        assert "wind added" not in cells[0]


def test_bad_arguments_are_named_without_a_traceback(gallery, tmp_path, capsys):
    assert gallery.main(["--seconds", "-1", "--out", str(tmp_path / "g")]) == 2
    assert "seconds" in capsys.readouterr().err
    assert gallery.main(["--model", "no-such-model", "--out", str(tmp_path / "g")]) == 2
    assert "no-such-model" in capsys.readouterr().err
