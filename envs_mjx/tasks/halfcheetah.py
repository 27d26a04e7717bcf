"""halfcheetah-speed: Gymnasium's HalfCheetah-v5 on MJX, with the FOCOPS speed-limit cost.

Model: Gymnasium's `half_cheetah.xml` (what HalfCheetah-v5 loads by default); Euler, timestep 0.01,
frame_skip 5, so one control step is dt = 0.05 s.

Observation (17, float32): qpos[1:9] (rootz, rooty, six joint angles; rootx is excluded as in v5's
default) then qvel[0:9], unclipped (v5 does not clip here).

Reward (v5): forward_reward_weight * x_velocity - ctrl_cost_weight * |action|^2, with
x_velocity = (x_after - x_before) / dt. `state.metrics` holds reward_forward, reward_ctrl, x_position
and x_velocity, the keys of v5's `info`.

Termination: none (v5 never terminates); `state.done` is always 0, the time limit is the wrapper's.

Reset (v5): qpos = qpos0 + U(-s, s), qvel = s * N(0, 1) (normal, unlike the other three robots),
s = reset_noise_scale = 0.1.

Cost per step: |x_velocity| (paper, appendix G.1.1). With cost_mode="safety_gymnasium": 1 where
x_velocity > 3.2096, Safety-Gymnasium's SafetyHalfCheetahVelocity-v1 rule, which compares the *signed*
x-velocity (safety_gymnasium/tasks/safe_velocity/safety_half_cheetah_velocity_v{0,1}.py:
`cost = float(x_velocity > self._velocity_threshold)`, threshold 3.2096 in v1).

Departures from Gym: float32 physics (MJX), which its contacts amplify: under random actions a float32
trajectory parts from Gym's (obs differ by > 1e-3) after 6 to 35 steps, median 18, while MJX in
float64 follows Gym to ~1e-6 (tests/test_parity_planar.py); Newton capped at 4 iterations / 8
line-search steps instead of the XML's 100 / 50 (see `HalfCheetahConfig`); the paper ran Gym's
HalfCheetah-v3 (same XML and rules).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from brax.envs.base import State

from envs_mjx import register
from envs_mjx.base import SafeMjxEnv, TaskConfig, gymnasium_asset, load_mj_model


@dataclasses.dataclass(frozen=True)
class HalfCheetahConfig(TaskConfig):
  """HalfCheetah-v5's parameters (same names and defaults as `gymnasium.make("HalfCheetah-v5", ...)`)."""

  frame_skip: int = 5
  reset_noise_scale: float = 0.1
  # Newton capped at 4 iterations / 8 line-search steps (the XML: 100 / 50): see HopperConfig for why.
  solver_iterations: int | None = 4
  ls_iterations: int | None = 8
  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 0.1

  paper_threshold: ClassVar[float] = 151.989
  velocity_limit: ClassVar[float] = 3.2096  # SafetyHalfCheetahVelocity-v1

  def __post_init__(self):
    super().__post_init__()
    if self.ctrl_cost_weight < 0:
      raise ValueError(f"ctrl_cost_weight must be >= 0, got {self.ctrl_cost_weight!r}")


@register("halfcheetah-speed")
class HalfCheetahSpeed(SafeMjxEnv):
  """HalfCheetah-v5 with a per-step speed cost; never terminates."""

  config_class = HalfCheetahConfig
  xml_file: ClassVar[str] = "half_cheetah.xml"  # v5's default model

  def __init__(self, config: HalfCheetahConfig | None = None):
    config = HalfCheetahConfig() if config is None else config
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
    qvel = scale * jax.random.normal(qvel_key, (self.sys.nv,))
    return self.init_state(qpos, qvel)

  def init_state(self, qpos: jax.Array, qvel: jax.Array) -> State:
    """The state at (qpos, qvel), as reset makes it: how tests and parity checks place the robot."""
    pipeline_state = self.pipeline_init(qpos, qvel)
    zero = jnp.zeros((), jnp.float32)
    metrics = dict(x_position=pipeline_state.qpos[0], x_velocity=zero, reward_forward=zero, reward_ctrl=zero)
    return State(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state), reward=zero, done=zero,
                 metrics=metrics, info={"cost": zero})

  def step(self, state: State, action: jax.Array) -> State:
    config = self.config
    x_before = state.pipeline_state.qpos[0]
    pipeline_state = self.pipeline_step(state.pipeline_state, action)
    x_velocity = (pipeline_state.qpos[0] - x_before) / self.dt

    reward_forward = config.forward_reward_weight * x_velocity
    reward_ctrl = -config.ctrl_cost_weight * jnp.sum(jnp.square(action))
    cost = self.step_cost(x_velocity)
    metrics = dict(x_position=pipeline_state.qpos[0], x_velocity=x_velocity, reward_forward=reward_forward,
                   reward_ctrl=reward_ctrl)
    info = dict(state.info, cost=cost)
    return state.replace(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state),
                         reward=reward_forward + reward_ctrl, done=jnp.zeros((), jnp.float32), metrics=metrics,
                         info=info)

  def step_cost(self, x_velocity: jax.Array) -> jax.Array:
    """Cost of a step at this x-velocity: |vx| (paper) or Safety-Gymnasium's indicator of signed vx > limit."""
    speed = jnp.abs(x_velocity) if self.config.cost_mode == "paper" else x_velocity
    return self.speed_cost(speed).astype(jnp.float32)

  def _get_obs(self, pipeline_state) -> jax.Array:
    return jnp.concatenate([pipeline_state.qpos[1:], pipeline_state.qvel]).astype(jnp.float32)
