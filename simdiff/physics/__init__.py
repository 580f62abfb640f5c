"""Physics projection P_phi(tau): track a kinematic motion with a simulated humanoid in MuJoCo under gravity/wind.

Public API: :class:`Environment` (validated physical parameters), :func:`project` (motion -> :class:`Projection`).
Modules: ``frames`` (the one HumanML3D Y-up <-> MuJoCo Z-up conversion), ``environment``, ``wind`` (how wind
becomes forces), ``humanoid`` (MJCF built per motion), ``retarget`` (floor fit + IK), ``retime`` (flights as long
as a weaker gravity makes them; opt-in), ``controller`` (PD servos + predictive-sampling MPC), ``projection``,
``filmstrip`` (headless pictures). See docs/physics.md.
"""
from __future__ import annotations

from simdiff.physics.controller import MODES, ControllerConfig, CostWeights
from simdiff.physics.environment import Environment
from simdiff.physics.projection import Projection, project

__all__ = ["Environment", "Projection", "project", "ControllerConfig", "CostWeights", "MODES"]
