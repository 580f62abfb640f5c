"""Tracking controller with no learned policy: PD servos plus predictive-sampling MPC over PD-target offsets.

Every actuator is a position servo whose target is the reference hinge angle plus a feed-forward and a planned
offset: ``ctrl = q_ref + (kv/kp) qdot_ref + tau_ff / kp + offset(t)``. The velocity term makes the servo track
the reference velocity; tau_ff is the reference's inverse dynamics with the stance feet carrying the body
(:func:`inverse_dynamics_torques`, under the environment's gravity, so it scales with g). ``offset(t)`` is a piecewise-linear spline with
a few knots over the planning horizon, chosen by predictive sampling (MJPC's "Sampling" planner): roll out K
candidates with ``mujoco.rollout`` on a thread pool (the previous plan shifted, zero, and K-2 Gaussian
perturbations of it), combine them MPPI-style (or keep the cheapest), execute ``replan`` seconds with
``mj_step``, repeat. Everything is deterministic given the seed of the noise.

Costs per planned step (weights in :class:`CostWeights`): joint centroid vs reference horizontally; its height;
each joint relative to the centroid; torso direction; centre of mass relative to the stance feet (balance,
independent of global drift); CoM velocity; stance-foot position and slip; effort; a fall penalty. The reference is
an Earth recording in still air, so the targets are what it becomes in the environment: in flight a ballistic
arc under the asked-for gravity from the recorded take-off velocity (:func:`flight_targets`), shifted by the free
drift the wind gives an airborne body (:func:`wind_drift`), and a lean into the wind while standing. Gravity and
wind stay visible because no term pins the root to the recording and there is no residual force unless the capped
assist is switched on (off by default, its impulse always reported).
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
from typing import Any, Callable, Iterator

import mujoco
import mujoco.rollout
import numpy as np
from scipy.ndimage import gaussian_filter1d

from simdiff.physics.environment import Environment
from simdiff.physics.humanoid import Humanoid
from simdiff.physics.retarget import Reference
from simdiff.skeleton import FPS

log = logging.getLogger(__name__)

_TORSO = (0, 9)  # pelvis -> spine3


@dataclasses.dataclass(frozen=True)
class CostWeights:
    """Weights of the planner's cost terms (per planned step; distances in m, angles as chords ~ rad)."""

    centroid: float = 100.0
    centroid_low: float = 100.0
    flight: float = 100.0  # the same while the reference is airborne, against the gravity-adjusted arc
    pose: float = 100.0
    torso: float = 10.0
    heading: float = 0.0
    balance: float = 30.0
    com_velocity: float = 20.0
    stance_position: float = 5.0
    stance_slip: float = 2.0
    effort: float = 0.1
    fall: float = 100.0
    terminal: float = 5.0  # multiplier of the horizon's last step


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Planner settings. ``samples`` K rollouts of ``horizon`` s with ``knots`` spline knots, replanned every
    ``replan`` s; noise ``sigma_body`` rad on legs and torso and ``sigma_arms`` on arms, neck and collars."""

    samples: int = 24
    horizon: float = 0.5
    knots: int = 4
    replan: float = 1.0 / 30.0
    sigma_body: float = 0.1  # with the inverse-dynamics feed-forward the servos need less exploration
    sigma_wind: float = 0.2  # legs' sigma in a wind of WIND_FULL_NOISE or more (linear in between): see in_wind
    sigma_arms: float = 0.03
    sigma_spine: float | None = 0.05  # None: sigma_body
    update: str = "mppi"  # "best": execute the cheapest sample; "mppi": a cost-weighted average of the samples
    # mppi: weights exp(-(c - c_min) / (temperature * (c_median - c_min))). 0.1 averaged over 3 seeds of two walks,
    # the hop and the jump: global MPJPE 54 mm (0.02: 70, 0.05: 62, 0.2: 56; 0.5 lost the jump and the hop).
    temperature: float = 0.1
    temperature_wind: float = 0.02  # in a wind of WIND_FULL_NOISE or more: see in_wind
    noise: str = "full"  # "full": every actuator; "balance": a low-dimensional subspace of balance strategies
    velocity_feedforward: bool = True
    # "inverse": contact-aware inverse dynamics (inverse_dynamics_torques); "gravity": fixed-base gravity
    # compensation of the reference pose; "none". Measured (bench physics, 2026-12-14): "inverse" with
    # sigma_body 0.1 cut MPJPE on the walks from 82-130 mm to 47-69 mm over "gravity" with sigma_body 0.2.
    torque_feedforward: str = "inverse"
    cost_stride: int = 2  # evaluate costs every this many planning steps of the horizon
    plan_ratio: int = 1  # planning rollouts step this many simulation steps at once (cheaper, slightly wrong)
    threads: int = 2
    assist: float = 0.0  # cap of the root assist force as a fraction of body weight; 0 = strict physics
    weights: CostWeights = CostWeights()


MODES: dict[str, ControllerConfig] = {
    "quality": ControllerConfig(),
    "fast": ControllerConfig(samples=16),  # 1.5x cheaper; measured 9/9 up on the walk, jump and hop
}


@dataclasses.dataclass(frozen=True, eq=False)
class Rollout:
    """What the controller produced: body origins (T, 22, 3) per motion frame (MuJoCo frame) and diagnostics."""

    joints: np.ndarray
    pelvis_height: np.ndarray  # (T,)
    diverged: bool
    diverged_at: float | None  # seconds
    assist_impulse: float  # N·s, total |F| dt of the assist force
    replans: int


def _sensors_xml(humanoid: Humanoid) -> str:
    from simdiff.skeleton import JOINT_NAMES

    lines = [f'    <framepos objtype="xbody" objname="{n}"/>' for n in JOINT_NAMES]
    lines.append('    <subtreecom body="pelvis"/>')
    lines.append('    <subtreelinvel body="pelvis"/>')
    lines += [f'    <framelinvel objtype="xbody" objname="{JOINT_NAMES[i]}"/>' for i in (7, 10, 8, 11)]
    return "\n".join(["  <sensor>", *lines, "  </sensor>"])


def with_sensors(humanoid: Humanoid) -> mujoco.MjModel:
    """The humanoid's model plus the sensors the planner reads (22 body origins, CoM, CoM velocity, feet)."""
    xml = humanoid.xml.replace("</mujoco>", _sensors_xml(humanoid) + "\n</mujoco>")
    return mujoco.MjModel.from_xml_string(xml)


# sensordata layout of with_sensors
_POS = slice(0, 66)
_COM = slice(66, 69)
_COMVEL = slice(69, 72)
_FOOTVEL = slice(72, 84)


FEEDFORWARD_CAP = 0.5  # share of each torque limit the feed-forward may use (the planner keeps the rest)
TORQUE_FEEDFORWARDS = ("inverse", "gravity", "none")
ACCEL_SMOOTHING = 1.0  # frames: Gaussian sigma on the finite-difference accelerations (mocap jitter)
# Sampled rollouts per mujoco.rollout task. One each lets the pool's threads balance rollouts of uneven cost (those
# with more contacts); 6 (4 tasks on 2 threads) took 1.2x the wall for the same rollouts (python -m bench physics
# --rollout-chunks 6,1). The results do not depend on it.
ROLLOUT_CHUNK = 1
MOMENT_ARM = 0.1  # m: contact moments cost like forces at this lever arm (keeps the centre of pressure near the sole)


def _nominal_controls(humanoid: Humanoid, model: mujoco.MjModel, ref: Reference, cfg: ControllerConfig) -> np.ndarray:
    """(N, nu) servo targets that track the reference with the configured feed-forward terms."""
    ctrl = ref.hinge_qpos.copy()
    if cfg.velocity_feedforward:
        ctrl += ref.hinge_qvel * (humanoid.kv / humanoid.kp)
    if cfg.torque_feedforward not in TORQUE_FEEDFORWARDS:
        raise ValueError(f"ControllerConfig.torque_feedforward: expected one of {TORQUE_FEEDFORWARDS}, "
                         f"got {cfg.torque_feedforward!r}")
    if cfg.torque_feedforward != "none":
        torques = inverse_dynamics_torques if cfg.torque_feedforward == "inverse" else gravity_torques
        tau = torques(humanoid, model, ref)
        limit = model.actuator_forcerange[:, 1]
        tau = np.clip(tau, -FEEDFORWARD_CAP * limit, FEEDFORWARD_CAP * limit)
        spf = ref.steps_per_frame
        times = np.arange(ref.num_steps) / spf
        lo = np.minimum(times.astype(int), ref.num_frames - 1)
        hi = np.minimum(lo + 1, ref.num_frames - 1)
        frac = (times - lo)[:, None]
        ctrl += (tau[lo] * (1 - frac) + tau[hi] * frac) / humanoid.kp
    return ctrl


def gravity_torques(humanoid: Humanoid, model: mujoco.MjModel, ref: Reference) -> np.ndarray:
    """(T, nu) fixed-base gravity compensation of each reference pose (``qfrc_bias`` at zero velocity): every limb
    held up as if it hung from the pelvis. Kept for comparison with :func:`inverse_dynamics_torques`."""
    data = mujoco.MjData(model)
    tau = np.zeros((ref.num_frames, humanoid.nu))
    for t, q in enumerate(ref.qpos):
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        tau[t] = data.qfrc_bias[humanoid.actuator_dofs]
    return tau


def inverse_dynamics_torques(humanoid: Humanoid, model: mujoco.MjModel, ref: Reference,
                             fps: float = FPS) -> np.ndarray:
    """(T, nu) hinge torques that perform the reference with the stance feet carrying the body.

    ``mj_inverse`` without contacts gives the generalised force M qacc + bias for the reference's qpos, qvel and
    finite-difference qacc. Its six root rows no actuator can supply: the stance feet must, through contact
    wrenches ``f`` with ``J_root^T f = rhs_root``; the minimum-norm ``f`` (moments weighted by ``MOMENT_ARM``,
    two feet share the load) is removed from the hinge rows, ``tau = rhs_hinge - J_hinge^T f``. A stance knee
    then gets the torque that holds the body up, not the fixed-base torque that holds the shank (which points the
    other way). In flight nothing supports the root and the hinge rows are used as they are.
    """
    inv = mujoco.MjModel.from_xml_string(humanoid.xml)
    inv.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT.value
    data = mujoco.MjData(inv)
    qacc = gaussian_filter1d(np.gradient(ref.qvel, axis=0) * fps, ACCEL_SMOOTHING, axis=0, mode="nearest")
    feet = humanoid.body_ids[[7, 8]]  # the ankle bodies carry the box feet
    jacp, jacr = np.zeros((3, inv.nv)), np.zeros((3, inv.nv))
    scale = np.r_[np.ones(3), np.full(3, MOMENT_ARM)]  # wrench = scale * unknown: |M| / MOMENT_ARM costs like |F|
    tau = np.zeros((ref.num_frames, humanoid.nu))
    for t in range(ref.num_frames):
        data.qpos[:], data.qvel[:], data.qacc[:] = ref.qpos[t], ref.qvel[t], qacc[t]
        mujoco.mj_inverse(inv, data)
        rhs = data.qfrc_inverse.copy()
        down = [f for f, s in zip(feet, ref.stance[t]) if s]
        if down:
            jac = np.zeros((6 * len(down), inv.nv))
            for k, body in enumerate(down):
                point = data.xpos[body].copy()
                point[2] = 0.0  # on the floor below the ankle
                mujoco.mj_jac(inv, data, jacp, jacr, point, body)
                jac[6 * k: 6 * k + 3], jac[6 * k + 3: 6 * k + 6] = jacp, jacr
            jac *= np.tile(scale, len(down))[:, None]
            a = jac[:, :6].T  # (6, 6n): the root rows
            f = a.T @ np.linalg.solve(a @ a.T + 1e-6 * np.eye(6), rhs[:6])
            rhs -= jac.T @ f
        tau[t] = rhs[humanoid.actuator_dofs]
    return tau


def _noise_directions(model: mujoco.MjModel, cfg: ControllerConfig) -> np.ndarray:
    """(d, nu) directions the planner perturbs, already scaled by their sigma.

    "full": one per actuator (legs/torso ``sigma_body``, arms/neck/collars ``sigma_arms``). "balance": the
    strategies a person balances with: each hip (3 axes), knee and ankle (2 axes) on its own, the three spine
    joints bending together (2 axes), and each shoulder's swing (2 axes); 18 dimensions instead of 40.
    """
    names = [model.joint(model.actuator_trnid[a, 0]).name for a in range(model.nu)]
    index = {n: i for i, n in enumerate(names)}
    arms = np.array([any(k in n for k in ("shoulder", "elbow", "collar", "neck")) for n in names])
    spine = np.array([n.startswith("spine") for n in names])
    if cfg.noise == "full":
        sig_spine = cfg.sigma_body if cfg.sigma_spine is None else cfg.sigma_spine
        return np.diag(np.where(arms, cfg.sigma_arms, np.where(spine, sig_spine, cfg.sigma_body)))
    if cfg.noise != "balance":
        raise ValueError(f"ControllerConfig.noise: expected 'full' or 'balance', got {cfg.noise!r}")
    rows = []
    for side in ("left", "right"):
        for joint in ("hip_x", "hip_y", "hip_z", "knee_y", "ankle_x", "ankle_y"):
            row = np.zeros(model.nu)
            row[index[f"{side}_{joint}"]] = cfg.sigma_body
            rows.append(row)
        for joint in ("shoulder_x", "shoulder_y"):
            row = np.zeros(model.nu)
            row[index[f"{side}_{joint}"]] = cfg.sigma_arms
            rows.append(row)
    for axis in ("x", "y"):
        row = np.zeros(model.nu)
        for spine in ("spine1", "spine2", "spine3"):
            row[index[f"{spine}_{axis}"]] = cfg.sigma_body / np.sqrt(3.0)
        rows.append(row)
    return np.array(rows)


def flight_targets(ref: Reference, gravity: float, dt: float) -> np.ndarray:
    """(N,) height the joint centroid should have at each step: the reference's own, except in flight.

    A jump recorded on Earth is ballistic under Earth's gravity. Under another gravity the same push-off carries the
    centre of mass along ``z0 + v0 tau + g tau^2 / 2``: higher and longer on the Moon, lower under strong gravity.
    ``v0`` is the take-off velocity that best explains the recorded flight under the gravity it was performed in
    (``ref.flight_gravity``: Earth's, or the environment's when the projection retimed the flights; least squares,
    steadier than a finite difference at the detected take-off). The centroid target is the recorded centroid
    moved with that arc (the limbs keep their recorded motion about the centre of mass). Aiming at the recorded arc
    instead made the planner push harder under strong gravity to reach it, so the apex stopped following g.
    """
    z = ref.joints[..., 2].mean(axis=-1).copy()
    com = ref.com_sim[:, 2]
    air = ~ref.stance_sim.any(axis=-1)
    edges = np.flatnonzero(np.diff(np.r_[0, air.astype(np.int8), 0]))
    for start, stop in zip(edges[::2], edges[1::2]):  # each flight [start, stop)
        t0 = max(start - 1, 0)  # the last stance step: take-off
        tau = (np.arange(start, stop) - t0) * dt
        if not tau @ tau:  # a clip that starts in the air for one step: nothing to fit
            continue
        v0 = float(tau @ (com[start:stop] - com[t0] - 0.5 * ref.flight_gravity * tau ** 2) / (tau @ tau))
        z[start:stop] += com[t0] + v0 * tau + 0.5 * gravity * tau ** 2 - com[start:stop]
    return z


WIND_FULL_NOISE = 5.0  # N: total wind force at which the legs explore with ControllerConfig.sigma_wind


def in_wind(cfg: ControllerConfig, wind_force: float) -> ControllerConfig:
    """The planner settings for a total horizontal wind force (N): the calm-air ``sigma_body`` and
    ``temperature`` moved linearly to ``sigma_wind`` and ``temperature_wind`` as the force reaches
    ``WIND_FULL_NOISE``.

    Rejecting a steady push takes stepping and bracing strategies far from the recorded pose, found by wide
    exploration and kept by a greedy choice; calm tracking is more accurate with small noise averaged over many
    samples. Measured on the 9.2 s hop over 3 seeds (2026-12-14): in 10 N, sigma 0.1 fell in 7-9 of 9 runs and
    sigma 0.2 in 1 of 9; over the six winds of the benchmark, temperature 0.1 fell in 6 of 18 runs and 0.02 in 2.
    """
    share = min(1.0, abs(float(wind_force)) / WIND_FULL_NOISE)
    return dataclasses.replace(
        cfg, sigma_body=cfg.sigma_body + share * (cfg.sigma_wind - cfg.sigma_body),
        temperature=cfg.temperature + share * (cfg.temperature_wind - cfg.temperature))


MAX_LEAN = 0.1  # m: the most the balance target leans into the wind (beyond it a person would step)


def _clip_norm(v: np.ndarray, cap: float) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, cap / np.maximum(n, 1e-12))


def wind_drift(ref: Reference, force: np.ndarray, mass: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) horizontal displacement and velocity the wind adds to the reference: a free body in flight.

    While both feet are off the ground nothing but the wind acts horizontally, so the body drifts by
    ``F / m tau^2 / 2``; on landing the drift velocity is absorbed and the displacement is kept. The planner aims
    at the shifted reference (as :func:`flight_targets` does for gravity), so it neither fights the drift back
    nor pins the body on the recorded path. Standing, the wind is resisted by leaning (``MAX_LEAN``).
    """
    air = ~ref.stance_sim.any(axis=-1)
    shift, vel = np.zeros((len(air), 2)), np.zeros((len(air), 2))
    x, v = np.zeros(2), np.zeros(2)
    accel = np.asarray(force, dtype=np.float64)[:2] / mass
    for t in range(len(air)):
        v = v + accel * dt if air[t] else np.zeros(2)
        x = x + v * dt
        shift[t], vel[t] = x, v
    return shift, vel


class Tracker:
    """Runs the MPC loop for one reference under one environment. Not thread-safe; one per projection."""

    def __init__(self, humanoid: Humanoid, ref: Reference, env: Environment, wind_force: np.ndarray,
                 cfg: ControllerConfig, seed: int, progress: Callable[[int, int], Any] | None = None):
        self.h, self.ref, self.env = humanoid, ref, env
        self.progress = progress  # (simulation steps done, of the reference's), after each replan
        self.model = with_sensors(humanoid)
        self.rng = np.random.default_rng(seed)
        self.dt = env.timestep
        self.horizon = max(2, int(round(cfg.horizon / self.dt)))
        self.execute = max(1, int(round(cfg.replan / self.dt)))
        self.nominal = _nominal_controls(humanoid, self.model, ref, cfg)
        self.centroid_z = flight_targets(ref, env.gravity, self.dt)
        self.wind = np.zeros((self.model.nbody, 6))
        self.wind[self.model.body_mass > 0, :3] = wind_force
        self.wind[0] = 0.0
        total_wind = self.wind[:, :2].sum(axis=0)
        self.cfg = cfg = in_wind(cfg, float(np.linalg.norm(total_wind)))
        self.directions = _noise_directions(self.model, cfg)  # (d, nu): noise = z @ directions, z ~ N(0, 1)
        self.sigma = np.maximum(np.sqrt((self.directions ** 2).sum(axis=0)), 1e-3)  # per-actuator noise scale
        self.knot_times = np.linspace(0.0, self.horizon - 1, cfg.knots)
        self.basis = self._basis(np.arange(self.horizon))  # (H, knots) linear interpolation weights
        self.ratio = max(1, int(cfg.plan_ratio))
        self.plan_at = np.arange(0, self.horizon, self.ratio)  # simulation-step offsets of the planning steps
        self.plan_basis = self._basis(self.plan_at)
        self.plan_model = self.model
        if self.ratio > 1:
            self.plan_model = mujoco.MjModel.from_xml_string(humanoid.xml.replace("</mujoco>", _sensors_xml(humanoid) + "\n</mujoco>"))
            self.plan_model.opt.timestep = self.dt * self.ratio
        self.wind_shift, self.wind_vel = wind_drift(ref, total_wind, humanoid.mass, self.dt)
        lean = -total_wind * ref.com_sim[:, 2:3] / (humanoid.mass * abs(env.gravity))
        self.lean = _clip_norm(lean, MAX_LEAN)
        self.use_xfrc = bool(np.any(wind_force)) or cfg.assist > 0
        self.spec = mujoco.mjtState.mjSTATE_CTRL.value
        if self.use_xfrc:
            self.spec |= mujoco.mjtState.mjSTATE_XFRC_APPLIED.value
        self.nstate = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
        self.datas = [mujoco.MjData(self.plan_model) for _ in range(max(1, cfg.threads))]
        self.pool = mujoco.rollout.Rollout(nthread=cfg.threads if cfg.threads > 1 else 0)
        k = cfg.samples
        self.state_buf = np.empty((k, len(self.plan_at), self.nstate))
        self.sens_buf = np.empty((k, len(self.plan_at), self.model.nsensordata))
        self.weight = 1.0  # body weight in N, set in run()
        self.assist_impulse = 0.0

    def _basis(self, steps: np.ndarray) -> np.ndarray:
        """(len(steps), knots) weights of a piecewise-linear spline through the knots (flat beyond the last)."""
        steps = np.clip(steps, 0.0, self.knot_times[-1])
        idx = np.clip(np.searchsorted(self.knot_times, steps, side="right") - 1, 0, len(self.knot_times) - 2)
        span = self.knot_times[idx + 1] - self.knot_times[idx]
        frac = (steps - self.knot_times[idx]) / span
        basis = np.zeros((len(steps), len(self.knot_times)))
        basis[np.arange(len(steps)), idx] = 1 - frac
        basis[np.arange(len(steps)), idx + 1] = frac
        return basis

    def _window(self, values: np.ndarray, n0: int) -> np.ndarray:
        idx = np.minimum(np.arange(n0, n0 + self.horizon), len(values) - 1)
        return values[idx]

    def _costs(self, sens: np.ndarray, n0: int, offsets: np.ndarray) -> np.ndarray:
        w, ref, stride = self.cfg.weights, self.ref, self.cfg.cost_stride
        steps = np.arange(0, len(self.plan_at), stride)
        steps[-1] = len(self.plan_at) - 1
        times = np.minimum(n0 + self.plan_at[steps], ref.num_steps - 1)
        s = sens[:, steps]  # (K, S, nsens)
        pos = s[..., _POS].reshape(s.shape[0], len(steps), 22, 3)
        rpos = ref.joints[times]  # (S, 22, 3)
        cen, rcen = pos.mean(axis=2), rpos.mean(axis=1)
        d_cen = cen - rcen
        d_cen[..., :2] -= self.wind_shift[times]
        d_cen[..., 2] = cen[..., 2] - self.centroid_z[times]
        stance = ref.stance_sim[times].astype(float)  # (S, 2)
        n_st = stance.sum(axis=-1)  # (S,)
        has = n_st > 0
        cost = w.centroid * np.linalg.norm(d_cen[..., :2], axis=-1)
        # Vertical: in flight against the arc the take-off gives under this gravity (flight_targets), so the
        # planner reproduces the push-off, not the recorded height.
        cost += np.where(has, w.centroid_low, w.flight) * np.abs(d_cen[..., 2])
        rel = (pos - cen[:, :, None]) - (rpos - rcen[:, None])
        cost += w.pose * np.linalg.norm(rel, axis=-1).mean(axis=-1)
        torso = pos[:, :, _TORSO[1]] - pos[:, :, _TORSO[0]]
        rtorso = rpos[:, _TORSO[1]] - rpos[:, _TORSO[0]]
        torso /= np.linalg.norm(torso, axis=-1, keepdims=True) + 1e-9
        rtorso /= np.linalg.norm(rtorso, axis=-1, keepdims=True) + 1e-9
        cost += w.torso * np.linalg.norm(torso - rtorso, axis=-1)  # chord ~ angle (rad) for small tilts
        if w.heading:
            across = (pos[:, :, 1] - pos[:, :, 2] + pos[:, :, 16] - pos[:, :, 17])[..., :2]
            racross = (rpos[:, 1] - rpos[:, 2] + rpos[:, 16] - rpos[:, 17])[..., :2]
            across /= np.linalg.norm(across, axis=-1, keepdims=True) + 1e-9
            racross /= np.linalg.norm(racross, axis=-1, keepdims=True) + 1e-9
            cost += w.heading * np.linalg.norm(across - racross, axis=-1)
        feet = pos[:, :, [10, 11], :2]  # (K, S, 2, 2)
        rfeet = rpos[:, [10, 11], :2] + self.wind_shift[times, None]
        sup = (feet * stance[None, :, :, None]).sum(axis=2) / np.maximum(n_st, 1)[None, :, None]
        rsup = (rfeet * stance[:, :, None]).sum(axis=1) / np.maximum(n_st, 1)[:, None]
        com = s[..., _COM]
        bal = (com[..., :2] - sup) - (ref.com_sim[times, :2] + self.wind_shift[times] + self.lean[times] - rsup)
        cost += w.balance * np.linalg.norm(bal, axis=-1) * has
        cost += w.com_velocity * np.linalg.norm(s[..., _COMVEL][..., :2] - ref.com_vel_sim[times, :2]
                                                 - self.wind_vel[times], axis=-1)
        foot_err = np.linalg.norm(feet - rfeet, axis=-1)  # (K, S, 2)
        cost += w.stance_position * (foot_err * stance).sum(axis=-1)
        vel = s[..., _FOOTVEL].reshape(s.shape[0], len(steps), 4, 3)[..., :2]
        slip = np.linalg.norm(vel, axis=-1).reshape(s.shape[0], len(steps), 2, 2).mean(axis=-1)
        cost += w.stance_slip * (slip * stance).sum(axis=-1)
        low = pos[:, :, 0, 2] < 0.6 * rpos[:, 0, 2]
        cost += w.fall * low
        per_step = cost
        per_step[:, -1] *= w.terminal
        total = per_step.sum(axis=1) / (len(steps) + w.terminal - 1)
        total += w.effort * np.mean((offsets / self.sigma) ** 2, axis=(1, 2))
        return total

    def _assist(self, data: mujoco.MjData, n0: int) -> np.ndarray:
        """Constant root force for the next plan: PD on the pelvis toward the reference, capped (0 when off)."""
        if self.cfg.assist <= 0:
            return np.zeros(3)
        ref_p = self.ref.joints[min(n0, self.ref.num_steps - 1), 0]
        force = 800.0 * (ref_p - data.qpos[:3]) - 80.0 * data.qvel[:3]
        cap = self.cfg.assist * self.weight
        norm = np.linalg.norm(force)
        return force * (cap / norm) if norm > cap else force

    def _average(self, costs: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """MPPI: the samples' knots weighted by exp(-(c - c_min) / (T (c_median - c_min)))."""
        finite = np.isfinite(costs)
        c = costs[finite]
        scale = self.cfg.temperature * max(float(np.median(c) - c.min()), 1e-9)
        w = np.exp(-(c - c.min()) / scale)
        return np.einsum("b,bku->ku", w / w.sum(), offsets[finite])

    def _execute(self, data: mujoco.MjData, state: np.ndarray, plan: np.ndarray, n0: int, execute: int,
                 ctrl: np.ndarray, sens_out: np.ndarray) -> tuple[np.ndarray, bool]:
        """Step the averaged plan ``execute`` steps from ``state``; sensors land in ``sens_out``."""
        model, full = self.model, mujoco.mjtState.mjSTATE_FULLPHYSICS.value
        mujoco.mj_setState(model, data, state, full)
        nominal = self._window(self.nominal, n0)
        offsets = self.basis @ plan
        if self.use_xfrc:
            data.xfrc_applied[:] = ctrl[0, 0, model.nu:].reshape(model.nbody, 6)
        t_expected = data.time + execute * self.dt
        for i in range(execute):
            data.ctrl[:] = nominal[i] + offsets[i]
            mujoco.mj_step(model, data)
            sens_out[n0 + i] = data.sensordata
        data.xfrc_applied[:] = 0.0
        out = np.empty(self.nstate)
        mujoco.mj_getState(model, data, out, full)
        return out, bool(np.isfinite(out).all() and abs(data.time - t_expected) < 1e-6)

    def run(self) -> Rollout:
        model, ref, cfg = self.model, self.ref, self.cfg
        data = mujoco.MjData(model)
        data.qpos[:] = ref.qpos[0]
        data.qvel[:] = ref.qvel[0]
        mujoco.mj_forward(model, data)
        self.weight = self.h.mass * abs(self.env.gravity)
        state = np.empty(self.nstate)
        mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
        last = ref.num_steps - 1
        sens_out = np.zeros((ref.num_steps, model.nsensordata))
        best_knots = np.zeros((cfg.knots, model.nu))
        try:
            return self._loop(model, data, state, sens_out, best_knots, last)
        finally:  # also when progress() raised: the rollout threads must not outlive the projection
            self.pool.close()

    def _loop(self, model, data, state, sens_out, best_knots, last) -> Rollout:
        ref, cfg = self.ref, self.cfg
        n0, replans, diverged_at = 0, 0, None
        k = cfg.samples
        while n0 < last:
            execute = min(self.execute, last - n0)
            noise = self.rng.standard_normal((k, cfg.knots, len(self.directions))) @ self.directions
            offsets = np.broadcast_to(best_knots, (k, cfg.knots, model.nu)).copy()
            offsets[2:] += noise[2:]
            offsets[1] = 0.0
            ctrl = (self._window(self.nominal, n0)[self.plan_at][None]
                    + np.einsum("hk,bku->bhu", self.plan_basis, offsets))
            if self.use_xfrc:
                mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
                wrench = self.wind.copy()
                assist = self._assist(data, n0)
                wrench[self.h.body_ids[0], :3] += assist
                self.assist_impulse += float(np.linalg.norm(assist)) * execute * self.dt
                xfrc = np.broadcast_to(wrench.reshape(-1), (k, len(self.plan_at), wrench.size))
                ctrl = np.concatenate([ctrl, xfrc], axis=-1)
            self.pool.rollout([self.plan_model] * k, self.datas, np.broadcast_to(state, (k, self.nstate)).copy(),
                              np.ascontiguousarray(ctrl), control_spec=self.spec, skip_checks=True,
                              nstep=len(self.plan_at), state=self.state_buf, sensordata=self.sens_buf,
                              initial_warmstart=None, chunk_size=ROLLOUT_CHUNK)
            costs = self._costs(self.sens_buf, n0, offsets)
            # MuJoCo resets a diverged rollout (time jumps back) and NaN poisons the state: both disqualify.
            t_end = self.state_buf[:, -1, 0]
            t_want = state[0] + len(self.plan_at) * self.ratio * self.dt
            bad = ~np.isfinite(self.state_buf.sum(axis=(1, 2))) | (np.abs(t_end - t_want) > 1e-6)
            costs[bad | ~np.isfinite(costs)] = np.inf
            best = int(np.argmin(costs))
            replans += 1
            if not np.isfinite(costs[best]):
                diverged_at = n0 * self.dt
                log.warning("simulation diverged at %.2f s in every sampled rollout", diverged_at)
                break
            if cfg.update == "mppi" or self.ratio > 1:
                plan = self._average(costs, offsets) if cfg.update == "mppi" else offsets[best]
                state, ok = self._execute(data, state, plan, n0, execute, ctrl, sens_out)
                if not ok:
                    diverged_at = n0 * self.dt
                    log.warning("simulation diverged at %.2f s", diverged_at)
                    break
            else:
                plan = offsets[best]
                sens_out[n0:n0 + execute] = self.sens_buf[best, :execute]
                state = self.state_buf[best, execute - 1].copy()
            # Warm start: the executed spline, shifted by what was executed.
            best_knots = self._basis(self.knot_times + execute) @ plan
            n0 += execute
            if self.progress is not None:
                self.progress(n0, last)
        if diverged_at is not None:  # hold the last good pose so the output stays finite
            sens_out[n0:] = sens_out[n0 - 1] if n0 > 0 else self.sens_buf[0, 0]
        else:
            mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
            mujoco.mj_forward(model, data)
            sens_out[last] = data.sensordata
        frames = sens_out[:: ref.steps_per_frame, _POS].reshape(-1, 22, 3)
        return Rollout(joints=frames, pelvis_height=frames[:, 0, 2].copy(), diverged=diverged_at is not None,
                       diverged_at=diverged_at, assist_impulse=self.assist_impulse, replans=replans)


_warning_lock = threading.Lock()
_warning_users = 0
_previous_warning_handler = None


def _log_engine_warning(message: str) -> None:
    log.debug("MuJoCo: %s", message)


@contextlib.contextmanager
def engine_warnings_logged() -> Iterator[None]:
    """Route MuJoCo's warnings to this module's logger (DEBUG) instead of stderr and ./MUJOCO_LOG.TXT.

    Sampled rollouts that blow up are part of predictive sampling: MuJoCo warns and resets them, the planner gives
    them infinite cost, and a divergence of the executed rollout is reported in the Projection's ``reason``. Left
    alone, MuJoCo prints every such warning and appends it to MUJOCO_LOG.TXT in the caller's working directory
    (a hot folder's daemon, a user's project). Process-wide while any tracker runs; the handler found before is
    restored when the last one ends.
    """
    global _warning_users, _previous_warning_handler
    with _warning_lock:
        if _warning_users == 0:
            _previous_warning_handler = mujoco.get_mju_user_warning()
            mujoco.set_mju_user_warning(_log_engine_warning)
        _warning_users += 1
    try:
        yield
    finally:
        with _warning_lock:
            _warning_users -= 1
            if _warning_users == 0:
                mujoco.set_mju_user_warning(_previous_warning_handler)
                _previous_warning_handler = None


def track(humanoid: Humanoid, ref: Reference, env: Environment, wind_force: np.ndarray,
          cfg: ControllerConfig, seed: int = 0, progress: Callable[[int, int], Any] | None = None) -> Rollout:
    """Simulate the humanoid tracking ``ref`` under ``env``; see the module docstring. ``progress(done, total)``
    (simulation steps) after each replan; an exception it raises stops the rollout and propagates."""
    with engine_warnings_logged():
        return Tracker(humanoid, ref, env, wind_force, cfg, seed, progress).run()
