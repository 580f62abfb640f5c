"""simdiff.model.config's value checks, and the request schema's agreement with them."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from simdiff.errors import ConfigError
from simdiff.model.config import GUIDANCE_RANGE, check_guidance


def test_guidance_range_is_the_request_schemas():
    schema = json.loads((Path(__file__).parents[2] / "watcher" / "request_schema.json").read_text())
    guidance = schema["properties"]["guidance"]
    assert (guidance["minimum"], guidance["maximum"]) == GUIDANCE_RANGE


@pytest.mark.parametrize("bad", [-1.0, 20.5, float("nan"), float("inf"), True, "2.5"])
def test_check_guidance_refuses_what_no_sampler_should_take(bad):
    with pytest.raises(ConfigError, match="default_guidance: expected a number from 0 to 20"):
        check_guidance(bad, "default_guidance")


def test_check_guidance_accepts_the_range():
    assert [check_guidance(g) for g in (0, 1, 2.5, 20)] == [0.0, 1.0, 2.5, 20.0]
