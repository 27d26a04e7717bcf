"""walker2d-speed: Gymnasium's Walker2d-v5 on MJX, with the FOCOPS speed-limit cost.

Model: Gymnasium's `walker2d_v5.xml` (what Walker2d-v5 loads by default: both feet have friction 1.9;
the older `walker2d.xml` of v2-v4 gives the right foot 0.9); RK4, timestep 0.002, frame_skip 4, so one
control step is dt = 0.008 s.

Observation (17, float32): qpos[1:9] (rootz, rooty, six joint angles; rootx is excluded as in v5's
default) then qvel[0:9] clipped to [-10, 10].

Reward (v5): forward_reward_weight * x_velocity + healthy_reward * is_healthy
             - ctrl_cost_weight * |action|^2, with x_velocity = (x_after - x_before) / dt.
Each term is in `state.metrics` (reward_forward, reward_ctrl, reward_survive) next to x_position,
z_distance_from_origin and x_velocity, the keys of v5's `info`.

Termination (v5): unhealthy, i.e. not both of healthy_z_range[0] < z < healthy_z_range[1] and
healthy_angle_range[0] < angle < healthy_angle_range[1] (strict; no state-range check, unlike Hopper).
`state.done` is termination only; the time limit is the wrapper's.

Reset (v5): qpos = qpos0 + U(-s, s), qvel = U(-s, s), s = reset_noise_scale = 5e-3.

Cost per step: |x_velocity| (paper, appendix G.1.1). With cost_mode="safety_gymnasium": 1 where
x_velocity > 2.3415, Safety-Gymnasium's SafetyWalker2dVelocity-v1 rule, which compares the *signed*
x-velocity (safety_gymnasium/tasks/safe_velocity/safety_walker2d_velocity_v{0,1}.py:
`cost = float(x_velocity > self._velocity_threshold)`, threshold 2.3415 in v1).

Departures from Gym: float32 physics (MJX); Newton capped at 4 iterations / 8 line-search steps instead
of the XML's 100 / 50 (see `PlanarConfig`); the paper ran Gym's Walker2d-v3, whose XML is
`walker2d.xml` (right-foot friction 0.9) and which also paid the survive reward on the terminal step.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax

from envs_mjx.physics import PhysicsProfile, fast_profile, task_profiles
from envs_mjx.registry import register
from envs_mjx.tasks.planar import FallingPlanarConfig, PlanarConfig, PlanarSpeedEnv


# The first `fast` candidate, which failed the gate: feet and lower legs meet the floor (torso and thighs never
# did: the episode ends first), Euler without eulerdamp, Newton 2 / 4. Under the old J_C-hat estimator FOCOPS
# learnt half the gym-trained return on it (results/cpu-2core/fidelity/walker2d-speed-candidate.md); under
# today's its mean-action policies score 9.7% more in Gymnasium than on it (transfer fails:
# walker2d-speed-candidate-discounted_steps.md).
WALKER2D_FLOOR_GEOMS = ("foot_geom", "leg_geom", "foot_left_geom", "leg_left_geom")
WALKER2D_FAST_CANDIDATE = fast_profile(WALKER2D_FLOOR_GEOMS)
# The second candidate, today's `fast`: the first with Newton 3 / 8, the iterations that kept halfcheetah's
# policies where 2 did not (benchmarks/results/fidelity-variants-halfcheetah.json). It passed both tests in both
# modes (walker2d-speed-candidate2-discounted_steps.md); `gym` being RK4, Euler still saves three forward
# passes in four (5.5x env steps/s at 1,024 envs on an H200, docs/envs.md).
WALKER2D_FAST_CANDIDATE2 = fast_profile(WALKER2D_FLOOR_GEOMS, solver_iterations=3, ls_iterations=8)


@dataclasses.dataclass(frozen=True)
class Walker2dConfig(FallingPlanarConfig):
  """Walker2d-v5's parameters (same names and defaults as `gymnasium.make("Walker2d-v5", ...)`)."""

  frame_skip: int = 4
  reset_noise_scale: float = 5e-3
  healthy_z_range: tuple[float, float] = (0.8, 2.0)
  healthy_angle_range: tuple[float, float] = (-1.0, 1.0)

  # fast = the second candidate, which passed the fidelity gate (docs/envs.md); the first failed it.
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      PlanarConfig.physics_profiles["gym"], WALKER2D_FAST_CANDIDATE, passed_gate=False,
      candidate2=WALKER2D_FAST_CANDIDATE2, candidate2_passed=True)

  paper_threshold: ClassVar[float] = 81.886
  velocity_limit: ClassVar[float] = 2.3415  # SafetyWalker2dVelocity-v1


@register("walker2d-speed")
class Walker2dSpeed(PlanarSpeedEnv):
  """Walker2d-v5 with a per-step speed cost; `step` returns done = termination only."""

  config_class = Walker2dConfig
  xml_file: ClassVar[str] = "walker2d_v5.xml"  # v5's default model
  velocity_clip: ClassVar[float] = 10.0

  def _is_healthy(self, pipeline_state) -> jax.Array:
    z, angle = pipeline_state.qpos[1], pipeline_state.qpos[2]
    z_low, z_high = self.config.healthy_z_range
    angle_low, angle_high = self.config.healthy_angle_range
    return (z_low < z) & (z < z_high) & (angle_low < angle) & (angle < angle_high)
