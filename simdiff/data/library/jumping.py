"""Jumping families: jump in place, jump forward, broad jump, hop on one leg, skip, jumping jacks.

Every flight is ballistic under Earth gravity: its duration sets the apex (h = g T^2 / 8 for a level jump).
"""
from __future__ import annotations

import numpy as np

from simdiff.data.library.body import SIDES, TOE_REST_XZ
from simdiff.data.library.captions import COUNT_WORDS, TIMES, make_captions
from simdiff.data.library.curves import frame_times, window
from simdiff.data.library.family import FamilyClip, family, frames_for, other, stance_plants
from simdiff.data.library.jumps import Contact, JumpPlan, jump_tracks


def _series(rng: np.random.Generator, count: int, step: float, flight: tuple[float, float], depth: float,
            stance: tuple[float, float], lean: float, width: float = 0.0) -> tuple[JumpPlan, int]:
    """``count`` two-footed jumps, each ``step`` m forward; returns the plan and the clip length."""
    t = float(rng.uniform(0.4, 0.9))
    contacts = []
    z = 0.0
    for i in range(count + 1):
        dur = float(rng.uniform(*stance)) if 0 < i < count else float(rng.uniform(0.5, 0.8))
        start, end = (0.0, t + dur) if i == 0 else (t, t + dur)
        contacts.append(Contact(start, end, stance_plants(width, center=(0.0, z)), (0.0, z), depth=depth, lean=lean))
        t = end + float(rng.uniform(*flight))
        z += step
    last = contacts[-1]
    seconds = last.start + rng.uniform(1.0, 1.8)
    return JumpPlan(tuple(contacts), tuck=0.12 + 0.1 * depth), frames_for(seconds)


@family("jump_in_place")
def jump_in_place(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(1, 5))
    plan, frames = _series(rng, count, 0.0, (0.35, 0.55), float(rng.uniform(0.1, 0.2)), (0.35, 0.6), 0.0)
    params = {"count": count, "seconds": frames / 20}
    n, x = COUNT_WORDS[count], TIMES[count]
    t = ["{subj} jumps up and down {x}", "{subj} jumps in place {x}", "{subj} jumps straight up {x}",
         "{subj} does {n} jumps/jump/NOUN in place" if count > 1 else "{subj} does a jump/NOUN in place",
         "{subj} jumps {x} on the spot/NOUN", "{subj} hops/hop/VERB up and down with both feet {x}"]
    return FamilyClip(jump_tracks(frames, plan), params, make_captions(t, {"n": n, "x": x}, rng, 3))


@family("jump_forward")
def jump_forward(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(1, 4))
    step = float(rng.uniform(0.35, 0.8))
    plan, frames = _series(rng, count, step, (0.4, 0.55), float(rng.uniform(0.12, 0.22)), (0.4, 0.7), 0.1)
    params = {"count": count, "distance": round(step, 3), "seconds": frames / 20}
    n, x = COUNT_WORDS[count], TIMES[count]
    t = ["{subj} jumps forward {x}", "{subj} jumps forward with both feet {x}", "{subj} leaps forward {x}",
         "{subj} does {n} jumps/jump/NOUN forward" if count > 1 else "{subj} does a jump/NOUN forward",
         "{subj} hops/hop/VERB forward {x}"]
    return FamilyClip(jump_tracks(frames, plan), params, make_captions(t, {"n": n, "x": x}, rng, 3))


@family("broad_jump")
def broad_jump(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(1, 3))
    step = float(rng.uniform(1.0, 1.6))
    plan, frames = _series(rng, count, step, (0.45, 0.55), float(rng.uniform(0.25, 0.33)), (0.8, 1.1), 0.22)
    params = {"count": count, "distance": round(step, 3), "seconds": frames / 20}
    n, x = COUNT_WORDS[count], TIMES[count]
    t = ["{subj} does a long/ADJ jump/NOUN forward" if count == 1 else "{subj} does {n} long/ADJ jumps/jump/NOUN",
         "{subj} swings the arms and jumps far/ADV forward {x}", "{subj} performs a broad/ADJ jump/NOUN" if count == 1
         else "{subj} performs {n} broad/ADJ jumps/jump/NOUN", "{subj} leaps forward as far/ADV as possible/ADJ {x}",
         "{subj} crouches and jumps a long/ADJ distance forward {x}"]
    tr = jump_tracks(frames, plan)
    for s in SIDES:
        tr.shoulder[s][:, 0] *= 1.4
    return FamilyClip(tr, params, make_captions(t, {"n": n, "x": x}, rng, 3))


@family("jumping_jacks")
def jumping_jacks(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(3, 9))
    t0 = float(rng.uniform(0.4, 0.8))
    contacts = [Contact(0.0, t0, stance_plants(), (0.0, 0.0), depth=0.05)]
    t = t0
    for i in range(2 * count):
        t += 0.3
        wide = i % 2 == 0
        contacts.append(Contact(t, t + 0.22 if i < 2 * count - 1 else t + 0.6, stance_plants(0.22 if wide else 0.0),
                                (0.0, 0.0), depth=0.06))
        t = contacts[-1].end
    frames = frames_for(t + rng.uniform(0.6, 1.2))
    tr = jump_tracks(frames, JumpPlan(tuple(contacts), tuck=0.06))
    tt = frame_times(frames)
    open_ = np.zeros(frames)
    for i, c in enumerate(contacts[1:]):  # arms overhead while the feet are apart
        if i % 2 == 0:
            open_ += window(tt, c.start - 0.3, c.end + 0.3, 0.28)
    for s in SIDES:
        tr.shoulder[s][:, 0] = 0.0
        tr.shoulder[s][:, 1] = 0.15 + 2.6 * np.clip(open_, 0, 1)
        tr.elbow[s][:] = 0.2
    params = {"count": count, "seconds": frames / 20}
    n = COUNT_WORDS[count]
    tmpl = ["{subj} does {n} jumping/jump/VERB jacks/jack/NOUN", "{subj} does jumping/jump/VERB jacks/jack/NOUN",
            "{subj} jumps spreading the arms and legs {n} times/time/NOUN",
            "{subj} performs jumping/jump/VERB jacks/jack/NOUN in place",
            "{subj} jumps with legs apart and arms overhead repeatedly"]
    return FamilyClip(tr, params, make_captions(tmpl, {"n": n}, rng, 3))


@family("hop")
def hop(rng: np.random.Generator) -> FamilyClip:
    side = str(rng.choice(SIDES))
    count = int(rng.integers(2, 7))
    step = float(rng.choice([0.0, rng.uniform(0.15, 0.35)]))
    sign = 1.0 if side == "left" else -1.0
    plants = stance_plants()
    t = float(rng.uniform(0.8, 1.2))
    contacts = [Contact(0.0, t, plants, (0.0, 0.0), depth=0.05)]
    z = 0.0
    for i in range(count):
        t += float(rng.uniform(0.28, 0.38))
        z += step
        foot = {side: (plants[side][0], plants[side][1] + z, plants[side][2])}
        contacts.append(Contact(t, t + float(rng.uniform(0.25, 0.35)), foot, (sign * TOE_REST_XZ[0] * 0.8, z), depth=0.1,
                                lean=0.05 if step else 0.0))
        t = contacts[-1].end
    last = contacts[-1]
    contacts[-1] = Contact(last.start, last.start + 0.8, last.plants, last.pelvis_xz, depth=last.depth)
    t = contacts[-1].end
    contacts.append(Contact(t, t + 0.7, {**last.plants, other(side): (plants[other(side)][0], plants[other(side)][1] + z,
                                                                      plants[other(side)][2])}, (0.0, z), depth=0.03))
    hold = {other(side): (-sign * TOE_REST_XZ[0], -0.62, -0.18)}
    frames = frames_for(t + 0.7 + rng.uniform(0.5, 1.0))
    tr = jump_tracks(frames, JumpPlan(tuple(contacts), tuck=0.05, hold=hold))
    params = {"side": side, "count": count, "step": round(step, 3), "seconds": frames / 20}
    x = TIMES.get(count, f"{COUNT_WORDS[count]} times")
    where = "forward" if step else "in place"
    tmpl = ["{subj} hops on the {side} leg {x}", "{subj} hops {where} on the {side} foot",
            "{subj} stands on the {side} leg and hops {x}", "{subj} lifts the {oside} leg and hops on the {side} one/NOUN",
            "{subj} hops on one/NUM leg {where}"]
    return FamilyClip(tr, params, make_captions(tmpl, {"side": side, "oside": other(side), "x": x, "where": where}, rng, 3))


@family("skip")
def skip(rng: np.random.Generator) -> FamilyClip:
    count = int(rng.integers(3, 8))  # skips (one step-hop each)
    step = float(rng.uniform(0.35, 0.55))
    side = str(rng.choice(SIDES))
    plants = stance_plants()
    t = float(rng.uniform(0.5, 0.9))
    contacts = [Contact(0.0, t, plants, (0.0, 0.0), depth=0.06)]
    z, foot = 0.0, side
    for i in range(count):
        for hop_i in range(2):  # step onto the foot, then hop on it
            t += 0.16 if hop_i else 0.1
            z += step * (0.6 if hop_i == 0 else 0.4)
            p = plants[foot]
            contacts.append(Contact(t, t + 0.2, {foot: (p[0], p[1] + z, p[2])}, (0.3 * p[0], z), depth=0.06, lean=0.06))
            t = contacts[-1].end
        foot = other(foot)
    contacts.append(Contact(t + 0.3, t + 1.0, stance_plants(center=(0.0, z + 0.2)), (0.0, z + 0.2), depth=0.06))
    frames = frames_for(t + 1.0 + rng.uniform(0.4, 1.0))
    tr = jump_tracks(frames, JumpPlan(tuple(contacts), tuck=0.25))
    params = {"count": count, "first_foot": side, "seconds": frames / 20}
    tmpl = ["{subj} skips forward", "{subj} skips forward happily/ADV", "{subj} is skipping forward",
            "{subj} skips in a straight line/NOUN", "{subj} does a few skips/skip/NOUN forward"]
    return FamilyClip(tr, params, make_captions(tmpl, {}, rng, 3))
