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
of the XML's 100 / 50 (see `HopperConfig`); the paper ran Gym's Hopper-v3 (same XML, v3's rules:
survive reward also on the terminal step).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from brax.envs.base import State

from envs_mjx import register
from envs_mjx.base import SafeMjxEnv, TaskConfig, gymnasium_asset, load_mj_model


def check_range(name: str, value: tuple[float, float]) -> tuple[float, float]:
  """A (low, high) pair with low < high, as a tuple of floats (lists are accepted)."""
  if not (isinstance(value, (tuple, list)) and len(value) == 2):
    raise ValueError(f"{name} must be a (low, high) pair, got {value!r}")
  low, high = float(value[0]), float(value[1])
  if not low < high:
    raise ValueError(f"{name} must have low < high, got {value!r}")
  return (low, high)


@dataclasses.dataclass(frozen=True)
class HopperConfig(TaskConfig):
  """Hopper-v5's parameters (same names and defaults as `gymnasium.make("Hopper-v5", ...)`)."""

  frame_skip: int = 4
  reset_noise_scale: float = 5e-3
  # Newton solver capped at 4 iterations / 8 line-search steps (the XML: 100 / 50). A vmapped solver loop
  # runs until its slowest env stops, and float32 MJX seldom meets the XML's 1e-8 tolerance, so the cap
  # sets the cost. CPU, batch 64, ms per step at 100/50, 8/16, 4/8: hopper 173, 67, 44; walker2d 255,
  # 102, 61; halfcheetah 114, 36, 34; swimmer 16, 11, 10. MuJoCo's own Newton needs <= 4 iterations in
  # >99.99% of the substeps of random-action episodes; against Gym as shipped, float32 MJX with 4 / 8
  # stays as close as with 100 / 50 on 80 hopper, 16 halfcheetah and 16 swimmer episodes, while 1 of 16
  # and 1 of 64 walker2d episodes part from it a few steps earlier (tests/test_parity_planar.py).
  solver_iterations: int | None = 4
  ls_iterations: int | None = 8
  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 1e-3
  healthy_reward: float = 1.0
  terminate_when_unhealthy: bool = True
  healthy_state_range: tuple[float, float] = (-100.0, 100.0)
  healthy_z_range: tuple[float, float] = (0.7, float("inf"))
  healthy_angle_range: tuple[float, float] = (-0.2, 0.2)

  paper_threshold: ClassVar[float] = 82.748
  velocity_limit: ClassVar[float] = 0.7402  # SafetyHopperVelocity-v1

  def __post_init__(self):
    super().__post_init__()
    if self.ctrl_cost_weight < 0:
      raise ValueError(f"ctrl_cost_weight must be >= 0, got {self.ctrl_cost_weight!r}")
    for name in ("healthy_state_range", "healthy_z_range", "healthy_angle_range"):
      object.__setattr__(self, name, check_range(name, getattr(self, name)))


@register("hopper-speed")
class HopperSpeed(SafeMjxEnv):
  """Hopper-v5 with a per-step speed cost; `step` returns done = termination only."""

  config_class = HopperConfig
  xml_file: ClassVar[str] = "hopper.xml"  # v5's default model

  def __init__(self, config: HopperConfig | None = None):
    config = HopperConfig() if config is None else config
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

  def step_cost(self, x_velocity: jax.Array) -> jax.Array:
    """Cost of a step at this x-velocity: |vx| (paper) or Safety-Gymnasium's indicator of signed vx > limit."""
    speed = jnp.abs(x_velocity) if self.config.cost_mode == "paper" else x_velocity
    return self.speed_cost(speed).astype(jnp.float32)

  def _get_obs(self, pipeline_state) -> jax.Array:
    velocity = jnp.clip(pipeline_state.qvel, -10.0, 10.0)
    return jnp.concatenate([pipeline_state.qpos[1:], velocity]).astype(jnp.float32)
