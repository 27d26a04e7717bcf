"""humanoid-speed: Gymnasium's `Humanoid-v5` on MJX with the FOCOPS speed cost.

Observation (270): qpos[2:] (22), qvel (23), cinert[1:] (13 x 10), cvel[1:] (13 x 6), qfrc_actuator[6:] (17).
  With `include_cfrc_ext_in_observation=True`: + cfrc_ext[1:] (13 x 6, unclipped as v5) = 348.
Reward (v5): 1.25 * vx + 5 * healthy - 0.1 * |ctrl|^2 - min(5e-7 * |cfrc_ext|^2, 10), with vx, vy the finite
  difference of the mass centre (sum_b m_b xipos_b / sum_b m_b) over dt = 5 * 0.003 s. Terms in `state.metrics`.
Termination: torso z (qpos[2]) outside the open interval (1.0, 2.0).
Reset: qpos0 + U(-s, s) on every qpos, qvel U(-s, s), s = 0.01 (as v5).
Cost: speed_cost(sqrt(vx^2 + vy^2)) of the mass centre (Safety-Gymnasium's SafetyHumanoidVelocity-v1 also
  uses the planar mass-centre speed, threshold 1.4149).

Departures from Gymnasium Humanoid-v5:
- Solver: the XML asks for PGS, which MJX does not implement; Newton (or CG) instead, with fewer iterations
  than the XML's 50 (see `HumanoidRobotConfig`). The solvers reach the same constraint solution when they
  converge; tests/test_parity_3d.py measures the drift.
- Contact forces default off (`include_cfrc_ext_in_observation=False`, `contact_cost_weight=0.0`): the paper
  ran Gym Humanoid-v3 on mujoco-py >= 2.0, whose cfrc_ext was always zero (openai/gym#1636), so its agents saw
  no contact forces and paid no contact cost. Both remain options (MJX's `rne_postconstraint`).
- MJX runs in float32 (MuJoCo in float64).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp

from envs_mjx.base import check_range
from envs_mjx.physics import PhysicsProfile, fast_profile, task_profiles
from envs_mjx.registry import register
from envs_mjx.tasks.free_body import FreeBodyLocomotionEnv, FreeBodyRobotConfig, SpeedTask, check_nonnegative


# Humanoid's geoms that touch the floor in practice (benchmarks/results/contacts.json; docs/envs.md): the feet
# alone (an episode ends at torso z < 1 before anything else lands). `fast` also drops the self-collisions,
# which random actions do produce (feet against feet and butt, crossing thighs: 1-2% of steps each).
HUMANOID_FLOOR_GEOMS = ("right_foot", "left_foot")
HUMANOID_FAST_CANDIDATE = fast_profile(HUMANOID_FLOOR_GEOMS, solver_iterations=2, ls_iterations=8)


@dataclasses.dataclass(frozen=True)
class HumanoidRobotConfig(FreeBodyRobotConfig):
  """Humanoid-v5's physics, reset and termination; shared by humanoid-speed and humanoid-circle."""

  frame_skip: int = 5
  reset_noise_scale: float = 1e-2
  # PGS is not in MJX: Newton. 4/8 gave bit-identical steps to Newton 50/50 from 164 Gym states (2/4 did
  # not: up to 1.2 in the observation), and 20-step rollouts match Gym's own PGS to ~4e-5.
  # fast = gym for the robot (so for humanoid-circle, not gated); humanoid-speed's fast is
  # HUMANOID_FAST_CANDIDATE, which passed its gate at 6 seeds a side (HumanoidConfig; docs/envs.md).
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      PhysicsProfile(solver_iterations=4, ls_iterations=8), HUMANOID_FAST_CANDIDATE, passed_gate=False)
  healthy_z_range: tuple[float, float] = (1.0, 2.0)
  # Gym's XML lets every pair of non-adjacent body geoms collide (138 candidate contacts in MJX, which has
  # no broad phase). False keeps only body-floor contacts (29): 1.05-1.7x faster on a shared CPU across
  # runs, but limbs then pass through each other: 5 of 8 random-action episodes left Gym's trajectory
  # (error > 1e-2, median step 23), none with every contact kept. Off by default.
  self_collisions: bool = True

  def __post_init__(self):
    super().__post_init__()
    if not isinstance(self.self_collisions, bool):
      raise ValueError(f"self_collisions must be a bool, got {self.self_collisions!r}")


@dataclasses.dataclass(frozen=True)
class HumanoidConfig(HumanoidRobotConfig):
  """humanoid-speed: Humanoid-v5's reward weights; contact cost off as in the paper (v5's default is 5e-7)."""

  forward_reward_weight: float = 1.25
  ctrl_cost_weight: float = 0.1
  contact_cost_weight: float = 0.0
  contact_cost_range: tuple[float, float] = (-math.inf, 10.0)
  healthy_reward: float = 5.0

  # The candidate failed the gate at 3 seeds a side (sampled cost over the gym-trained runs' interval) and
  # passed at 6 (results/cpu-2core/fidelity/humanoid-speed-candidate-discounted_steps-6seeds.md).
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      HumanoidRobotConfig.physics_profiles["gym"], HUMANOID_FAST_CANDIDATE, passed_gate=True)

  paper_threshold: ClassVar[float] = 20.140  # FOCOPS Table: discounted (0.99) episode speed cost
  velocity_limit: ClassVar[float] = 1.4149  # Safety-Gymnasium SafetyHumanoidVelocity-v1

  def __post_init__(self):
    super().__post_init__()
    check_nonnegative(self, "forward_reward_weight", "ctrl_cost_weight", "contact_cost_weight", "healthy_reward")
    check_range(self, "contact_cost_range", strict=False)


class HumanoidRobot(FreeBodyLocomotionEnv):
  """Humanoid-v5's physics: mass centre as reference point, open healthy z range, no finiteness check."""

  config_class = HumanoidRobotConfig
  xml_file = "humanoid.xml"

  def __init__(self, config=None):
    super().__init__(config)
    mass = jnp.asarray(self.mj_model.body_mass, jnp.float32)
    self._mass_fraction = mass / jnp.sum(mass)

  def _prepare_model(self, mj_model, config):
    if not config.self_collisions and config.physics_profile.floor_geoms is None:  # fast: already floor-only
      body_geoms = mj_model.geom_bodyid > 0  # every geom but the floor
      mj_model.geom_conaffinity[body_geoms] = 0  # contype 1 still meets the floor's conaffinity 1

  def _sample_initial_state(self, rng):
    qpos_key, qvel_key = jax.random.split(rng)
    s = self.config.reset_noise_scale
    qpos = self._init_qpos + jax.random.uniform(qpos_key, self._init_qpos.shape, minval=-s, maxval=s)
    qvel = self._init_qvel + jax.random.uniform(qvel_key, self._init_qvel.shape, minval=-s, maxval=s)
    return qpos, qvel

  def _planar_position(self, data):
    return (self._mass_fraction @ data.xipos)[:2]

  def _is_healthy(self, data):
    low, high = self.config.healthy_z_range
    z = data.qpos[2]
    return ((low < z) & (z < high)).astype(jnp.float32)

  def _extra_observation(self, data, cfrc_ext):
    # cinert lives in the JAX implementation's data in mujoco-mjx 3.17 (same 10-number layout as MuJoCo's).
    parts = [data._impl.cinert[1:], data.cvel[1:], data.qfrc_actuator[6:]]
    if self.config.include_cfrc_ext_in_observation:
      parts.append(cfrc_ext[1:])
    return parts

  def _extra_observation_size(self):
    m = self.mj_model
    return 10 * (m.nbody - 1) + 6 * (m.nbody - 1) + (m.nv - 6)


@register("humanoid-speed")
class Humanoid(SpeedTask, HumanoidRobot):
  """Gymnasium Humanoid-v5 with the FOCOPS speed cost (see the module docstring)."""

  config_class = HumanoidConfig

  def _contact_cost(self, cfrc_ext):
    low, high = self.config.contact_cost_range
    return jnp.clip(self.config.contact_cost_weight * jnp.sum(jnp.square(cfrc_ext)), low, high)
