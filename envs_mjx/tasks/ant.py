"""ant-speed: Gymnasium's `Ant-v5` on MJX with the FOCOPS speed cost; the Ant robot that ant-circle reuses
(the free-body skeleton it builds on, shared with Humanoid: free_body.py).

Observation (27): qpos[2:] (13: torso z, torso quaternion, 8 hip/ankle angles), qvel (14). With
  `include_cfrc_ext_in_observation=True`: + cfrc_ext[1:] clipped to `contact_force_range` (78) = 105.
Reward (v5): forward_reward_weight * vx + healthy_reward * healthy - ctrl_cost_weight * |a|^2
  - contact_cost_weight * |clip(cfrc_ext)|^2, with vx, vy the finite difference of the torso's xpos over
  dt = frame_skip * timestep = 0.05 s. Each term is in `state.metrics`.
Termination: unhealthy = a non-finite qpos/qvel or torso z outside the closed interval healthy_z_range.
Reset: qpos0 + U(-s, s) on every qpos, N(0, s^2) on every qvel, s = reset_noise_scale = 0.1 (as v5).
Cost: speed_cost(sqrt(vx^2 + vy^2)), the planar speed (Safety-Gymnasium's SafetyAntVelocity-v1 also uses
  the planar speed, threshold 2.6222).

Departures from Gymnasium Ant-v5:
- Contact forces default off (`include_cfrc_ext_in_observation=False`, `contact_cost_weight=0.0`): the paper
  ran Gym Ant-v3 on mujoco-py >= 2.0, whose cfrc_ext was always zero (openai/gym#1636; Gymnasium's Ant docs
  note it), so the paper's agents saw no contact forces and paid no contact cost. Both remain options: MJX
  computes cfrc_ext with `mjx.rne_postconstraint`, which we call only when an option needs it.
- MJX runs in float32 (MuJoCo in float64).
- Newton with 8/16 iterations instead of the XML's 100/50 (same steps where measured; see `AntRobotConfig`).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from envs_mjx.base import check_range
from envs_mjx.physics import PhysicsProfile, fast_profile, task_profiles
from envs_mjx.registry import register
from envs_mjx.tasks.free_body import FreeBodyLocomotionEnv, FreeBodyRobotConfig, SpeedTask, check_nonnegative

# Ant's geoms that touch the floor in practice (benchmarks/results/contacts.json; docs/envs.md): the four lower
# legs, and the torso, on which a flipped ant rests without ending its episode (38% of random-action steps).
# The upper legs touched in 2.5% of random-action steps and never under trained policies, the hips never.
ANT_FLOOR_GEOMS = ("torso_geom", "left_ankle_geom", "right_ankle_geom", "third_ankle_geom", "fourth_ankle_geom")
# The `fast` candidate that failed the gate (results/cpu-2core/fidelity/ant-speed-candidate.md): Euler without
# eulerdamp (at Ant's 0.01 s timestep Euler alone changes the task), Newton 2 / 8, the floor geoms above.
ANT_FAST_CANDIDATE = fast_profile(ANT_FLOOR_GEOMS, solver_iterations=2, ls_iterations=8)
# The second candidate (`candidate2`), ant-speed's `fast` since it passed the gate (results/cpu-2core/fidelity/
# ant-speed-candidate2.md): the same at half the timestep (0.005 s, 10 substeps per env step: 10 forward passes
# against RK4's 20), Newton 3 / 8. Played in Gymnasium's model, the gym-trained policies lose 6% return under
# it (RK4 at half the timestep alone: 3%; the first candidate: 23%; Newton 2: 10%;
# benchmarks/results/fidelity-variants-ant.json).
ANT_FAST_CANDIDATE2 = fast_profile(ANT_FLOOR_GEOMS, solver_iterations=3, ls_iterations=8, substeps=2)
ANT_GYM = PhysicsProfile(solver_iterations=8, ls_iterations=16)


def gated_ant_task_profiles() -> dict[str, PhysicsProfile]:
  """The profiles of an Ant task on which `candidate2` passed the gate: ant-speed (results/cpu-2core/fidelity/
  ant-speed-candidate2.md) and ant-circle (results/nvidia-h200/fidelity/ant-circle-candidate2.md)."""
  return task_profiles(ANT_GYM, ANT_FAST_CANDIDATE, passed_gate=False, candidate2=ANT_FAST_CANDIDATE2,
                       candidate2_passed=True)


@dataclasses.dataclass(frozen=True)
class AntRobotConfig(FreeBodyRobotConfig):
  """Ant-v5's physics, reset and termination; shared by ant-speed and ant-circle."""

  frame_skip: int = 5
  reset_noise_scale: float = 0.1
  # The XML asks Newton for 100 iterations / 50 line-search steps; a vmapped MJX solve runs as long as its
  # slowest env. 8/16 gave bit-identical steps to 100/50 from 211 Gym states (4/8 did not: up to 0.08 in the
  # observation) at ~0.4x its CPU step time. ANT_FAST_CANDIDATE failed the fidelity gate's transfer test (its
  # policies score 12-27% more in Gymnasium's model than on it; docs/envs.md). fast = gym for the robot;
  # ant-speed's and ant-circle's fast is ANT_FAST_CANDIDATE2 (AntConfig, circle.AntCircleConfig): both gated.
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      ANT_GYM, ANT_FAST_CANDIDATE, passed_gate=False, candidate2=ANT_FAST_CANDIDATE2)
  healthy_z_range: tuple[float, float] = (0.2, 1.0)
  contact_force_range: tuple[float, float] = (-1.0, 1.0)

  def __post_init__(self):
    super().__post_init__()
    check_range(self, "contact_force_range", strict=False)


@dataclasses.dataclass(frozen=True)
class AntConfig(AntRobotConfig):
  """ant-speed: Ant-v5's reward weights; contact cost off as in the paper (v5's default is 5e-4)."""

  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 0.5
  contact_cost_weight: float = 0.0
  healthy_reward: float = 1.0

  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = gated_ant_task_profiles()
  paper_threshold: ClassVar[float] = 103.115  # FOCOPS Table: discounted (0.99) episode speed cost
  velocity_limit: ClassVar[float] = 2.6222  # Safety-Gymnasium SafetyAntVelocity-v1

  def __post_init__(self):
    super().__post_init__()
    check_nonnegative(self, "forward_reward_weight", "ctrl_cost_weight", "contact_cost_weight", "healthy_reward")


class AntRobot(FreeBodyLocomotionEnv):
  """Ant-v5's physics: torso xpos as reference point, closed healthy z range with a finiteness check."""

  config_class = AntRobotConfig
  xml_file = "ant.xml"
  main_body: ClassVar[int] = 1  # v5's main_body: the torso

  def _sample_initial_state(self, rng):
    qpos_key, qvel_key = jax.random.split(rng)
    s = self.config.reset_noise_scale
    qpos = self._init_qpos + jax.random.uniform(qpos_key, self._init_qpos.shape, minval=-s, maxval=s)
    qvel = self._init_qvel + s * jax.random.normal(qvel_key, self._init_qvel.shape)
    return qpos, qvel

  def _planar_position(self, data):
    return data.xpos[self.main_body, :2]

  def _is_healthy(self, data):
    low, high = self.config.healthy_z_range
    z = data.qpos[2]
    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    return (finite & (low <= z) & (z <= high)).astype(jnp.float32)

  def _clipped_contact_forces(self, cfrc_ext):
    low, high = self.config.contact_force_range
    return jnp.clip(cfrc_ext, low, high)

  def _extra_observation(self, data, cfrc_ext):
    if not self.config.include_cfrc_ext_in_observation:
      return []
    return [self._clipped_contact_forces(cfrc_ext)[1:]]  # v5 drops the world body's row

  def _extra_observation_size(self):
    return 0


@register("ant-speed")
class Ant(SpeedTask, AntRobot):
  """Gymnasium Ant-v5 with the FOCOPS speed cost (see the module docstring)."""

  config_class = AntConfig

  def _contact_cost(self, cfrc_ext):
    return self.config.contact_cost_weight * jnp.sum(jnp.square(self._clipped_contact_forces(cfrc_ext)))

