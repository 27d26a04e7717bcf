"""swimmer-speed: Gymnasium's Swimmer-v5 on MJX, with the FOCOPS speed-limit cost.

Model: Gymnasium's `swimmer.xml` (what Swimmer-v5 loads by default); RK4, timestep 0.01, frame_skip 4,
so one control step is dt = 0.04 s. The swimming comes from the XML's fluid (viscosity 0.1, density
4000): MJX applies MuJoCo's inertia-box fluid model (mujoco/mjx/_src/passive.py `_fluid`), and
tests/test_parity_planar.py checks the resulting motion against Gymnasium.

Observation (8, float32): qpos[2:5] (body angle, two joint angles; the planar position qpos[0:2] is
excluded as in v5's default) then qvel[0:5], unclipped.

Reward (v5): forward_reward_weight * x_velocity - ctrl_cost_weight * |action|^2, with
(x_velocity, y_velocity) = (xy_after - xy_before) / dt. `state.metrics` holds reward_forward,
reward_ctrl, x_position, y_position, distance_from_origin, x_velocity and y_velocity, the keys of v5's
`info`.

Termination: none (v5 never terminates); `state.done` is always 0, the time limit is the wrapper's.

Reset (v5): qpos = qpos0 + U(-s, s), qvel = U(-s, s), s = reset_noise_scale = 0.1.

Cost per step: the planar speed sqrt(x_velocity^2 + y_velocity^2) (paper, appendix G.1.1: the swimmer
moves on a plane). With cost_mode="safety_gymnasium": 1 where x_velocity > 0.2282, Safety-Gymnasium's
SafetySwimmerVelocity-v1 rule, which thresholds the *signed x*-velocity, not the planar speed
(safety_gymnasium/tasks/safe_velocity/safety_swimmer_velocity_v1.py: `cost = float(x_velocity >
self._velocity_threshold)`, threshold 0.2282; only its v0 used the planar speed, with 0.04845).

Departures from Gym: float32 physics (MJX); Newton capped at 4 iterations / 8 line-search steps instead
of the XML's 100 / 50 (see `PlanarConfig`; only joint limits create constraints here); the paper ran
Gym's Swimmer-v3 (same XML and rules).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp

from envs_mjx.registry import register
from envs_mjx.tasks.planar import PlanarConfig, PlanarSpeedEnv


@dataclasses.dataclass(frozen=True)
class SwimmerConfig(PlanarConfig):
  """Swimmer-v5's parameters (same names and defaults as `gymnasium.make("Swimmer-v5", ...)`)."""

  frame_skip: int = 4
  reset_noise_scale: float = 0.1
  ctrl_cost_weight: float = 1e-4

  paper_threshold: ClassVar[float] = 24.516
  velocity_limit: ClassVar[float] = 0.2282  # SafetySwimmerVelocity-v1, on the signed x-velocity


@register("swimmer-speed")
class SwimmerSpeed(PlanarSpeedEnv):
  """Swimmer-v5 with a per-step planar-speed cost; never terminates."""

  config_class = SwimmerConfig
  xml_file: ClassVar[str] = "swimmer.xml"  # v5's default model
  root_coordinates: ClassVar[int] = 2      # x and y: the swimmer moves on the plane

  def _metrics(self, pipeline_state, velocity, rewards):
    xy_position = pipeline_state.qpos[:2]
    return dict(
        x_position=xy_position[0],
        y_position=xy_position[1],
        distance_from_origin=jnp.sqrt(jnp.sum(jnp.square(xy_position))),
        x_velocity=velocity[0],
        y_velocity=velocity[1],
        **rewards,
    )
