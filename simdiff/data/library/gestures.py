"""Families performed standing (feet planted unless a leg is the gesture): squat, lunge, kick, punch, wave,
arm circles, idle stand, stretch, bow."""
from __future__ import annotations

import numpy as np

from simdiff.data.library.body import FOOT_PITCH, SIDES
from simdiff.data.library.captions import COUNT_WORDS, TIMES, make_captions
from simdiff.data.library.curves import frame_times, window
from simdiff.data.library.family import FamilyClip, family, frames_for, lift_foot, other, standing


def _reps(rng: np.random.Generator, count: int, period: tuple[float, float]) -> tuple[float, float, int]:
    start = float(rng.uniform(0.4, 1.0))
    per = float(rng.uniform(*period))
    return start, per, frames_for(start + count * per + rng.uniform(0.6, 1.5))


@family("squat")
def squat(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(1, 6))
    depth = float(rng.uniform(0.25, 0.45))
    start, per, frames = _reps(rng, count, (1.4, 2.2))
    t = frame_times(frames)
    tr = standing(frames, rng, width=0.08)
    down = sum(window(t, start + i * per, start + (i + 1) * per - 0.1, 0.45 * per) for i in range(count))
    tr.root[:, 1] -= depth * down
    tr.root[:, 2] -= 0.15 * depth * down  # hips go back
    tr.pelvis[:, 0] = 0.9 * depth * down
    tr.spine[:, 0] = 0.4 * depth * down
    arms_forward = bool(rng.random() < 0.6)
    for s in SIDES:
        tr.shoulder[s][:, 0] = (1.5 if arms_forward else 0.3) * down
        tr.elbow[s][:] = 0.15 + (0.0 if arms_forward else 1.2) * down
    params = {"count": count, "depth": round(depth, 3), "arms_forward": arms_forward, "seconds": frames / 20}
    n, x = COUNT_WORDS[count], TIMES[count]
    tmpl = ["{subj} does {n} squats/squat/NOUN" if count > 1 else "{subj} does a squat/NOUN", "{subj} squats down {x}",
            "{subj} squats {x}" + (" with arms extended forward" if arms_forward else ""),
            "{subj} bends the knees and squats {x}", "{subj} crouches down and stands up {x}"]
    return FamilyClip(tr, params, make_captions(tmpl, {"n": n, "x": x}, rng, 3))


@family("lunge")
def lunge(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(1, 4))
    side = str(rng.choice(SIDES))
    alternate = bool(rng.random() < 0.5) and count > 1
    length = float(rng.uniform(0.45, 0.7))
    start, per, frames = _reps(rng, count, (2.0, 2.8))
    t = frame_times(frames)
    tr = standing(frames, rng)
    depth = np.zeros(frames)
    for s in SIDES:
        pts = [(0.0, None, 0.3)]
        for i in range(count):
            lead = side if not alternate or i % 2 == 0 else other(side)
            a = start + i * per
            if lead == s:
                pts += [(a, None, 0.3), (a + 0.35, (0.0, 0.1, 0.5 * length), 0.3), (a + 0.7, (0.0, 0.0, length), 0.3),
                        (a + per - 0.8, (0.0, 0.0, length), 0.3), (a + per - 0.4, (0.0, 0.1, 0.5 * length), 0.3), (a + per - 0.05, None, 0.3)]
        _lift_keys(tr, s, t, pts)
    for i in range(count):
        a = start + i * per
        depth += window(t, a + 0.5, a + per - 0.5, 0.45)
        tr.root[:, 2] += 0.5 * length * window(t, a + 0.2, a + per - 0.2, 0.5)
    tr.root[:, 1] -= 0.32 * depth
    params = {"count": count, "side": side, "alternating": alternate, "length": round(length, 3), "seconds": frames / 20}
    n, x = COUNT_WORDS[count], TIMES[count]
    tmpl = ["{subj} lunges forward with the {side} leg {x}", "{subj} does {n} lunges/lunge/NOUN" if count > 1 else "{subj} does a lunge/NOUN",
            "{subj} steps forward with the {side} foot into a lunge/NOUN and steps/step/VERB back",
            "{subj} does alternating/alternate/VERB lunges/lunge/NOUN" if alternate else "{subj} lunges forward {x}",
            "{subj} takes a big step/NOUN forward and bends the knees {x}"]
    return FamilyClip(tr, params, make_captions(tmpl, {"side": side, "n": n, "x": x}, rng, 3))


def _lift_keys(tr, side: str, t: np.ndarray, pts: list) -> None:
    """Foot keys (time, offset or None); a lifted foot points its toe down a little."""
    lift_foot(tr, side, t, [(tk, off, FOOT_PITCH + (0.25 if off is not None and off[1] > 0.02 else 0.0)) for tk, off, _ in pts])


@family("kick")
def kick(rng: np.random.Generator) -> FamilyClip:
    side = str(rng.choice(SIDES))
    count = int(rng.integers(1, 4))
    high = float(rng.uniform(0.3, 0.8))  # toe height of the extended kick above the hip line offset
    start, per, frames = _reps(rng, count, (1.1, 1.6))
    t = frame_times(frames)
    tr = standing(frames, rng)
    pts = [(0.0, None, 0.0)]
    for i in range(count):
        a = start + i * per
        pts += [(a, None, 0), (a + 0.3 * per, (0.0, 0.35, 0.25), 0), (a + 0.45 * per, (0.0, 0.25 + high, 0.65), 0),
                (a + 0.65 * per, (0.0, 0.35, 0.25), 0), (a + 0.95 * per, None, 0)]
    _lift_keys(tr, side, t, pts)
    active = sum(window(t, start + i * per, start + (i + 1) * per, 0.3 * per) for i in range(count))
    sign = 1.0 if side == "left" else -1.0
    tr.root[:, 0] -= sign * 0.06 * np.clip(active, 0, 1)  # weight over the stance foot
    tr.spine[:, 0] -= 0.15 * active
    for s in SIDES:
        tr.shoulder[s][:, 1] += 0.35 * active
        tr.elbow[s][:] += 0.9 * active
    params = {"side": side, "count": count, "height": round(high, 3), "seconds": frames / 20}
    n, x = COUNT_WORDS[count], TIMES[count]
    tmpl = ["{subj} kicks with the {side} leg {x}", "{subj} kicks forward with the {side} foot",
            "{subj} does {n} kicks/kick/NOUN with the {side} leg" if count > 1 else "{subj} does a {side} kick/NOUN",
            "{subj} kicks {x} with the {side} leg " + ("high/ADV" if high > 0.6 else ""),
            "{subj} lifts the {side} leg and kicks forward {x}"]
    return FamilyClip(tr, params, make_captions(tmpl, {"side": side, "n": n, "x": x}, rng, 3))


@family("punch")
def punch(rng: np.random.Generator) -> FamilyClip:
    hand = str(rng.choice(["left", "right", "both"]))
    count = int(rng.integers(2, 7))
    start, per, frames = _reps(rng, count, (0.45, 0.8))
    t = frame_times(frames)
    tr = standing(frames, rng, width=0.1)
    guard = window(t, start - 0.3, start + count * per + 0.3, 0.3)
    for s in SIDES:
        tr.shoulder[s][:, 0] = 0.5 * guard
        tr.elbow[s][:] = 0.15 + 1.9 * guard
    for i in range(count):
        s = hand if hand != "both" else SIDES[i % 2]
        jab = window(t, start + i * per, start + i * per + 0.85 * per, 0.35 * per)
        tr.shoulder[s][:, 0] += 1.0 * jab
        tr.elbow[s][:] -= 1.9 * jab
        tr.spine[:, 2] += (-0.3 if s == "left" else 0.3) * jab
    params = {"hand": hand, "count": count, "seconds": frames / 20}
    n, x = COUNT_WORDS[count], TIMES[count]
    who = "both hands/hand/NOUN" if hand == "both" else f"the {hand} hand/NOUN"
    tmpl = ["{subj} punches forward {x} with {who}", "{subj} throws {n} punches/punch/NOUN with {who}",
            "{subj} punches the air/NOUN {x}", "{subj} throws punches/punch/NOUN forward " + ("alternating/alternate/VERB arms/arm/NOUN" if hand == "both" else "with {who}"),
            "{subj} boxes/box/VERB with {who}"]
    return FamilyClip(tr, params, make_captions(tmpl, {"who": who, "n": n, "x": x}, rng, 3))


@family("wave")
def wave(rng: np.random.Generator) -> FamilyClip:
    side = str(rng.choice(SIDES))
    count = int(rng.integers(2, 6))
    high = bool(rng.random() < 0.5)
    start = float(rng.uniform(0.4, 1.0))
    per = float(rng.uniform(0.45, 0.7))
    frames = frames_for(start + 0.6 + count * per + 0.6 + rng.uniform(0.5, 1.5))
    t = frame_times(frames)
    tr = standing(frames, rng)
    up = window(t, start, start + 0.6 + count * per + 0.6, 0.5)
    osc = np.sin(2 * np.pi * (t - start - 0.6) / per) * window(t, start + 0.4, start + 0.8 + count * per, 0.3)
    tr.shoulder[side][:, 1] = 0.1 + (2.4 if high else 1.4) * up + 0.25 * osc
    tr.shoulder[side][:, 2] = 1.3 * up
    tr.elbow[side][:] = 0.15 + (0.3 if high else 1.4) * up
    params = {"side": side, "count": count, "overhead": high, "seconds": frames / 20}
    tmpl = ["{subj} waves with the {side} hand", "{subj} raises the {side} hand and waves",
            "{subj} waves hello/NOUN with the {side} arm", "{subj} lifts the {side} arm " + ("overhead " if high else "") + "and waves it",
            "{subj} greets someone by waving the {side} hand"]
    return FamilyClip(tr, params, make_captions(tmpl, {"side": side}, rng, 3))


@family("arm_circles")
def arm_circles(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(3, 9))
    forward = bool(rng.random() < 0.5)
    size = float(rng.uniform(0.2, 0.5))
    start = float(rng.uniform(0.4, 1.0))
    per = float(rng.uniform(0.5, 0.9))
    frames = frames_for(start + 1.0 + count * per + rng.uniform(0.6, 1.2))
    t = frame_times(frames)
    tr = standing(frames, rng)
    up = window(t, start, start + 1.0 + count * per, 0.5)
    ph = 2 * np.pi * (t - start - 0.5) / per * (1 if forward else -1)
    amp = size * window(t, start + 0.3, start + 0.7 + count * per, 0.3)
    for s in SIDES:
        tr.shoulder[s][:, 1] = 0.1 + 1.45 * up + amp * np.cos(ph)
        tr.shoulder[s][:, 0] = amp * np.sin(ph)
        tr.elbow[s][:] = 0.1
    params = {"count": count, "forward": forward, "size": round(size, 3), "seconds": frames / 20}
    dirw = "forward" if forward else "backward"
    tmpl = ["{subj} makes circles/circle/NOUN with both arms", "{subj} rotates the arms in circles/circle/NOUN {dirw}",
            "{subj} holds the arms out to the side/NOUN and circles them {dirw}", "{subj} does arm/NOUN circles/circle/NOUN",
            "{subj} swings the outstretched arms in small circles/circle/NOUN" if size < 0.35 else "{subj} makes big/ADJ arm/NOUN circles/circle/NOUN"]
    return FamilyClip(tr, params, make_captions(tmpl, {"dirw": dirw}, rng, 3))


@family("idle")
def idle(rng: np.random.Generator) -> FamilyClip:
    frames = frames_for(rng.uniform(2.0, 9.8))
    t = frame_times(frames)
    tr = standing(frames, rng, sway=float(rng.uniform(0.01, 0.03)))
    look = float(rng.uniform(-0.7, 0.7))
    a = float(rng.uniform(0.3, 1.0))
    tr.head[:, 2] = look * window(t, a, min(a + 2.0, t[-1]), 0.5)
    params = {"look": round(look, 3), "seconds": frames / 20}
    tmpl = ["{subj} stands still", "{subj} is standing in place", "{subj} stands and looks around",
            "{subj} stands idle/ADJ", "{subj} stands in place and sways slightly", "{subj} rests standing/stand/VERB upright/ADV"]
    return FamilyClip(tr, params, make_captions(tmpl, {}, rng, 3))


@family("stretch")
def stretch(rng: np.random.Generator) -> FamilyClip:
    side = str(rng.choice(SIDES))
    start = float(rng.uniform(0.4, 1.0))
    up_t = float(rng.uniform(1.0, 1.6))
    bend_t = float(rng.uniform(1.2, 2.0))
    frames = frames_for(start + up_t + bend_t + 1.2 + rng.uniform(0.4, 1.0))
    t = frame_times(frames)
    tr = standing(frames, rng, width=0.06)
    up = window(t, start, start + up_t + bend_t + 1.0, 0.7)
    bend = window(t, start + up_t, start + up_t + bend_t, 0.5 * bend_t)
    sign = 1.0 if side == "left" else -1.0
    for s in SIDES:
        tr.shoulder[s][:, 0] = 2.9 * up
        tr.shoulder[s][:, 1] = 0.1 + 0.2 * up
        tr.elbow[s][:] = 0.1
    tr.spine[:, 1] = sign * 0.6 * bend
    tr.pelvis[:, 1] = sign * 0.1 * bend
    tr.root[:, 0] -= sign * 0.05 * bend
    params = {"side": side, "seconds": frames / 20}
    tmpl = ["{subj} stretches the arms overhead and bends to the {side}", "{subj} raises both arms and stretches",
            "{subj} reaches up and leans to the {side}", "{subj} does a side/NOUN stretch/NOUN to the {side}",
            "{subj} stretches by raising the arms above the head/NOUN"]
    return FamilyClip(tr, params, make_captions(tmpl, {"side": side}, rng, 3))


@family("bow")
def bow(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(1, 3))
    depth = float(rng.uniform(0.5, 1.1))
    start, per, frames = _reps(rng, count, (1.6, 2.4))
    t = frame_times(frames)
    tr = standing(frames, rng)
    down = sum(window(t, start + i * per, start + (i + 1) * per - 0.2, 0.4 * per) for i in range(count))
    tr.pelvis[:, 0] = 0.55 * depth * down
    tr.spine[:, 0] = 0.45 * depth * down
    tr.root[:, 2] -= 0.1 * depth * down
    tr.root[:, 1] -= 0.02 * depth * down
    for s in SIDES:
        tr.shoulder[s][:, 0] = 0.3 * depth * down
    params = {"count": count, "depth": round(depth, 3), "seconds": frames / 20}
    x = TIMES[count]
    deep = "deeply" if depth > 0.8 else "slightly"
    tmpl = ["{subj} bows {x}", "{subj} bows {deep}", "{subj} bends forward at the waist {x}",
            "{subj} takes a bow/NOUN" if count == 1 else "{subj} bows forward two times/time/NOUN",
            "{subj} leans forward politely/ADV and stands up again"]
    return FamilyClip(tr, params, make_captions(tmpl, {"x": x, "deep": deep}, rng, 3))

