"""The request schema (``request_schema.json``, JSON Schema 2020-12, versioned) and the one boundary that turns
request bytes into a frozen ``simdiff.pipeline.Request``.

Validation reports every problem at once, each with its JSON path (``$.wind[1]``), so a producer fixes a file
in one round trip. Parsing is defensive: the bytes are capped, NaN/Infinity and duplicate keys are refused, and
absurd nesting or number literals fail as parse errors instead of exhausting the daemon.
"""
from __future__ import annotations

import functools
import json
import math
import re
from importlib import resources
from typing import Any, Mapping

import jsonschema

from simdiff.errors import ConfigError
from simdiff.model_registry import DEFAULT_MODEL, earth_only, unknown_model_message
from simdiff.pipeline import Request
from simdiff.skeleton import FPS

SCHEMA_VERSION = 1
#: A request is a few hundred bytes; anything near this is not a request.
MAX_REQUEST_BYTES = 64 * 1024
# \Z, not $: Python's $ also matches before a final newline, so the schema's own pattern lets "shot\n" through
# (ECMA validators do not); validate() re-checks names with this.
NAME_RE = re.compile(r"(?!\.)(?!.*\.\.)[A-Za-z0-9._-]{1,64}\Z")
#: Control characters other than tab, line feed and carriage return: a NUL cuts a USD string short.
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")


class RequestError(ConfigError):
    """A request file that cannot be run. ``errors`` lists ``{"path", "message"}`` for each problem found."""

    def __init__(self, message: str, errors: list[dict[str, str]] | None = None, stage: str = "schema"):
        self.errors = errors or [{"path": "$", "message": message}]
        self.stage = stage
        super().__init__(message)


class ParseError(RequestError):
    """The bytes are not (yet) a JSON object: the daemon waits ``--settle`` seconds before failing these."""

    def __init__(self, message: str):
        super().__init__(message, stage="parse")


@functools.cache
def schema() -> dict[str, Any]:
    """The request schema as a dict (the JSON file shipped inside the watcher package)."""
    text = resources.files("watcher").joinpath("request_schema.json").read_text(encoding="utf-8")
    return json.loads(text)


@functools.cache
def _validator() -> jsonschema.protocols.Validator:
    cls = jsonschema.validators.validator_for(schema())
    cls.check_schema(schema())
    return cls(schema())


def defaults() -> dict[str, Any]:
    """Every field's default, from the schema (what docs/hot-folder.md lists)."""
    return {k: v["default"] for k, v in schema()["properties"].items() if "default" in v}


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not a JSON number")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def parse_json(data: bytes) -> Any:
    """Strict JSON from request bytes, or ``ParseError`` saying why not."""
    if len(data) > MAX_REQUEST_BYTES:
        raise ParseError(f"request has more than {MAX_REQUEST_BYTES} bytes (a request is a few hundred); "
                         "is this the right file?")
    if not data.strip():
        raise ParseError("request file is empty")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ParseError(f"request is not UTF-8 text: {exc}") from None
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except RecursionError:
        raise ParseError("request JSON is nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, duplicate keys, NaN, over-long integer literals
        raise ParseError(f"request is not valid JSON: {exc}") from None


def _path(error: jsonschema.ValidationError) -> str:
    return error.json_path


def _name_message(value: Any, key: str) -> str:
    return (f"{value!r} is not a valid {key}: 1-64 letters, digits, '.', '_' or '-', no leading dot, no '..' "
            "(a name, never a path)")


def _message(error: jsonschema.ValidationError) -> str:
    if error.validator == "not" and not error.path:
        return "give seconds or frames, not both"
    if error.validator == "additionalProperties":
        allowed = ", ".join(sorted(schema()["properties"]))
        return f"{error.message}; allowed fields: {allowed}"
    if error.validator == "pattern" and error.path and error.path[-1] in ("name", "model"):
        return _name_message(error.instance, error.path[-1])
    if list(error.path) == ["prompt"] and error.validator in ("pattern", "minLength"):
        return "the prompt is blank: say what the person does"
    if list(error.path) == ["prompt"] and error.validator == "maxLength":
        return f"the prompt has {len(error.instance)} characters; at most {error.validator_value} are accepted"
    if error.validator == "pattern" and list(error.path) == ["sampler"]:
        return f"{error.instance!r} is not a sampler: expected ddim50, ddpm1000, ddim:<spec> or ddpm:<spec> (spec: step counts like 25 or 10,10,5)"
    return error.message


def validate(obj: Any, models: Mapping[str, Any] | None = None) -> list[dict[str, str]]:
    """Every schema error of a decoded request, sorted by JSON path (empty when valid).

    models: the models this consumer offers (name -> checkpoint, ``simdiff.model_registry.offered_models``); a
    request naming another is refused here, when it is accepted, not when its job runs. None: not checked.
    """
    if not isinstance(obj, dict):
        return [{"path": "$", "message": f"a request is a JSON object, got {type(obj).__name__}"}]
    errors = [{"path": _path(e), "message": _message(e)} for e in _validator().iter_errors(obj)]
    for key in ("name", "model"):
        value = obj.get(key)
        if isinstance(value, str) and not NAME_RE.match(value) and not any(e["path"] == f"$.{key}" for e in errors):
            errors.append({"path": f"$.{key}", "message": _name_message(value, key)})
    prompt = obj.get("prompt")
    if isinstance(prompt, str) and (bad := _CONTROL.search(prompt)):
        errors.append({"path": "$.prompt", "message": f"the prompt holds the control character "
                       f"U+{ord(bad.group()):04X} at position {bad.start()}; only printable text (tabs and line "
                       "breaks too) is accepted"})
    # NaN passes every range check (its comparisons are all false); JSON refuses it, a CLI flag or an API caller not
    wind = obj.get("wind") if isinstance(obj.get("wind"), (list, tuple)) else []
    numbers = [(f"$.{k}", obj.get(k)) for k in ("gravity", "alpha", "seconds", "guidance")]
    for path, value in numbers + [(f"$.wind[{i}]", w) for i, w in enumerate(wind)]:
        if isinstance(value, float) and math.isnan(value):
            errors.append({"path": path, "message": "nan is not a number"})
    if obj.get("export_simulated") and obj.get("verify") is False:
        errors.append({"path": "$.export_simulated", "message": "export_simulated needs verify: true"})
    model = obj.get("model")
    if models is not None and isinstance(model, str) and NAME_RE.match(model) and model not in models:
        errors.append({"path": "$.model", "message": unknown_model_message(model, models)})
    elif models is not None and isinstance(model, str) and model in models and earth_only(models[model]):
        errors += [e for e in _earth_only_errors(obj, model) if all(e["path"] != f["path"] for f in errors)]
    return sorted(errors, key=lambda e: e["path"])


def _earth_only_errors(obj: dict[str, Any], model: str) -> list[dict[str, str]]:
    """A binary-setting model makes Earth motion only: a request asking it for other gravity or wind is refused
    when accepted (it would otherwise come back as an Earth motion, or fail when its job runs)."""
    d, errors = defaults(), []
    for key in ("gravity", "wind"):
        if key in obj and obj[key] != d[key]:
            errors.append({"path": f"$.{key}", "message": f"model {model!r} is a binary-setting model (trained on "
                           f"motions tracked under Earth gravity in still air): it only makes {key} {d[key]}, got "
                           f"{obj[key]!r}; use a continuous model such as {DEFAULT_MODEL!r} for other environments"})
    return errors


def build_request(obj: dict[str, Any], job_id: str, models: Mapping[str, Any] | None = None) -> Request:
    """A validated request dict -> ``Request`` with defaults filled; ``name`` defaults to the job id.
    ``models``: as in :func:`validate`."""
    errors = validate(obj, models)
    if isinstance(obj, dict) and "name" not in obj and not NAME_RE.match(job_id):
        errors.append({"path": "$.name", "message": f"no name given and the job id {job_id!r} is not a valid name "
                       "(1-64 of A-Z a-z 0-9 . _ -, no leading dot, no '..'); add a name or rename the file"})
    if errors:
        summary = "; ".join(f"{e['path']}: {e['message']}" for e in errors)
        raise RequestError(f"request {job_id!r} has {len(errors)} error(s): {summary}", errors)
    d = {**defaults(), "name": job_id, **obj}
    frames = int(d["frames"]) if "frames" in obj else int(round(float(d["seconds"]) * FPS))
    return Request(
        prompt=d["prompt"], name=d["name"], gravity=float(d["gravity"]), wind=(float(d["wind"][0]), float(d["wind"][1])),
        alpha=None if d["alpha"] is None else float(d["alpha"]), frames=max(2, frames), seed=int(d["seed"]),
        num_samples=int(d["num_samples"]), sampler=d["sampler"],
        guidance=None if d["guidance"] is None else float(d["guidance"]), verify=d["verify"],
        export_simulated=d["export_simulated"], formats=tuple(d["formats"]), fps=d["fps"], up_axis=d["up_axis"],
        units=d["units"], model=d["model"], overwrite=d["overwrite"], schema_version=d["schema_version"],
    )


def parse_request(data: bytes, job_id: str, models: Mapping[str, Any] | None = None) -> Request:
    """Request bytes -> ``Request``; ``ParseError`` when not JSON, ``RequestError`` listing every schema error
    (with ``models``, a model name that is not among them too)."""
    return build_request(parse_json(data), job_id, models)
