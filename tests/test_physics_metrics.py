"""simdiff.evaluation.physics_metrics: hand-computed cases, a naive per-frame reference, and the real clips."""
from __future__ import annotations

import math

import numpy as np
import pytest

from tests.conftest import shared_path
from simdiff.errors import InvalidMotionError
from simdiff.evaluation import physics_metrics

LEFT_TOE = 10


def clip(frames: int) -> np.ndarray:
    """Every joint 1 m up except what a test moves."""
    joints = np.zeros((frames, 22, 3))
    joints[:, :, 1] = 1.0
    return joints


def contact_clip() -> np.ndarray:
    """3 frames; the left toe is the lowest joint: heights -10, 2, 20 mm; it moves 5 mm, then 97 mm."""
    j = clip(3)
    j[:, LEFT_TOE, 1] = [-0.010, 0.002, 0.020]
    j[:, LEFT_TOE, 0] = [0.0, 0.003, 0.1]
    j[:, LEFT_TOE, 2] = [0.0, 0.004, 0.0]
    return j


def skating_clip() -> np.ndarray:
    """10 frames; the left toe 10 mm up, sliding at 0.6 m/s: skating only where the 5-frame average, zero beyond the
    clip, also exceeds 0.5 m/s: 0.36, 0.48, 0.6 x5, 0.48, 0.36 -> 5 of 9 transitions."""
    j = clip(10)
    j[:, LEFT_TOE, 1] = 0.010
    j[:, LEFT_TOE, 0] = 0.6 / 20 * np.arange(10)
    return j


def test_hand_computed_contact_clip():
    m = physics_metrics([contact_clip()])
    # h = -10, 2, 20 mm: penetration 5, 0, 0; floating 0, 0, 15; sliding 5 mm (both in contact) then 0.
    assert m["penetration"] == pytest.approx(5 / 3)
    assert m["floating"] == pytest.approx(5.0)
    assert m["sliding"] == pytest.approx(2.5)
    # toe speeds 0.1 and 1.94 m/s, but their 5-frame averages are 0.41: no skating.
    assert m["skating_ratio"] == 0.0
    assert m["per_clip"][0]["frames"] == 3


def test_hand_computed_skating_clip():
    m = physics_metrics(skating_clip())  # one (T, 22, 3) clip
    assert m["skating_ratio"] == pytest.approx(5 / 9)
    assert m["sliding"] == 0.0  # the lowest joint is 10 mm up: above the 5 mm tolerance
    assert m["floating"] == pytest.approx(5.0)
    assert m["penetration"] == 0.0


def test_pooled_over_all_frames_of_a_padded_batch_with_lengths():
    padded = np.full((2, 10, 22, 3), np.nan)  # padding is never read
    padded[0, :3] = contact_clip()
    padded[1] = skating_clip()
    m = physics_metrics(padded, lengths=[3, 10])
    assert m["penetration"] == pytest.approx(5 / 13)
    assert m["floating"] == pytest.approx((15 + 50) / 13)
    assert m["sliding"] == pytest.approx(5 / 11)  # 2 + 9 transitions
    assert m["skating_ratio"] == pytest.approx(5 / 11)
    assert [c["frames"] for c in m["per_clip"]] == [3, 10]
    assert m["per_clip"][1]["skating_ratio"] == pytest.approx(5 / 9)
    assert physics_metrics([contact_clip(), skating_clip()]) == m  # a list gives the same


def test_lowest_joint_floor_shifts_each_clip_by_its_lowest_joint():
    m = physics_metrics([contact_clip()], floor="lowest_joint")
    # heights become 0, 12, 30 mm: no penetration; floating 0, 7, 25.
    assert m["penetration"] == 0.0
    assert m["floating"] == pytest.approx(32 / 3)


@pytest.mark.parametrize("motions, lengths, match", [
    (np.zeros((4, 21, 3)), None, "shape"),
    ([np.zeros((4, 22, 3)), np.zeros((4, 22))], None, r"motions\[1\]"),
    (np.zeros((2, 4, 22, 3)), [4], "2 motions"),
    (np.zeros((2, 4, 22, 3)), [4, 1], r"lengths\[1\]"),
    (np.zeros((1, 4, 22, 3)), [5], r"lengths\[0\]"),
    (np.full((3, 22, 3), np.nan), None, "non-finite"),
    ([], None, "no motion"),
])
def test_bad_input_is_refused_naming_the_field(motions, lengths, match):
    with pytest.raises(InvalidMotionError, match=match):
        physics_metrics(motions, lengths)


def test_unknown_floor_lists_the_choices():
    with pytest.raises(InvalidMotionError, match="as_is, lowest_joint"):
        physics_metrics([contact_clip()], floor="sim")


# --- real clips against a naive per-frame reference -----------------------------------------------------------


def naive(joints: np.ndarray) -> dict:
    """The protocol written as plain loops, frame by frame."""
    T, tol = len(joints), 0.005
    pen = flo = slide = 0.0
    for t in range(T):
        h = min(joints[t, j, 1] for j in range(22))
        pen += 1000 * max(0.0, -(h + tol))
        flo += 1000 * max(0.0, h - tol)
    for t in range(T - 1):
        c = min(range(22), key=lambda j: joints[t, j, 1])
        if joints[t, c, 1] <= tol and joints[t + 1, c, 1] <= tol:
            slide += 1000 * math.hypot(*(joints[t + 1, c, [0, 2]] - joints[t, c, [0, 2]]))
    skating = 0
    speeds = {f: [20 * math.hypot(*(joints[t + 1, f, [0, 2]] - joints[t, f, [0, 2]])) for t in range(T - 1)]
              for f in (10, 11)}
    for t in range(T - 1):
        any_foot = False
        for f in (10, 11):
            window = [speeds[f][k] if 0 <= k < T - 1 else 0.0 for k in range(t - 2, t + 3)]
            contact = joints[t, f, 1] < 0.05 and joints[t + 1, f, 1] < 0.05
            any_foot |= contact and speeds[f][t] > 0.5 and sum(window) / 5 > 0.5
        skating += any_foot
    return {"penetration": pen / T, "floating": flo / T, "sliding": slide / (T - 1), "skating_ratio": skating / (T - 1)}


def load_real_clips() -> list[np.ndarray]:
    folder = shared_path("mocap", "joints22")
    return [np.load(p) for p in sorted(folder.glob("*.npy"))]


def test_real_clips_match_the_naive_reference_and_pool_by_frames():
    clips = load_real_clips()
    assert len(clips) == 7
    m = physics_metrics(clips)
    for c, per in zip(clips, m["per_clip"]):
        ref = naive(c.astype(np.float64))
        for key, value in ref.items():
            assert per[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    frames = np.array([c["frames"] for c in m["per_clip"]])
    for key, weights in (("penetration", frames), ("floating", frames), ("sliding", frames - 1),
                         ("skating_ratio", frames - 1)):
        per = np.array([c[key] for c in m["per_clip"]])
        assert m[key] == pytest.approx(float((per * weights).sum() / weights.sum()), rel=1e-12)
    # These clips are not on HumanML3D's floor (the walk 02_01 dips 32 mm below it): the floor option puts them there.
    assert m["per_clip"][0]["penetration"] > 0
    assert physics_metrics(clips, floor="lowest_joint")["penetration"] == 0.0


def test_humanml3d_clip_is_on_the_dataset_floor_already():
    joints = np.load(shared_path("humanml3d", "new_joints", "012314.npy"))
    as_is = physics_metrics([joints])
    assert as_is["penetration"] == 0.0 and as_is["floating"] > 0
    shifted = physics_metrics([joints], floor="lowest_joint")
    assert {k: shifted[k] for k in ("floating", "sliding")} == {k: as_is[k] for k in ("floating", "sliding")}


def test_penetration_by_joint_names_the_lowest_joint_and_adds_up_to_the_pooled_penetration():
    from simdiff.evaluation.physics_metrics import penetration_by_joint

    squat = clip(4)  # the right toe 25 mm under the floor for two frames, then the pelvis sinks 15 mm for one
    squat[:2, 11, 1] = -0.025
    squat[3, 0, 1] = -0.015
    clips = [squat, contact_clip(), clip(5)]
    by_joint = penetration_by_joint(clips)
    assert list(by_joint) == ["right_foot", "pelvis", "left_foot"]  # by penetration, largest first
    assert by_joint["right_foot"] == {"frames": 2, "penetration": pytest.approx(2 * 20 / 12)}
    assert by_joint["pelvis"] == {"frames": 1, "penetration": pytest.approx(10 / 12)}
    assert by_joint["left_foot"]["frames"] == 1
    pooled = physics_metrics(clips)["penetration"]
    assert sum(v["penetration"] for v in by_joint.values()) == pytest.approx(pooled)
    assert penetration_by_joint([clip(3)]) == {}
    with pytest.raises(InvalidMotionError, match="floor"):
        penetration_by_joint(clips, floor="mesh")


def test_smoothness_tells_a_ballistic_flight_from_a_body_jumping_between_frames():
    from simdiff.evaluation.physics_metrics import JITTER_ACCELERATION, smoothness

    stand = np.load(shared_path("mocap", "joints22", "cmu_02_01_joints22.npy"))[5].astype(np.float64)
    t = np.arange(40) / 20.0
    arc = stand[None] + (3.0 * t - 0.5 * 9.81 * t ** 2)[:, None, None] * [0.0, 1.0, 0.0]  # exact Earth parabola
    jitter = arc.copy()
    jitter[1::2, :, 1] += 0.1  # the whole body 10 cm up on every other frame
    out = smoothness([arc, jitter])
    smooth, rough = out["per_clip"]
    assert smooth["acceleration"] == pytest.approx(9.81) and smooth["jitter_ratio"] == 0.0
    # every interior frame sees +-2 x 0.1 m x 400 = 80 m/s^2 on top of gravity
    assert rough["jitter_ratio"] == 1.0 and rough["acceleration"] > JITTER_ACCELERATION
    assert out["jitter_ratio"] == pytest.approx(0.5) and out["acceleration"] == pytest.approx(
        (smooth["acceleration"] + rough["acceleration"]) / 2)
    two = smoothness([arc[:2], arc])  # a 2-frame clip has no second difference: left out of the pooling
    assert math.isnan(two["per_clip"][0]["acceleration"]) and two["acceleration"] == pytest.approx(9.81)
    with pytest.raises(InvalidMotionError, match="fewer than 3"):
        smoothness(arc[:2])


def test_foot_plants_tells_feet_that_stand_from_feet_that_glide_while_the_features_say_they_stand():
    """A real HumanML3D walk: its joints, velocity channels and contact labels agree (~70% planted). The same
    features with 1 m/s added to the root's forward velocity recover to feet that never stop, while the
    velocity and contact channels still plant them: the inconsistency the measure exists to show."""
    from simdiff.evaluation.physics_metrics import foot_plants
    from simdiff.motion import ROOT_LIN_VEL, features_to_joints

    feats = np.load(shared_path("humanml3d", "new_joint_vecs", "012314.npy")).astype(np.float64)
    real = foot_plants([features_to_joints(feats)], features=[feats])
    assert 0.6 < real["planted"] < 0.8 and real["planted_by_velocity"] == pytest.approx(real["planted"], abs=0.01)
    assert real["contact"] > 0.6
    glide = feats.copy()
    glide[:, ROOT_LIN_VEL.start + 1] += 1.0 / 20  # forward (z) root velocity, m per frame in the heading frame
    skated = foot_plants([features_to_joints(glide)], features=[glide])
    assert skated["planted"] < 0.05
    assert skated["planted_by_velocity"] == real["planted_by_velocity"] and skated["contact"] == real["contact"]
    assert foot_plants([features_to_joints(feats)]) == {"planted": real["planted"]}  # joints only
    with pytest.raises(InvalidMotionError, match="2 feature arrays for 1 clips"):
        foot_plants([features_to_joints(feats)], features=[feats, feats])


def test_sliding_against_reference_splits_a_rollouts_slide_into_the_tracked_swivel_and_what_it_adds():
    """A reference swivels its planted toe 12 mm above its lowest point (outside the 5 mm band, so no sliding of
    its own); a rollout makes the same swivel on the floor, where it counts, and one that slides 8 mm further per
    frame: the first is all "as the reference", the second adds exactly its extra."""
    from simdiff.evaluation.physics_metrics import sliding_against_reference

    frames = 6
    reference = clip(frames)
    reference[:, LEFT_TOE, 1] = 0.012
    reference[0, LEFT_TOE, 1] = 0.0  # its lowest point: the floor, as HumanML3D's convention puts it
    reference[:, LEFT_TOE, 0] = 0.010 * np.arange(frames)  # 10 mm per frame
    tracked = reference.copy()
    tracked[:, LEFT_TOE, 1] = 0.001
    skids = tracked.copy()
    skids[:, LEFT_TOE, 0] = 0.018 * np.arange(frames)
    own = physics_metrics([reference], floor="lowest_joint")["sliding"]
    assert own == 0.0 and physics_metrics([tracked], floor="lowest_joint")["sliding"] == pytest.approx(10.0)

    split = sliding_against_reference([tracked, skids], [reference, reference])
    assert split["reference_sliding"] == 0.0
    assert split["sliding"] == pytest.approx((10.0 + 18.0) / 2)
    assert split["as_reference"] == pytest.approx(10.0) and split["added"] == pytest.approx(8.0 / 2)
    assert split["sliding"] == pytest.approx(split["as_reference"] + split["added"])


def test_sliding_against_reference_of_a_real_clip_against_itself_adds_nothing():
    from simdiff.evaluation.physics_metrics import sliding_against_reference

    clips = load_real_clips()
    split = sliding_against_reference(clips, clips)
    assert split["sliding"] == pytest.approx(physics_metrics(clips, floor="lowest_joint")["sliding"], rel=1e-12)
    assert split["sliding"] > 0 and split["added"] == 0.0
    assert split["as_reference"] == pytest.approx(split["sliding"]) == split["reference_sliding"]


def test_sliding_against_reference_refuses_pairs_that_do_not_line_up():
    from simdiff.evaluation.physics_metrics import sliding_against_reference

    a, b = clip(5), clip(4)
    with pytest.raises(InvalidMotionError, match="2 rollouts for 1 references"):
        sliding_against_reference([a, a], [a])
    with pytest.raises(InvalidMotionError, match=r"pair 0: rollout \(5, 22, 3\) and reference \(4, 22, 3\)"):
        sliding_against_reference([a], [b])
    with pytest.raises(InvalidMotionError, match="rollouts floor"):
        sliding_against_reference([a], [a], floor="sole")
