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
of the XML's 100 / 50 (see `Walker2dConfig`); the paper ran Gym's Walker2d-v3, whose XML is
`walker2d.xml` (right-foot friction 0.9) and which also paid the survive reward on the terminal step.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from brax.envs.base import State

from envs_mjx import register
from envs_mjx.base import SafeMjxEnv, TaskConfig, gymnasium_asset, load_mj_model
from envs_mjx.tasks.hopper import check_range


@dataclasses.dataclass(frozen=True)
class Walker2dConfig(TaskConfig):
  """Walker2d-v5's parameters (same names and defaults as `gymnasium.make("Walker2d-v5", ...)`)."""

  frame_skip: int = 4
  reset_noise_scale: float = 5e-3
  # Newton capped at 4 iterations / 8 line-search steps (the XML: 100 / 50): see HopperConfig for why.
  solver_iterations: int | None = 4
  ls_iterations: int | None = 8
  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 1e-3
  healthy_reward: float = 1.0
  terminate_when_unhealthy: bool = True
  healthy_z_range: tuple[float, float] = (0.8, 2.0)
  healthy_angle_range: tuple[float, float] = (-1.0, 1.0)

  paper_threshold: ClassVar[float] = 81.886
  velocity_limit: ClassVar[float] = 2.3415  # SafetyWalker2dVelocity-v1

  def __post_init__(self):
    super().__post_init__()
    if self.ctrl_cost_weight < 0:
      raise ValueError(f"ctrl_cost_weight must be >= 0, got {self.ctrl_cost_weight!r}")
    for name in ("healthy_z_range", "healthy_angle_range"):
      object.__setattr__(self, name, check_range(name, getattr(self, name)))


@register("walker2d-speed")
class Walker2dSpeed(SafeMjxEnv):
  """Walker2d-v5 with a per-step speed cost; `step` returns done = termination only."""

  config_class = Walker2dConfig
  xml_file: ClassVar[str] = "walker2d_v5.xml"  # v5's default model

  def __init__(self, config: Walker2dConfig | None = None):
    config = Walker2dConfig() if config is None else config
    super().__init__(config, load_mj_model(gymnasium_asset(self.xml_file), config))
    self._init_qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32)  # Gym's init_qpos

  @property
  def observation_size(self) -> int:
    # brax's default runs an eager (unjitted) reset to find out, which takes ~30 s on CPU.
    return self.sys.nq - 1 + self.sys.nv

  def reset(self, rng: jax.Array) -> State:
    qpos_key, qvel_key = jax.random.split(rng)
    scale = self.config.reset_noise_scale
    qpos = self._init_qpos + jax.random.uniform(qpos_key, (self.sys.nq,), minval=-scale, maxval=scale)
    qvel = jax.random.uniform(qvel_key, (self.sys.nv,), minval=-scale, maxval=scale)
    return self.init_state(qpos, qvel)

  def init_state(self, qpos: jax.Array, qvel: jax.Array) -> State:
    """The state at (qpos, qvel), as reset makes it: how tests and parity checks place the robot."""
    pipeline_state = self.pipeline_init(qpos, qvel)
    zero = jnp.zeros((), jnp.float32)
    metrics = dict(
        x_position=pipeline_state.qpos[0],
        z_distance_from_origin=pipeline_state.qpos[1] - self._init_qpos[1],
        x_velocity=zero,
        reward_forward=zero,
        reward_ctrl=zero,
        reward_survive=zero,
    )
    return State(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state), reward=zero, done=zero,
                 metrics=metrics, info={"cost": zero})

  def step(self, state: State, action: jax.Array) -> State:
    config = self.config
    x_before = state.pipeline_state.qpos[0]
    pipeline_state = self.pipeline_step(state.pipeline_state, action)
    x_velocity = (pipeline_state.qpos[0] - x_before) / self.dt

    is_healthy = self._is_healthy(pipeline_state).astype(jnp.float32)
    reward_forward = config.forward_reward_weight * x_velocity
    reward_survive = config.healthy_reward * is_healthy
    reward_ctrl = -config.ctrl_cost_weight * jnp.sum(jnp.square(action))
    reward = reward_forward + reward_survive + reward_ctrl
    done = 1.0 - is_healthy if config.terminate_when_unhealthy else jnp.zeros((), jnp.float32)

    cost = self.step_cost(x_velocity)
    metrics = dict(
        x_position=pipeline_state.qpos[0],
        z_distance_from_origin=pipeline_state.qpos[1] - self._init_qpos[1],
        x_velocity=x_velocity,
        reward_forward=reward_forward,
        reward_ctrl=reward_ctrl,
        reward_survive=reward_survive,
    )
    info = dict(state.info, cost=cost)
    return state.replace(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state), reward=reward,
                         done=done, metrics=metrics, info=info)

  def _is_healthy(self, pipeline_state) -> jax.Array:
    z, angle = pipeline_state.qpos[1], pipeline_state.qpos[2]
    z_low, z_high = self.config.healthy_z_range
    angle_low, angle_high = self.config.healthy_angle_range
    return (z_low < z) & (z < z_high) & (angle_low < angle) & (angle < angle_high)

  def step_cost(self, x_velocity: jax.Array) -> jax.Array:
    """Cost of a step at this x-velocity: |vx| (paper) or Safety-Gymnasium's indicator of signed vx > limit."""
    speed = jnp.abs(x_velocity) if self.config.cost_mode == "paper" else x_velocity
    return self.speed_cost(speed).astype(jnp.float32)

  def _get_obs(self, pipeline_state) -> jax.Array:
    velocity = jnp.clip(pipeline_state.qvel, -10.0, 10.0)
    return jnp.concatenate([pipeline_state.qpos[1:], velocity]).astype(jnp.float32)
