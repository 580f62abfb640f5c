"""simdiff.seeds: one seed rule for the library calls, the CLIs and the hot folder's request schema."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from simdiff.errors import ConfigError
from simdiff.seeds import MAX_SEED, check_seed
from tests.conftest import shared_path


def test_the_request_schema_allows_the_same_seeds():
    schema = json.loads((Path(__file__).parents[1] / "watcher" / "request_schema.json").read_text())
    seed = schema["properties"]["seed"]
    assert (seed["minimum"], seed["maximum"]) == (0, MAX_SEED)


@pytest.mark.parametrize("bad", [-1, MAX_SEED + 1, 2 ** 70, 1.0, True, "3", None])
def test_check_seed_refuses_what_a_generator_or_the_npz_cannot_hold(bad):
    with pytest.raises(ConfigError, match="seed: expected an integer from 0 to 4294967295"):
        check_seed(bad)


def test_check_seed_accepts_the_range():
    assert check_seed(0) == 0 and check_seed(np.int64(MAX_SEED)) == MAX_SEED
    assert np.random.default_rng(MAX_SEED) is not None


def test_generate_and_project_refuse_a_seed_before_any_work():
    from simdiff.generation import generate
    from simdiff.physics import project

    with pytest.raises(ConfigError, match="seed"):
        generate("a person walks forward", seed=2 ** 40, model="no-such-model")  # refused before the model loads
    joints = np.load(shared_path("mocap", "joints22", "deepmimic_jump_joints22.npy"))
    with pytest.raises(ConfigError, match="seed"):
        project(joints, seed=-1)
