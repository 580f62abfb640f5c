"""The two command lines: help texts with examples, and usage errors that say what was wrong."""
from __future__ import annotations

import pytest

from simdiff.cli import export as export_cli
from watcher import cli


def test_watch_help_shows_layout_and_examples(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--help"])
    text = capsys.readouterr().out
    assert info.value.code == 0
    for needle in ("--dir", "--poll", "--workers", "--settle", "--stale", "--models", "examples:", "incoming/",
                   "failed/", "docs/hot-folder.md"):
        assert needle in text


@pytest.mark.parametrize("argv, message", [
    (["--workers", "0"], "--workers must be at least 1"),
    (["--models", "/nonexistent/models"], "is not a folder"),
])
def test_watch_usage_errors(tmp_path, capsys, argv, message):
    assert cli.main(["--dir", str(tmp_path), *argv]) == 2
    assert message in capsys.readouterr().err


def test_export_help_shows_examples(capsys):
    with pytest.raises(SystemExit):
        export_cli.main(["--help"])
    text = capsys.readouterr().out
    for needle in ("--prompt", "--gravity", "--wind", "--formats", "--verify", "--no-verify", "--out", "examples:",
                   ".jsonl"):
        assert needle in text


def test_export_rejects_a_bad_wind_flag(capsys):
    with pytest.raises(SystemExit) as info:
        export_cli.main(["--prompt", "walk", "--wind", "3"])
    assert info.value.code == 2 and "WX,WY" in capsys.readouterr().err


def test_export_refuses_an_unknown_model_before_running(tmp_path, capsys):
    models = tmp_path / "models"
    (models / "user-model").mkdir(parents=True)
    (models / "user-model" / "model.pt").write_bytes(b"not loaded: the request fails before the job runs")
    out = tmp_path / "out"
    assert export_cli.main(["--prompt", "walk", "--model", "nope", "--models", str(models), "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "$.model: unknown model 'nope'; available: " in text and "user-model" in text
    assert not any(out.iterdir())  # nothing started, not even a partial folder
