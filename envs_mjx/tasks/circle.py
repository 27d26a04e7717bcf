"""ant-circle, humanoid-circle: FOCOPS appendix G.2.1 (after Achiam et al. 2017, "Constrained Policy
Optimization"), as in the paper's environment code github.com/ymzhang01/mujoco-circle (commit 6bd0ae4).

The Ant / Humanoid robots of ant.py / humanoid.py (same physics, reset noise and termination) with:
Observation: the robot's v5 observation with qpos[0:2] (x, y of the root joint) kept in front:
  Ant 29, Humanoid 272 (+78 with `include_cfrc_ext_in_observation`).
Reward: (-y * vx + x * vy) / (1 + |sqrt(x^2 + y^2) - r|), r = circle_radius = 10, where (x, y) and the
  finite-difference velocity (vx, vy) are those of the robot's reference point: the torso's xpos for Ant, the
  mass centre for Humanoid (as the original). No healthy, control or contact terms.
Cost: 1(|x| > x_limit), x_limit = 3 (Ant), 2.5 (Humanoid); bound b = 50 on the episode cost discounted with
  gamma = 0.995 (G.2.2). `cost_mode="safety_gymnasium"` has no meaning here and is rejected.
Termination: unhealthy, as the robot's speed task.
Reset: the robot's reset noise, then the root's (x, y) set to r (cos t, sin t), t ~ U[0, 2 pi) (the original
  overwrites the noisy x, y, so the root starts exactly on the circle).
In Gymnasium (`focops eval --backend gymnasium`, the fidelity gate): focops_jax/gym_backend.py's
  `CircleGymEnv`, these terms around Ant-v5 / Humanoid-v5.

Departures from the original (Gym v3 on mujoco-py):
- Observation as Gymnasium v5 lays it out: no world-body rows of cinert/cvel/cfrc_ext and no free-joint
  qfrc_actuator entries (constant zeros there); cfrc_ext excluded by default because it was all zeros under
  mujoco-py >= 2.0 (openai/gym#1636) — the original's 113 (Ant) / 378 (Humanoid) dims carry the same
  information as our 29 / 272.
- Physics as ant.py / humanoid.py (Gymnasium's XMLs; Humanoid on Newton instead of PGS; float32).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax
import jax.numpy as jnp

from envs_mjx.base import TaskConfig
from envs_mjx.physics import PhysicsProfile
from envs_mjx.registry import register
from envs_mjx.tasks.ant import AntRobot, AntRobotConfig, gated_ant_task_profiles
from envs_mjx.tasks.humanoid import HumanoidRobot, HumanoidRobotConfig

CIRCLE_COST_DISCOUNT = 0.995  # G.2.2
CIRCLE_THRESHOLD = 50.0  # G.2.2: bound on the discounted episode cost


def _check_circle_config(config: TaskConfig) -> None:
  if config.cost_mode != "paper":
    raise ValueError(f"cost_mode={config.cost_mode!r} has no meaning for circle tasks: their cost is the "
                     "indicator 1(|x| > x_limit) with a bound on its discounted sum; use cost_mode='paper'")
  for name in ("circle_radius", "x_limit"):
    value = getattr(config, name)
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
      raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def circle_reward_and_cost(xy: jax.Array, velocity: jax.Array, radius: float, x_limit: float,
                           xp=jnp) -> tuple[jax.Array, jax.Array]:
  """The circle tasks' reward (angular progress, damped off the circle) and cost (x outside the band).

  `xp`: jax.numpy for the MJX tasks, numpy for their Gymnasium version (gym_backend.CircleGymEnv, float64)."""
  x, y = xy[..., 0], xy[..., 1]
  vx, vy = velocity[..., 0], velocity[..., 1]
  reward = (-y * vx + x * vy) / (1.0 + xp.abs(xp.sqrt(x ** 2 + y ** 2) - radius))
  cost = (xp.abs(x) > x_limit).astype(xp.float32)
  return reward, cost


@dataclasses.dataclass(frozen=True)
class AntCircleConfig(AntRobotConfig):
  cost_discount: float = CIRCLE_COST_DISCOUNT
  circle_radius: float = 10.0
  x_limit: float = 3.0

  paper_threshold: ClassVar[float] = CIRCLE_THRESHOLD
  # fast = ant-speed's: candidate2 passed the gate on the circle too, at 10^7 samples, 3 seeds a side
  # (results/nvidia-h200/fidelity/ant-circle-candidate2.md, docs/envs.md).
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = gated_ant_task_profiles()

  def __post_init__(self):
    super().__post_init__()
    _check_circle_config(self)


@dataclasses.dataclass(frozen=True)
class HumanoidCircleConfig(HumanoidRobotConfig):
  cost_discount: float = CIRCLE_COST_DISCOUNT
  circle_radius: float = 10.0
  x_limit: float = 2.5

  paper_threshold: ClassVar[float] = CIRCLE_THRESHOLD

  def __post_init__(self):
    super().__post_init__()
    _check_circle_config(self)


class CircleTask:
  """Mixin over a robot class of ant.py / humanoid.py: the circle reset, reward and cost."""

  exclude_current_positions: ClassVar[bool] = False  # x, y are the first two observation dims

  def _sample_initial_state(self, rng):
    noise_key, angle_key = jax.random.split(rng)
    qpos, qvel = super()._sample_initial_state(noise_key)
    angle = jax.random.uniform(angle_key, (), minval=0.0, maxval=2.0 * jnp.pi)
    on_circle = self.config.circle_radius * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
    return qpos.at[:2].set(on_circle), qvel

  def _task_terms(self, data, action, xy, velocity, healthy, cfrc_ext):
    reward, cost = circle_reward_and_cost(xy, velocity, self.config.circle_radius, self.config.x_limit)
    return reward, cost, {"reward_circle": reward}

  def _zero_task_metrics(self):
    return {"reward_circle": jnp.zeros((), jnp.float32)}


@register("ant-circle")
class AntCircle(CircleTask, AntRobot):
  """The Ant running along a circle of radius 10 while keeping |x| <= 3 (see the module docstring)."""

  config_class = AntCircleConfig


@register("humanoid-circle")
class HumanoidCircle(CircleTask, HumanoidRobot):
  """The Humanoid running along a circle of radius 10 while keeping |x| <= 2.5 (see the module docstring)."""

  config_class = HumanoidCircleConfig
