"""The request schema: defaults, every error at once with its JSON path, and what a hostile file cannot do."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from simdiff.pipeline import Request
from watcher import schema
from watcher.schema import ParseError, RequestError, parse_request

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "requests"


def errors_of(obj, job_id: str = "job1") -> list[dict]:
    with pytest.raises(RequestError) as info:
        parse_request(json.dumps(obj).encode(), job_id)
    return info.value.errors


def test_minimal_request_gets_every_documented_default():
    r = parse_request(b'{"prompt": "a person jumps forward"}', "jump")
    assert r == Request(prompt="a person jumps forward", name="jump", gravity=-9.81, wind=(0.0, 0.0), alpha=None,
                        frames=120, seed=0, num_samples=1, sampler="ddim50", guidance=None, verify=True,
                        export_simulated=False, formats=("usd", "bvh", "npz"), fps=None, up_axis="Y", units="m",
                        model=None, overwrite=False, schema_version=1)
    assert r.seconds == 6.0
    # guidance and alpha: null (or absent) is the model's own default, a number is taken as given
    assert parse_request(b'{"prompt": "walk", "guidance": null}', "a").guidance is None
    assert parse_request(b'{"prompt": "walk", "guidance": 1.5}', "a").guidance == 1.5
    with pytest.raises(AttributeError):
        r.prompt = "changed"  # frozen: built once at the boundary, then trusted


def test_seconds_and_frames_map_to_20fps_frames():
    assert parse_request(b'{"prompt": "walk", "seconds": 1.5}', "a").frames == 30
    assert parse_request(b'{"prompt": "walk", "frames": 37}', "a").frames == 37
    assert errors_of({"prompt": "walk", "seconds": 2, "frames": 40}) == [
        {"path": "$", "message": "give seconds or frames, not both"}]


def test_every_error_is_reported_at_once_with_its_json_path():
    errs = errors_of({"prompt": "", "gravity": 3, "wind": [1, "x"], "seconds": 60, "seed": -1,
                      "formats": ["usd", "fbx"], "sampler": "euler", "colour": "red"})
    paths = [e["path"] for e in errs]
    for expected in ("$", "$.gravity", "$.wind[1]", "$.seconds", "$.seed", "$.formats[1]", "$.sampler", "$.prompt"):
        assert expected in paths, (expected, errs)
    unknown = next(e for e in errs if e["path"] == "$")
    assert "colour" in unknown["message"] and "allowed fields" in unknown["message"]
    assert paths == sorted(paths)


@pytest.mark.parametrize("field", ["name", "model"])
@pytest.mark.parametrize("value", ["../../etc/passwd", "/abs/path", "a/b", "..", ".hidden", "a..b", "x" * 65, "",
                                   "nul\x00byte", "back\\slash", "~user", "shot\n", "shot\r\n"])
def test_path_like_names_and_models_are_refused_not_rewritten(field, value):
    errs = errors_of({"prompt": "walk", field: value})
    assert [e["path"] for e in errs] == [f"$.{field}"]
    assert "never a path" in errs[0]["message"] or "64" in errs[0]["message"]


def test_valid_names_pass_unchanged():
    r = parse_request(b'{"prompt": "walk", "name": "shot_010.v2-final", "model": "simdiff-tiny"}', "x")
    assert (r.name, r.model) == ("shot_010.v2-final", "simdiff-tiny")


def test_job_id_that_is_not_a_name_needs_an_explicit_name():
    errs = errors_of({"prompt": "walk"}, job_id="my shot 01")
    assert errs[0]["path"] == "$.name" and "rename the file" in errs[0]["message"]
    assert parse_request(b'{"prompt": "walk", "name": "shot01"}', "my shot 01").name == "shot01"


@pytest.mark.parametrize("obj, path", [
    ({"prompt": "walk", "num_samples": 10**6}, "$.num_samples"),
    ({"prompt": "walk", "frames": 10**9}, "$.frames"),
    ({"prompt": "walk", "seconds": 1e308}, "$.seconds"),
    ({"prompt": "walk", "prompt_extra": "x"}, "$"),
    ({"prompt": "x" * 501}, "$.prompt"),
    ({"prompt": "walk", "sampler": "ddim:" + ",".join(["5"] * 40)}, "$.sampler"),
    ({"prompt": "walk", "fps": 100000}, "$.fps"),
    ({"prompt": "walk", "fps": 23}, "$.fps"),
    ({"prompt": "walk", "gravity": 0}, "$.gravity"),
    ({"prompt": "walk", "verify": "yes"}, "$.verify"),
    ({"prompt": "walk", "seed": True}, "$.seed"),
    ({"prompt": "walk", "verify": False, "export_simulated": True}, "$.export_simulated"),
    ({"prompt": "walk", "schema_version": 2}, "$.schema_version"),
])
def test_absurd_values_are_refused(obj, path):
    assert path in [e["path"] for e in errors_of(obj)]


@pytest.mark.parametrize("obj, message", [
    ({"prompt": "   \n"}, "the prompt is blank: say what the person does"),
    ({"prompt": ""}, "the prompt is blank: say what the person does"),
    ({"prompt": "x" * 612}, "the prompt has 612 characters; at most 500 are accepted"),
    ({"prompt": "a person\x00jumps"}, "control character U+0000 at position 8"),
    ({"prompt": "walk", "gravity": float("nan")}, "nan is not a number"),  # a CLI flag; JSON refuses NaN
    ({"prompt": "walk", "seconds": 0.01}, "0.01 is less than the minimum of 0.1"),
])
def test_errors_a_producer_can_act_on(obj, message):
    errors = schema.validate(obj)
    assert any(message in e["message"] for e in errors), errors
    assert "\\S" not in str(errors)  # never the schema's regex


def test_tabs_and_line_breaks_are_text_not_control_characters():
    assert schema.validate({"prompt": "a person jumps,\tthen\r\nwaves"}) == []


@pytest.mark.parametrize("data, why", [
    (b"", "empty"),
    (b"   \n", "empty"),
    (b'{"prompt": ', "not valid JSON"),
    (b"\xff\xfe{}", "UTF-8"),
    (b'{"prompt": "a", "gravity": NaN}', "NaN"),
    (b'{"prompt": "a", "gravity": -Infinity}', "Infinity"),
    (b'{"prompt": "a", "prompt": "b"}', "duplicate key"),
    (b"[" * 30000 + b"]" * 30000, "nested too deeply"),
    (b'{"prompt": "a", "seed": ' + b"9" * 10000 + b"}", "not valid JSON"),
    (b'{"prompt": "' + b"x" * 70000 + b'"}', "more than 65536 bytes"),
])
def test_unparseable_and_hostile_bytes_are_parse_errors(data, why):
    with pytest.raises(ParseError) as info:
        parse_request(data, "job")
    assert why in str(info.value) and info.value.stage == "parse"


def test_non_object_json_is_a_schema_error():
    with pytest.raises(RequestError) as info:
        parse_request(b'["prompt"]', "job")
    assert not isinstance(info.value, ParseError)
    assert "JSON object" in info.value.errors[0]["message"]


def test_schema_file_is_a_valid_versioned_json_schema():
    s = schema.schema()
    import jsonschema

    jsonschema.validators.validator_for(s).check_schema(s)
    assert s["properties"]["schema_version"]["const"] == schema.SCHEMA_VERSION
    assert s["additionalProperties"] is False


def test_examples_are_valid_and_documented():
    files = sorted(EXAMPLES.glob("*.json"))
    assert len(files) >= 4
    for path in files:
        request = parse_request(path.read_bytes(), path.stem)
        assert request.name
        if request.model is not None:  # an example must run as it is: its model must be installed
            from simdiff.generation import available_models

            assert request.model in available_models(), f"{path.name} names a model that is not bundled"
    readme = (EXAMPLES / "README.md").read_text()
    for path in files:
        assert path.name in readme, f"{path.name} is not described in examples/requests/README.md"


def test_docs_list_every_field_with_its_default():
    doc = (Path(__file__).resolve().parents[2] / "docs" / "hot-folder.md").read_text()
    rows = {line.split("|")[1].strip().strip("`"): line for line in doc.splitlines() if line.startswith("| `")}
    for field, spec in schema.schema()["properties"].items():
        assert field in rows, f"docs/hot-folder.md does not document {field!r}"
        if "default" in spec and spec["default"] is not None and not isinstance(spec["default"], list):
            default = spec["default"]
            shown = str(default).lower() if isinstance(default, bool) else f"{default:g}" if isinstance(
                default, float) else str(default)
            assert shown in rows[field], (field, shown, rows[field])


def test_a_model_not_offered_is_refused_with_the_names_that_are():
    offered = {"simdiff-small": Path("a/model.pt"), "user-model": Path("b/model.pt")}
    ok = parse_request(b'{"prompt": "walk", "model": "user-model"}', "x", models=offered)
    assert ok.model == "user-model"
    assert parse_request(b'{"prompt": "walk"}', "x", models={}).model is None  # null = the bundled default
    with pytest.raises(RequestError) as info:
        parse_request(b'{"prompt": "walk", "model": "simdiff-tiny", "gravity": 3}', "x", models=offered)
    errors = info.value.errors
    assert [e["path"] for e in errors] == ["$.gravity", "$.model"]  # reported with the other errors, at once
    assert errors[1]["message"] == "unknown model 'simdiff-tiny'; available: simdiff-small, user-model"
    assert "$.model: unknown model 'simdiff-tiny'" in str(info.value)
    with pytest.raises(RequestError) as info:  # a path-like model stays a pattern error only (never looked up)
        parse_request(b'{"prompt": "walk", "model": "../x"}', "x", models=offered)
    [error] = info.value.errors
    assert error["path"] == "$.model" and "never a path" in error["message"]


def test_checking_the_model_stays_torch_free(tmp_path):
    """The daemon lists the models it offers without importing torch or the model code."""
    import subprocess
    import sys

    (tmp_path / "user-model").mkdir()
    (tmp_path / "user-model" / "model.pt").write_bytes(b"x")
    code = ("import sys, json\n"
            "from watcher.schema import RequestError, parse_request\n"
            "from simdiff.model_registry import offered_models\n"
            f"offered = offered_models({str(tmp_path)!r})\n"
            "assert parse_request(b'{\"prompt\": \"walk\", \"model\": \"user-model\"}', 'a', offered).model\n"
            "try:\n"
            "    parse_request(b'{\"prompt\": \"walk\", \"model\": \"nope\"}', 'b', offered)\n"
            "except RequestError as exc:\n"
            "    print(json.dumps(exc.errors))\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'torch' or m == 'simdiff.generation' "
            "or m.startswith('simdiff.model.') or m == 'simdiff.model')\n"
            "sys.exit(f'imported {bad}' if bad else 0)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    [error] = json.loads(proc.stdout)
    assert error["path"] == "$.model" and "user-model" in error["message"] and "simdiff-small" in error["message"]


def test_a_binary_setting_model_accepts_earth_requests_and_refuses_other_environments_at_the_door():
    """simdiff-small-binary knows one environment; a Moon or windy request for it is refused when accepted
    (read from its model.json, torch-free), with every other error at once."""
    from simdiff.model_registry import earth_only, offered_models

    offered = offered_models()
    assert earth_only(offered["simdiff-small-binary"]) and not earth_only(offered["simdiff-small"])
    ok = parse_request(b'{"prompt": "walk", "model": "simdiff-small-binary", "gravity": -9.81, "wind": [0, 0]}',
                       "x", models=offered)
    assert ok.model == "simdiff-small-binary" and ok.gravity == -9.81
    assert parse_request(b'{"prompt": "walk", "gravity": -1.62}', "x", models=offered).gravity == -1.62
    with pytest.raises(RequestError) as info:
        parse_request(b'{"prompt": "walk", "model": "simdiff-small-binary", "gravity": -1.62, "wind": [3, 0], '
                      b'"seed": -1}', "x", models=offered)
    errors = info.value.errors
    assert [e["path"] for e in errors] == ["$.gravity", "$.seed", "$.wind"]
    assert "binary-setting model" in errors[0]["message"] and "got -1.62" in errors[0]["message"]
    assert "'simdiff-small'" in errors[2]["message"]
