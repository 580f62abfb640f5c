import numpy as np
import pytest

from simdiff import Motion
from simdiff.errors import InvalidMotionError


def _joints(t=10):
    return np.random.default_rng(0).normal(size=(t, 22, 3)).astype(np.float32)


def test_minimal_motion_is_valid_and_frozen():
    m = Motion(joints=_joints(), fps=20)
    assert m.num_frames == 10 and m.fps == 20.0 and m.text == "" and m.rotations is None
    with pytest.raises(ValueError):
        m.joints[0, 0, 0] = 1.0
    assert m.duration == pytest.approx(9 / 20)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"joints": np.zeros((10, 21, 3))}, "expected shape"),
        ({"joints": np.zeros((1, 22, 3))}, "at least 2 frames"),
        ({"joints": np.full((4, 22, 3), np.nan)}, "non-finite"),
        ({"joints": np.zeros((4, 22, 3)), "fps": 0}, "fps"),
        ({"joints": np.zeros((4, 22, 3)), "features": np.zeros((2, 263))}, "rows"),
        ({"joints": np.zeros((4, 22, 3)), "wind": (1.0,)}, "wind"),
        ({"joints": np.zeros((4, 22, 3)), "gravity": float("inf")}, "gravity"),
        ({"joints": np.zeros((4, 22, 3)), "rotations": np.zeros((4, 22, 4)), "root": np.zeros((4, 3))}, "unit"),
        ({"joints": np.zeros((4, 22, 3)), "root": np.zeros((4, 3))}, "together"),
    ],
)
def test_bad_motion_is_refused_with_a_clear_error(kwargs, message):
    with pytest.raises(InvalidMotionError, match=message):
        Motion(**kwargs)


def test_optional_fields_are_normalised():
    rot = np.zeros((10, 22, 4)); rot[..., 0] = 1
    m = Motion(joints=_joints(), features=np.zeros((9, 263)), rotations=rot, root=np.zeros((10, 3)),
               gravity=-1.62, wind=[3, 0], seed=np.int64(4), text="a person jumps")
    assert m.wind == (3.0, 0.0) and m.seed == 4 and isinstance(m.seed, int)
    assert m.replace(text="x").text == "x"
