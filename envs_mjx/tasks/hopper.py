"""hopper-speed: Gymnasium's Hopper-v5 on MJX, with the FOCOPS speed-limit cost.

Model: Gymnasium's `hopper.xml` (what Hopper-v5 loads by default); RK4, timestep 0.002, frame_skip 4,
so one control step is dt = 0.008 s.

Observation (11, float32): qpos[1:6] (rootz, rooty, thigh, leg, foot; rootx is excluded as in v5's
default) then qvel[0:6] clipped to [-10, 10].

Reward (v5): forward_reward_weight * x_velocity + healthy_reward * is_healthy
             - ctrl_cost_weight * |action|^2, with x_velocity = (x_after - x_before) / dt.
Each term is in `state.metrics` (reward_forward, reward_ctrl, reward_survive) next to x_position,
z_distance_from_origin and x_velocity, the keys of v5's `info`.

Termination (v5): unhealthy, i.e. not all of: healthy_state_range[0] < (qpos[2:], unclipped qvel) <
healthy_state_range[1]; healthy_z_range[0] < z < healthy_z_range[1]; healthy_angle_range[0] < angle <
healthy_angle_range[1] (strict, as v5). `state.done` is termination only; the time limit is the wrapper's.

Reset (v5): qpos = qpos0 + U(-s, s), qvel = U(-s, s), s = reset_noise_scale = 5e-3.

Cost per step: |x_velocity| (paper, appendix G.1.1). With cost_mode="safety_gymnasium": 1 where
x_velocity > 0.7402, Safety-Gymnasium's SafetyHopperVelocity-v1 rule, which compares the *signed*
x-velocity (safety_gymnasium/tasks/safe_velocity/safety_hopper_velocity_v{0,1}.py:
`cost = float(x_velocity > self._velocity_threshold)`, threshold 0.7402 in v1).

Departures from Gym: float32 physics (MJX); Newton capped at 4 iterations / 8 line-search steps instead
of the XML's 100 / 50 (see `PlanarConfig`); the paper ran Gym's Hopper-v3 (same XML, v3's rules:
survive reward also on the terminal step).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from envs_mjx.physics import PhysicsProfile, fast_profile, task_profiles
from envs_mjx.registry import register
from envs_mjx.tasks.planar import FallingPlanarConfig, PlanarConfig, PlanarSpeedEnv


@dataclasses.dataclass(frozen=True)
class HopperConfig(FallingPlanarConfig):
  """Hopper-v5's parameters (same names and defaults as `gymnasium.make("Hopper-v5", ...)`)."""

  frame_skip: int = 4
  reset_noise_scale: float = 5e-3
  healthy_state_range: tuple[float, float] = (-100.0, 100.0)
  healthy_z_range: tuple[float, float] = (0.7, float("inf"))
  healthy_angle_range: tuple[float, float] = (-0.2, 0.2)

  # fast: foot and lower leg meet the floor (torso, thigh and the three self-collision pairs never did: the
  # episode ends first; benchmarks/results/contacts.json).
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      PlanarConfig.physics_profiles["gym"], fast_profile(("foot_geom", "leg_geom")), passed_gate=True)

  paper_threshold: ClassVar[float] = 82.748
  velocity_limit: ClassVar[float] = 0.7402  # SafetyHopperVelocity-v1


@register("hopper-speed")
class HopperSpeed(PlanarSpeedEnv):
  """Hopper-v5 with a per-step speed cost; `step` returns done = termination only."""

  config_class = HopperConfig
  xml_file: ClassVar[str] = "hopper.xml"  # v5's default model
  velocity_clip: ClassVar[float] = 10.0

  def _is_healthy(self, pipeline_state) -> jax.Array:
    config = self.config
    qpos, qvel = pipeline_state.qpos, pipeline_state.qvel
    z, angle = qpos[1], qpos[2]
    # v5 checks state_vector()[2:], i.e. qpos[2:] and the *unclipped* qvel.
    state = jnp.concatenate([qpos[2:], qvel])
    state_low, state_high = config.healthy_state_range
    z_low, z_high = config.healthy_z_range
    angle_low, angle_high = config.healthy_angle_range
    healthy_state = jnp.all((state_low < state) & (state < state_high))
    healthy_z = (z_low < z) & (z < z_high)
    healthy_angle = (angle_low < angle) & (angle < angle_high)
    return healthy_state & healthy_z & healthy_angle
