"""Physical plausibility of 22-joint motions: CLoSD's skeletal protocol (the one SimDiff reports) and GMD's skating.

All in the HumanML3D frame (Y up, metres, 20 fps), on valid frames only, pooled over every frame of every motion:

- ``penetration`` (mm): mean over frames of 1000 max(0, -(h_t + 0.005)), h_t = the lowest joint's height at t;
- ``floating`` (mm): mean over frames of 1000 max(0, h_t - 0.005);
- ``sliding`` (mm per frame): at each of the len-1 transitions t -> t+1, with c the lowest joint at t, the
  horizontal (XZ) displacement of c in mm when c is within 5 mm of the floor at both t and t+1, else 0; mean over
  transitions;
- ``skating_ratio``: GMD's share of transitions where a foot (joints 10, 11) is below 0.05 m at t and t+1 while its
  horizontal speed and that speed's centred 5-frame average (zero beyond the clip, as scipy's mode="constant")
  both exceed 0.5 m/s; pooled over transitions (GMD averages per-clip ratios of equal-length clips, the same number
  when lengths are equal).

Floor convention. HumanML3D puts each clip's lowest joint (over all its frames) at height 0, so a ground-truth clip
has zero penetration by construction and its floating (22.8 mm on the test set) is the joints' height above the
sole. Generated motions live in that frame and are measured as they come (``floor="as_is"``). A simulated rollout
stands on the simulator's floor with its joint centres above the sole, so its heights are not on that convention:
pass ``floor="lowest_joint"`` to shift each clip by its own lowest joint first, as HumanML3D does, before comparing
it with dataset or generated motions (and apply the same choice to every set in one comparison).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.ndimage import uniform_filter1d

from simdiff.errors import InvalidMotionError
from simdiff.skeleton import FPS, LEFT_FOOT, NUM_JOINTS, RIGHT_FOOT

#: GMD's skating feet: the toe joints (10, 11), not the ankles.
SKATING_FEET: tuple[int, int] = (LEFT_FOOT[1], RIGHT_FOOT[1])

#: CLoSD's contact tolerance (m).
CONTACT_TOLERANCE = 0.005
#: GMD's skating thresholds: foot height (m), horizontal speed (m/s), averaging window (frames).
SKATING_HEIGHT = 0.05
SKATING_SPEED = 0.5
SKATING_WINDOW = 5
FLOORS: tuple[str, ...] = ("as_is", "lowest_joint")
METRICS: tuple[str, ...] = ("penetration", "floating", "sliding", "skating_ratio")


def physics_metrics(motions: Sequence[np.ndarray] | np.ndarray, lengths: Sequence[int] | None = None,
                    floor: str = "as_is") -> dict:
    """Pooled ``penetration``, ``floating``, ``sliding`` (mm), ``skating_ratio``, and ``per_clip`` (a list of dicts
    with the same four keys plus ``frames``).

    ``motions``: a list of (T_i, 22, 3) arrays, a padded (N, T, 22, 3) array, or one (T, 22, 3) clip; ``lengths``
    gives each clip's valid frames (default: all). Every clip needs at least 2 valid frames.
    """
    clips = _floored_clips(motions, lengths, floor, "physics_metrics")
    sums = dict.fromkeys(METRICS, 0.0)
    frames = transitions = 0
    per_clip = []
    for joints in clips:
        pen, flo, slide, skate = _frame_terms(joints)
        per_clip.append({"penetration": float(pen.mean()), "floating": float(flo.mean()),
                         "sliding": float(slide.mean()), "skating_ratio": float(skate.mean()),
                         "frames": len(joints)})
        sums["penetration"] += pen.sum()
        sums["floating"] += flo.sum()
        sums["sliding"] += slide.sum()
        sums["skating_ratio"] += skate.sum()
        frames += len(pen)
        transitions += len(slide)
    return {
        "penetration": float(sums["penetration"] / frames),
        "floating": float(sums["floating"] / frames),
        "sliding": float(sums["sliding"] / transitions),
        "skating_ratio": float(sums["skating_ratio"] / transitions),
        "per_clip": per_clip,
    }


def sliding_against_reference(rollouts: Sequence[np.ndarray] | np.ndarray,
                              references: Sequence[np.ndarray] | np.ndarray, lengths: Sequence[int] | None = None,
                              floor: str = "lowest_joint") -> dict[str, float]:
    """The rollouts' ``sliding`` split by what their references do over the same transitions (mm per transition).

    A rollout stands on its floor where its reference, floored on its own lowest joint, often hovers a centimetre
    higher; the recording's own foot swivels and pivots then fall inside CLoSD's 5 mm band in the rollout only, and
    count as its sliding. For each transition ``sliding`` counts in a rollout, the same joint's horizontal step in
    the reference is what tracking copies: ``as_reference`` pools min(rollout step, reference step) and ``added``
    the rest, so ``sliding == as_reference + added``; ``reference_sliding`` is the references' own ``sliding``.
    Rollouts and references pair up in order, frame for frame (a projection's joints align with its input);
    ``floor`` as in ``physics_metrics``, defaulting to the convention a simulated rollout needs.
    """
    sims = _floored_clips(rollouts, lengths, floor, "sliding_against_reference rollouts")
    refs = _floored_clips(references, lengths, floor, "sliding_against_reference references")
    if len(sims) != len(refs):
        raise InvalidMotionError(f"sliding_against_reference: {len(sims)} rollouts for {len(refs)} references")
    total = dict.fromkeys(("sliding", "as_reference", "added", "reference_sliding"), 0.0)
    transitions = 0
    for i, (sim, ref) in enumerate(zip(sims, refs)):
        if sim.shape != ref.shape:
            raise InvalidMotionError(f"sliding_against_reference pair {i}: rollout {sim.shape} and reference "
                                     f"{ref.shape} differ in length")
        lowest, counted = _contacts(sim)
        mine, theirs = _steps_mm(sim, lowest) * counted, _steps_mm(ref, lowest) * counted
        total["sliding"] += mine.sum()
        total["as_reference"] += np.minimum(mine, theirs).sum()
        total["added"] += np.maximum(mine - theirs, 0.0).sum()
        ref_lowest, ref_counted = _contacts(ref)
        total["reference_sliding"] += (_steps_mm(ref, ref_lowest) * ref_counted).sum()
        transitions += len(lowest)
    return {k: float(v / transitions) for k, v in total.items()}


#: Vertical pelvis acceleration (m/s^2, about 2 g) beyond which a frame counts as a jitter frame: a landing
#: decelerates the pelvis by far less at 20 fps (the simulated adapter data: 2.4% of frames beyond it).
JITTER_ACCELERATION = 20.0


def smoothness(motions: Sequence[np.ndarray] | np.ndarray, lengths: Sequence[int] | None = None) -> dict:
    """Frame-to-frame smoothness, pooled over the interior frames (second differences at 20 fps) of every clip.

    ``acceleration`` (m/s^2): mean joint acceleration magnitude over all 22 joints; ``jitter_ratio``: share of
    frames where the pelvis' vertical acceleration exceeds ``JITTER_ACCELERATION`` (a body that jumps up and
    down between frames); ``per_clip`` with both per clip. Clips of 2 valid frames have no interior frame and are
    left out of the pooling (``per_clip`` gives them NaN).
    """
    clips = _valid_clips(motions, lengths)
    per_clip, acc_sum, jitter_sum, frames = [], 0.0, 0.0, 0
    for joints in clips:
        accel = np.diff(joints, n=2, axis=0) * FPS ** 2  # (T-2, 22, 3)
        if not len(accel):
            per_clip.append({"acceleration": float("nan"), "jitter_ratio": float("nan"), "frames": len(joints)})
            continue
        magnitude = np.linalg.norm(accel, axis=-1).mean(axis=-1)
        jitter = np.abs(accel[:, 0, 1]) > JITTER_ACCELERATION
        per_clip.append({"acceleration": float(magnitude.mean()), "jitter_ratio": float(jitter.mean()),
                         "frames": len(joints)})
        acc_sum += magnitude.sum()
        jitter_sum += jitter.sum()
        frames += len(accel)
    if not frames:
        raise InvalidMotionError("smoothness: every clip has fewer than 3 valid frames")
    return {"acceleration": acc_sum / frames, "jitter_ratio": jitter_sum / frames, "per_clip": per_clip}


#: Horizontal toe speed (m/s) below which a foot counts as planted: a stance foot of the library's walks moves at
#: ~0, a swinging one at 1-4 m/s; the library's walks are planted in 63-78% of toe-frames, its runs ~30%.
PLANT_SPEED = 0.3


def foot_plants(motions: Sequence[np.ndarray] | np.ndarray, lengths: Sequence[int] | None = None,
                features: Sequence[np.ndarray] | None = None) -> dict:
    """How often the feet stand still: ``planted`` = share of (frame, toe) pairs whose toe moves slower than
    ``PLANT_SPEED`` in the ground plane, from the joint positions.

    With ``features`` (each clip's de-normalised 263-d HumanML3D features, the ones the joints were recovered
    from), also what those features say themselves: ``planted_by_velocity`` from their per-joint velocity
    channels and ``contact`` (the share of toe foot-contact labels above 0.5). A model whose velocity and contact
    channels plant the feet while the recovered positions do not is inconsistent between the root trajectory and
    the root-relative joints: the feet glide (skate) although the model "knows" they stand.
    """
    from simdiff.motion import FOOT_CONTACT, LOCAL_VEL

    clips = _valid_clips(motions, lengths)
    toes = list(SKATING_FEET)
    def share_slow(per_frame_steps: list[np.ndarray]) -> float:  # (T, toes, 2) ground-plane steps in m/frame
        speed = np.concatenate([np.linalg.norm(d, axis=-1).ravel() for d in per_frame_steps]) * FPS
        return float((speed < PLANT_SPEED).mean())

    out = {"planted": share_slow([np.diff(j[:, toes][..., [0, 2]], axis=0) for j in clips])}
    if features is not None:
        if len(features) != len(clips):
            raise InvalidMotionError(f"foot_plants: {len(features)} feature arrays for {len(clips)} clips")
        feats = [np.asarray(f, dtype=np.float64)[: len(j)] for f, j in zip(features, clips)]
        out["planted_by_velocity"] = share_slow(
            [f[:, LOCAL_VEL].reshape(len(f), NUM_JOINTS, 3)[:, toes][..., [0, 2]] for f in feats])
        # contact labels: left ankle, left toe, right ankle, right toe (HumanML3D's order)
        out["contact"] = float(np.concatenate([(f[:, FOOT_CONTACT][:, [1, 3]] > 0.5).ravel() for f in feats]).mean())
    return out


def penetration_by_joint(motions: Sequence[np.ndarray] | np.ndarray, lengths: Sequence[int] | None = None,
                         floor: str = "as_is") -> dict[str, dict[str, float]]:
    """Which joint is the lowest in the penetrating frames: ``{joint name: {"frames": n, "penetration": mm}}``.

    Same frames, tolerance and pooling as :func:`physics_metrics`: ``penetration`` is each joint's share of the
    pooled penetration (its depth summed over the frames where it is the lowest joint, divided by every valid
    frame), so the values add up to ``physics_metrics(...)["penetration"]``. Joints never lowest in a penetrating
    frame are left out; sorted by penetration, largest first. Tells a toe pushed through the floor by a squat
    from a whole body sunk into it.
    """
    from simdiff.skeleton import JOINT_NAMES

    clips = _floored_clips(motions, lengths, floor, "penetration_by_joint")
    frames = np.zeros(NUM_JOINTS, dtype=np.int64)
    depth = np.zeros(NUM_JOINTS)
    total = 0
    for joints in clips:
        pen = _penetration(joints[:, :, 1].min(axis=1))
        lowest = joints[:, :, 1].argmin(axis=1)
        hit = pen > 0
        np.add.at(frames, lowest[hit], 1)
        np.add.at(depth, lowest[hit], pen[hit])
        total += len(pen)
    order = np.argsort(-depth, kind="stable")
    return {JOINT_NAMES[j]: {"frames": int(frames[j]), "penetration": float(depth[j] / total)}
            for j in order if frames[j]}


def _frame_terms(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame penetration and floating (T,), per-transition sliding (mm) and skating flags (T-1,)."""
    y = joints[:, :, 1]
    h = y.min(axis=1)
    penetration = _penetration(h)
    floating = 1000.0 * np.maximum(0.0, h - CONTACT_TOLERANCE)

    lowest, in_contact = _contacts(joints)
    sliding = _steps_mm(joints, lowest) * in_contact

    feet = joints[:, list(SKATING_FEET)]  # (T, 2, 3)
    speed = np.linalg.norm(np.diff(feet[:, :, [0, 2]], axis=0), axis=2) * FPS  # (T-1, 2)
    speed_avg = uniform_filter1d(speed, size=SKATING_WINDOW, axis=0, mode="constant", origin=0)
    low = feet[:, :, 1] < SKATING_HEIGHT
    contact = low[:-1] & low[1:]
    skating = (contact & (speed > SKATING_SPEED) & (speed_avg > SKATING_SPEED)).any(axis=1)
    return penetration, floating, sliding, skating.astype(np.float64)


def _contacts(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per transition t -> t+1 (T-1,): the lowest joint at t (followed to t+1) and whether it is within the
    contact tolerance of the floor at both frames (the transitions CLoSD's sliding counts)."""
    y = joints[:, :, 1]
    t = np.arange(len(joints) - 1)
    lowest = y[:-1].argmin(axis=1)
    return lowest, (y[t, lowest] <= CONTACT_TOLERANCE) & (y[t + 1, lowest] <= CONTACT_TOLERANCE)


def _steps_mm(joints: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Horizontal (XZ) step in mm of joint ``which[t]`` from t to t+1, per transition (T-1,)."""
    t = np.arange(len(joints) - 1)
    return 1000.0 * np.linalg.norm(joints[t + 1, which][:, [0, 2]] - joints[t, which][:, [0, 2]], axis=1)


def _penetration(lowest: np.ndarray) -> np.ndarray:
    """Per-frame penetration (mm) from the lowest joint's height (m) at each frame."""
    return 1000.0 * np.maximum(0.0, -(lowest + CONTACT_TOLERANCE))


def _floored_clips(motions, lengths, floor: str, caller: str) -> list[np.ndarray]:
    """The valid clips, each shifted by its own lowest joint when ``floor == "lowest_joint"``."""
    clips = _valid_clips(motions, lengths)
    if floor not in FLOORS:
        raise InvalidMotionError(f"{caller} floor: expected one of {', '.join(FLOORS)}, got {floor!r}")
    if floor == "lowest_joint":
        clips = [j - np.array([0.0, j[:, :, 1].min(), 0.0]) for j in clips]
    return clips


def _valid_clips(motions, lengths) -> list[np.ndarray]:
    """The valid part of every clip as float64 (T_i, 22, 3), with every shape and value checked."""
    if isinstance(motions, np.ndarray) and motions.ndim == 3:
        motions = motions[None]
    if isinstance(motions, np.ndarray) and motions.ndim != 4:
        raise InvalidMotionError(f"physics_metrics motions: expected (N,T,22,3), (T,22,3) or a list of (T,22,3) "
                                 f"arrays, got an array of shape {motions.shape}")
    clips = [np.asarray(m, dtype=np.float64) for m in motions]
    if not clips:
        raise InvalidMotionError("physics_metrics motions: got no motion")
    if lengths is not None:
        lengths = [int(n) for n in lengths]
        if len(lengths) != len(clips):
            raise InvalidMotionError(f"physics_metrics lengths: got {len(lengths)} lengths for {len(clips)} motions")
    out = []
    for i, clip in enumerate(clips):
        if clip.ndim != 3 or clip.shape[1:] != (NUM_JOINTS, 3):
            raise InvalidMotionError(f"physics_metrics motions[{i}]: expected shape (T, 22, 3), got {clip.shape}")
        n = len(clip) if lengths is None else lengths[i]
        if not 2 <= n <= len(clip):
            raise InvalidMotionError(
                f"physics_metrics lengths[{i}]: expected 2..{len(clip)} valid frames (the array's length), got {n}")
        clip = clip[:n]
        if not np.isfinite(clip).all():
            raise InvalidMotionError(f"physics_metrics motions[{i}]: non-finite joint positions (NaN or inf)")
        out.append(clip)
    return out
