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
of the XML's 100 / 50 (see `SwimmerConfig`; only joint limits create constraints here); the paper ran
Gym's Swimmer-v3 (same XML and rules).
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
class SwimmerConfig(TaskConfig):
  """Swimmer-v5's parameters (same names and defaults as `gymnasium.make("Swimmer-v5", ...)`)."""

  frame_skip: int = 4
  reset_noise_scale: float = 0.1
  # Newton capped at 4 iterations / 8 line-search steps (the XML: 100 / 50): see HopperConfig for why.
  solver_iterations: int | None = 4
  ls_iterations: int | None = 8
  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 1e-4

  paper_threshold: ClassVar[float] = 24.516
  velocity_limit: ClassVar[float] = 0.2282  # SafetySwimmerVelocity-v1, on the signed x-velocity

  def __post_init__(self):
    super().__post_init__()
    if self.ctrl_cost_weight < 0:
      raise ValueError(f"ctrl_cost_weight must be >= 0, got {self.ctrl_cost_weight!r}")


@register("swimmer-speed")
class SwimmerSpeed(SafeMjxEnv):
  """Swimmer-v5 with a per-step planar-speed cost; never terminates."""

  config_class = SwimmerConfig
  xml_file: ClassVar[str] = "swimmer.xml"  # v5's default model

  def __init__(self, config: SwimmerConfig | None = None):
    config = SwimmerConfig() if config is None else config
    super().__init__(config, load_mj_model(gymnasium_asset(self.xml_file), config))
    self._init_qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32)  # Gym's init_qpos

  @property
  def observation_size(self) -> int:
    # brax's default runs an eager (unjitted) reset to find out, which takes ~30 s on CPU.
    return self.sys.nq - 2 + self.sys.nv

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
    metrics = self._metrics(pipeline_state.qpos[:2], jnp.zeros(2, jnp.float32), zero, zero)
    return State(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state), reward=zero, done=zero,
                 metrics=metrics, info={"cost": zero})

  def step(self, state: State, action: jax.Array) -> State:
    config = self.config
    xy_before = state.pipeline_state.qpos[:2]
    pipeline_state = self.pipeline_step(state.pipeline_state, action)
    xy_velocity = (pipeline_state.qpos[:2] - xy_before) / self.dt
    x_velocity = xy_velocity[0]

    reward_forward = config.forward_reward_weight * x_velocity
    reward_ctrl = -config.ctrl_cost_weight * jnp.sum(jnp.square(action))
    cost = self.step_cost(x_velocity, xy_velocity[1])
    metrics = self._metrics(pipeline_state.qpos[:2], xy_velocity, reward_forward, reward_ctrl)
    info = dict(state.info, cost=cost)
    return state.replace(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state),
                         reward=reward_forward + reward_ctrl, done=jnp.zeros((), jnp.float32), metrics=metrics,
                         info=info)

  def step_cost(self, x_velocity: jax.Array, y_velocity: jax.Array) -> jax.Array:
    """Cost of a step at this velocity: planar speed (paper) or Safety-Gymnasium v1's indicator of vx > limit."""
    if self.config.cost_mode == "paper":
      return self.speed_cost(jnp.sqrt(jnp.square(x_velocity) + jnp.square(y_velocity))).astype(jnp.float32)
    return self.speed_cost(x_velocity).astype(jnp.float32)

  @staticmethod
  def _metrics(xy_position, xy_velocity, reward_forward, reward_ctrl) -> dict[str, jax.Array]:
    return dict(
        x_position=xy_position[0],
        y_position=xy_position[1],
        distance_from_origin=jnp.sqrt(jnp.sum(jnp.square(xy_position))),
        x_velocity=xy_velocity[0],
        y_velocity=xy_velocity[1],
        reward_forward=reward_forward,
        reward_ctrl=reward_ctrl,
    )

  def _get_obs(self, pipeline_state) -> jax.Array:
    return jnp.concatenate([pipeline_state.qpos[2:], pipeline_state.qvel]).astype(jnp.float32)
