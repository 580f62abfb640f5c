"""The bundled binary-setting model: an adapter-only file on the bundled backbone, Earth motion only."""
import json

import numpy as np
import pytest

from simdiff.errors import InvalidEnvironmentError
from simdiff.generation import generate, load_model
from simdiff.model_registry import MODELS_DIR

NAME = "simdiff-small-binary"


def test_binary_model_loads_on_the_bundled_backbone_and_makes_earth_motion():
    side = json.loads((MODELS_DIR / NAME / "model.json").read_text())
    # the adapters name the default model's file by SHA-256: rebundling simdiff-small means rebundling this too
    assert side["kind"] == "adapters" and side["backbone"]["path"] == "../simdiff-small/model.pt"
    loaded = load_model(NAME)  # checks that SHA-256
    assert loaded.has_adapters and loaded.default_alpha == 1.0
    assert loaded.checkpoint.config.adapters.sim_encoder == "categorical"
    default = load_model(None).checkpoint.model.backbone.state_dict()
    for key, value in loaded.checkpoint.model.backbone.state_dict().items():
        assert np.array_equal(value.numpy(), default[key].numpy()), key  # the same frozen backbone
    adapted, backbone = (generate("a person walks forward.", seconds=2.0, seed=0, model=loaded, alpha=a)[0]
                         for a in (None, 0.0))
    assert np.isfinite(adapted.joints).all() and not np.allclose(adapted.features, backbone.features)
    with pytest.raises(InvalidEnvironmentError, match="binary-setting model"):
        generate("a person walks forward.", gravity=-1.62, seconds=2.0, model=loaded)
