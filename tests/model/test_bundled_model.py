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
    assert load_model(None).default_alpha == 0.5  # the model card's choice (version 7)
    moon, earth, heavy = (_joints(gravity=g) for g in (-1.62, -9.81, -20.0))
    apex = lambda motions: np.array([pelvis_apex(j) for j in motions])
    assert (apex(moon) > apex(earth) + 0.2).all()  # every sample: 0.27-0.37 m higher on the Moon
    assert apex(earth).mean() > apex(heavy).mean()  # and lower at g = -20 on average (1.35 against 1.09 m)
    # alpha 0.1 (the paper's value) keeps the direction, barely (+0.03 to +0.04 m per sample)
    gain = lambda alpha: (apex(_joints(gravity=-1.62, alpha=alpha)) - apex(_joints(gravity=-9.81, alpha=alpha))).mean()
    assert gain(0.1) > 0.0


def test_default_model_drifts_with_the_wind():
    calm, east, west = (_joints(wind=w) for w in ((0.0, 0.0), (10.0, 0.0), (-10.0, 0.0)))
    dx = lambda j: j[-1, 0, 0] - j[0, 0, 0]  # pelvis displacement along +X, where w_x pushes
    assert all(dx(e) - dx(c) > 0.2 for e, c in zip(east, calm))  # metres at the default: +0.29 to +0.34
    assert all(dx(w) - dx(c) < -0.4 for w, c in zip(west, calm))  # -0.52 to -0.53


def test_alpha_zero_is_the_backbone():
    a, b = _joints(gravity=-1.62, alpha=0.0)[0], _joints(gravity=-20.0, alpha=0.0)[0]
    np.testing.assert_array_equal(a, b)
