"""Locomotion families: walk, jog, run, walk backwards, sidestep, turn in place, walk in a circle, crouch-walk,
spin, march in place. Speeds, cadences and duty factors follow typical human gait ranges."""
from __future__ import annotations

import numpy as np

from simdiff.data.library.body import PELVIS_REACH, SIDES
from simdiff.data.library.captions import make_captions
from simdiff.data.library.curves import frame_times, ramp, window
from simdiff.data.library.family import FamilyClip, family, frames_for
from simdiff.data.library.gait import Gait, GroundPath, locomote, straight_path


def _walk_cadence(speed: float) -> float:
    return speed / (0.35 + 0.22 * speed)  # step length grows with speed (about 0.64 m at 1.3 m/s)


def _walk_duty(speed: float) -> float:
    return 0.66 - 0.04 * speed  # faster walks spend less of the cycle on each foot


def _speed_word(speed: float, slow: float, fast: float, rng: np.random.Generator) -> str:
    if speed < slow:
        return str(rng.choice(["slowly", "slowly", "steadily"]))
    if speed > fast:
        return str(rng.choice(["quickly", "briskly", "fast"]))
    return ""


def _arm_style(tr, style: str) -> None:
    if style == "hands_on_hips":
        for s in SIDES:
            tr.shoulder[s][:, 0] = -0.25
            tr.shoulder[s][:, 1] = 0.55
            tr.shoulder[s][:, 2] = -0.6
            tr.elbow[s][:] = 1.7
    elif style == "arms_still":
        for s in SIDES:
            tr.shoulder[s][:, 0] *= 0.15
            tr.elbow[s][:] = 0.15


ARM_PHRASES = {"swing": "", "hands_on_hips": "with hands/hand/NOUN on the hips/hip/NOUN", "arms_still": "with the arms still at the sides/side/NOUN"}


def _straight(rng: np.random.Generator, name: str, speed: float, gait: Gait, direction: float, *, can_stop: bool) -> tuple:
    seconds = rng.uniform(3.0, 9.8)
    frames = frames_for(seconds)
    start = float(rng.uniform(0.3, 1.0)) if can_stop and rng.random() < 0.6 else None
    stop_at = float(frames / 20 - rng.uniform(1.4, 2.0)) if can_stop and rng.random() < 0.5 and seconds > 4 else None
    path = straight_path(frames, speed, direction=direction, start=start, stop_at=stop_at)
    tr = locomote(path, gait, stop=stop_at is not None)
    return tr, {"speed": round(speed, 3), "seconds": frames / 20, "start_still": start is not None, "stops": stop_at is not None}


@family("walk")
def walk(rng: np.random.Generator) -> FamilyClip:
    speed = float(rng.uniform(0.7, 1.6))
    style = str(rng.choice(["swing", "swing", "swing", "hands_on_hips", "arms_still"]))
    first = str(rng.choice(SIDES))
    gait = Gait(cadence=_walk_cadence(speed), duty=_walk_duty(speed), arm_swing=float(rng.uniform(0.2, 0.45)) * min(speed, 1.4),
                first=first)
    tr, params = _straight(rng, "walk", speed, gait, 0.0, can_stop=True)
    _arm_style(tr, style)
    params.update(arm_style=style, first_foot=first)
    adv = _speed_word(speed, 1.0, 1.45, rng)
    arms = ARM_PHRASES[style]
    t = [
        "{subj} walks forward {adv} " + arms,
        "{subj} walks straight forward " + arms,
        "{subj} is walking forward {adv}",
        "{subj} takes/take/VERB several steps/step/NOUN forward " + arms,
        "{subj} walks {adv} in a straight line/NOUN",
        "{subj} moves forward at a " + ("slow" if speed < 1.0 else "quick" if speed > 1.45 else "normal") + " pace",
    ]
    if params["stops"]:
        t.append("{subj} walks forward and then stops")
    return FamilyClip(tr, params, make_captions(t, {"adv": adv}, rng, 3))


@family("jog")
def jog(rng: np.random.Generator) -> FamilyClip:
    speed = float(rng.uniform(2.0, 2.8))
    gait = Gait(cadence=float(rng.uniform(2.6, 2.8)), duty=0.4, height=PELVIS_REACH - 0.07, lift=0.12, heel_lift=0.6,
                lean=0.1, arm_swing=0.5, elbow=1.4, bob=0.0, first=str(rng.choice(SIDES)))
    tr, params = _straight(rng, "jog", speed, gait, 0.0, can_stop=False)
    t = ["{subj} jogs forward", "{subj} is jogging forward {adv}", "{subj} jogs in a straight line/NOUN",
         "{subj} runs/run/VERB forward slowly", "{subj} jogs forward at a steady/ADJ pace"]
    return FamilyClip(tr, params, make_captions(t, {"adv": _speed_word(speed, 2.2, 2.6, rng)}, rng, 3))


@family("run")
def run(rng: np.random.Generator) -> FamilyClip:
    speed = float(rng.uniform(3.0, 4.0))
    gait = Gait(cadence=float(rng.uniform(2.9, 3.1)), duty=0.3, height=PELVIS_REACH - 0.09, lift=0.2, heel_lift=0.7,
                lean=0.18, arm_swing=0.75, elbow=1.5, bob=0.0, first=str(rng.choice(SIDES)))
    tr, params = _straight(rng, "run", speed, gait, 0.0, can_stop=False)
    t = ["{subj} runs forward", "{subj} runs forward {adv}", "{subj} is running forward", "{subj} sprints forward",
         "{subj} runs in a straight line/NOUN", "{subj} runs fast"]
    return FamilyClip(tr, params, make_captions(t, {"adv": _speed_word(speed, 3.3, 3.7, rng)}, rng, 3))


@family("walk_backwards")
def walk_backwards(rng: np.random.Generator) -> FamilyClip:
    speed = float(rng.uniform(0.5, 1.1))
    gait = Gait(cadence=_walk_cadence(speed) * 1.1, duty=0.65, lean=-0.02, arm_swing=0.15, first=str(rng.choice(SIDES)))
    tr, params = _straight(rng, "walk_backwards", speed, gait, np.pi, can_stop=True)
    t = ["{subj} walks backwards", "{subj} walks backward {adv}", "{subj} steps/step/VERB backwards several times",
         "{subj} is walking backwards", "{subj} moves backward"]
    return FamilyClip(tr, params, make_captions(t, {"adv": _speed_word(speed, 0.7, 0.95, rng)}, rng, 3))


@family("sidestep")
def sidestep(rng: np.random.Generator) -> FamilyClip:
    side = str(rng.choice(SIDES))
    speed = float(rng.uniform(0.35, 0.7))
    width = 0.15
    cadence = max(1.4, speed / (0.8 * width))  # short steps: the feet open and close, never cross
    gait = Gait(cadence=cadence, duty=0.62, width=width, arm_swing=0.05, twist=0.0, sway=0.0, lift=0.05)
    direction = np.pi / 2 if side == "left" else -np.pi / 2
    tr, params = _straight(rng, "sidestep", speed, gait, direction, can_stop=True)
    params["side"] = side
    t = ["{subj} sidesteps to the {side}", "{subj} walks sideways to the {side}", "{subj} steps/step/VERB sideways to the {side}",
         "{subj} shuffles to the {side}", "{subj} moves sideways towards the {side}"]
    return FamilyClip(tr, params, make_captions(t, {"side": side}, rng, 3))


@family("crouch_walk")
def crouch_walk(rng: np.random.Generator) -> FamilyClip:
    speed = float(rng.uniform(0.4, 0.9))
    drop = float(rng.uniform(0.18, 0.32))
    gait = Gait(cadence=_walk_cadence(speed) * 1.1, height=PELVIS_REACH - drop, lean=0.2 + drop, bob=0.01,
                arm_swing=0.15, elbow=0.7, lift=0.08)
    tr, params = _straight(rng, "crouch_walk", speed, gait, 0.0, can_stop=True)
    params["crouch"] = round(drop, 3)
    t = ["{subj} walks forward crouched/crouch/VERB low", "{subj} crouches and walks forward {adv}",
         "{subj} sneaks/sneak/VERB forward in a crouch", "{subj} walks forward bent over",
         "{subj} moves forward while crouching"]
    return FamilyClip(tr, params, make_captions(t, {"adv": _speed_word(speed, 0.6, 0.8, rng)}, rng, 3))


def _turning(frames: int, total: float, start: float, duration: float) -> GroundPath:
    t = frame_times(frames)
    yaw = total * ramp(t, start, start + duration)
    active = window(t, start - 0.1, start + duration + 0.1, 0.15)
    return GroundPath(xz=np.zeros((frames, 2)), yaw=yaw, active=active)


@family("turn_in_place")
def turn_in_place(rng: np.random.Generator) -> FamilyClip:
    degrees = int(rng.choice([90, 180]))
    side = str(rng.choice(SIDES))
    duration = degrees / 90 * float(rng.uniform(0.8, 1.3))
    start = float(rng.uniform(0.4, 1.2))
    frames = frames_for(start + duration + rng.uniform(1.0, 2.5))
    angle = np.radians(degrees) * (1 if side == "left" else -1)
    tr = locomote(_turning(frames, angle, start, duration), Gait(cadence=1.8, arm_swing=0.05, twist=0.0, lift=0.05,
                                                                  first=side), stop=True)
    params = {"degrees": degrees, "side": side, "seconds": frames / 20}
    word = {90: "ninety", 180: "180"}[degrees]
    t = ["{subj} turns to the {side}", "{subj} turns around" if degrees == 180 else "{subj} turns {word} degrees to the {side}",
         "{subj} turns {word} degrees to the {side} in place", "{subj} stands and turns {side}/ADV",
         "{subj} rotates {word} degrees to the {side}"]
    return FamilyClip(tr, params, make_captions(t, {"side": side, "word": word}, rng, 3))


@family("spin")
def spin(rng: np.random.Generator) -> FamilyClip:
    turns = int(rng.choice([1, 1, 2]))
    side = str(rng.choice(SIDES))
    duration = turns * float(rng.uniform(1.1, 1.6))
    start = float(rng.uniform(0.4, 1.0))
    frames = frames_for(start + duration + rng.uniform(0.8, 2.0))
    angle = 2 * np.pi * turns * (1 if side == "left" else -1)
    tr = locomote(_turning(frames, angle, start, duration), Gait(cadence=2.6, arm_swing=0.0, twist=0.0, lift=0.06,
                                                                  first=side), stop=True)
    t_ = frame_times(frames)
    lift = window(t_, start, start + duration, 0.3)
    for s in SIDES:
        tr.shoulder[s][:, 1] += 0.9 * lift
        tr.elbow[s][:] += 0.5 * lift
    params = {"turns": turns, "side": side, "seconds": frames / 20}
    dirw = "counterclockwise" if side == "left" else "clockwise"
    n = "once" if turns == 1 else "twice"
    t = ["{subj} spins around {n}", "{subj} spins {dirw}", "{subj} turns a full circle/NOUN " + ("" if turns == 1 else "twice"),
         "{subj} spins around in place", "{subj} does a full turn/NOUN to the {side}" if turns == 1 else "{subj} spins around two times"]
    return FamilyClip(tr, params, make_captions(t, {"n": n, "dirw": dirw, "side": side}, rng, 3))


@family("walk_circle")
def walk_circle(rng: np.random.Generator) -> FamilyClip:
    radius = float(rng.uniform(1.0, 2.5))
    side = str(rng.choice(SIDES))  # the circle's centre is on this side
    speed = float(rng.uniform(0.8, 1.3))
    frames = frames_for(rng.uniform(5.0, 9.8))
    t = frame_times(frames)
    start = float(rng.uniform(0.3, 0.8))
    path0 = straight_path(frames, speed, start=start)
    dist = path0.xz[:, 1]
    sign = 1.0 if side == "left" else -1.0
    theta = sign * dist / radius
    xz = np.stack([sign * radius * (1 - np.cos(theta)), radius * np.sin(np.abs(theta))], -1)
    path = GroundPath(xz=xz, yaw=theta, active=path0.active)
    gait = Gait(cadence=_walk_cadence(speed), duty=_walk_duty(speed), arm_swing=0.3)
    tr = locomote(path, gait)
    laps = dist[-1] / (2 * np.pi * radius)
    params = {"radius": round(radius, 3), "side": side, "speed": round(speed, 3), "laps": round(float(laps), 2), "seconds": frames / 20}
    dirw = "counterclockwise" if side == "left" else "clockwise"
    size = "small" if radius < 1.6 else "large"
    tmpl = ["{subj} walks in a circle/NOUN", "{subj} walks in a {size} circle/NOUN {dirw}", "{subj} walks around in a circle/NOUN",
            "{subj} walks {dirw} in a circle/NOUN", "{subj} circles to the {side} while walking"]
    return FamilyClip(tr, params, make_captions(tmpl, {"dirw": dirw, "size": size, "side": side}, rng, 3))


@family("march")
def march(rng: np.random.Generator) -> FamilyClip:
    steps = int(rng.integers(6, 17))
    cadence = float(rng.uniform(1.6, 2.2))
    start = float(rng.uniform(0.3, 0.8))
    frames = frames_for(start + steps / cadence + rng.uniform(0.8, 1.5))
    t = frame_times(frames)
    active = window(t, start, start + steps / cadence, 0.1)
    path = GroundPath(xz=np.zeros((frames, 2)), yaw=np.zeros(frames), active=active)
    high = float(rng.uniform(0.2, 0.35))
    tr = locomote(path, Gait(cadence=cadence, duty=0.55, lift=high, arm_swing=0.6, elbow=1.3, twist=0.0, bob=0.01,
                             heel_lift=0.7, first=str(rng.choice(SIDES))), stop=True)
    params = {"steps": steps, "knee_lift": round(high, 3), "seconds": frames / 20}
    tmpl = ["{subj} marches in place", "{subj} marches on the spot/NOUN lifting the knees high/ADV",
            "{subj} is marching in place", "{subj} lifts the knees high/ADV in place",
            "{subj} walks in place with high knees/knee/NOUN"]
    return FamilyClip(tr, params, make_captions(tmpl, {}, rng, 3))
