"""The bundled default model responds to gravity and wind the way its model card says (slow tier).

Same seed, so the samples differ only by the physics parameters (generation draws no randomness for them).
"""
import numpy as np
import pytest

from simdiff.evaluation.environment_response import pelvis_apex
from simdiff.generation import generate, load_model

pytestmark = pytest.mark.slow
PROMPT = "a person jumps in place"


def _joints(**kw):
    return [m.joints for m in generate(PROMPT, seconds=4.0, seed=0, num_samples=3, **kw)]


def test_default_model_jumps_higher_in_low_gravity():
    assert load_model(None).default_alpha == 0.1
    moon, earth, heavy = (_joints(gravity=g) for g in (-1.62, -9.81, -20.0))
    for m, e, h in zip(moon, earth, heavy):
        assert pelvis_apex(m) > pelvis_apex(e) + 0.05 and pelvis_apex(e) > pelvis_apex(h)
    # at the training scale the effect is large: a low-gravity jump gains more than half a metre
    moon1, earth1 = _joints(gravity=-1.62, alpha=1.0), _joints(gravity=-9.81, alpha=1.0)
    assert all(pelvis_apex(m) > pelvis_apex(e) + 0.5 for m, e in zip(moon1, earth1))


def test_default_model_drifts_with_the_wind():
    calm, east, west = (_joints(wind=w) for w in ((0.0, 0.0), (10.0, 0.0), (-10.0, 0.0)))
    dx = lambda j: j[-1, 0, 0] - j[0, 0, 0]  # pelvis displacement along +X, where w_x pushes
    assert all(dx(e) - dx(c) > 0.01 for e, c in zip(east, calm))  # centimetres at the default alpha 0.1
    assert all(dx(w) - dx(c) < -0.01 for w, c in zip(west, calm))


def test_alpha_zero_is_the_backbone():
    a, b = _joints(gravity=-1.62, alpha=0.0)[0], _joints(gravity=-20.0, alpha=0.0)[0]
    np.testing.assert_array_equal(a, b)
