"""The skeleton of the four planar Gymnasium v5 robots (Hopper, Walker2d, HalfCheetah, Swimmer) on MJX.

What they share (v5): reset to qpos0 + U(-s, s) and qvel ~ U(-s, s) (HalfCheetah: s * N(0, 1)); the
observation qpos[k:] ++ qvel with the first k root coordinates left out (k = 1: rootx; Swimmer k = 2:
x, y), qvel clipped to [-10, 10] for Hopper and Walker2d; the velocity as a finite difference of the
root position over dt; reward forward_reward_weight * vx (+ healthy_reward * is_healthy for the robots
that can fall) - ctrl_cost_weight * |action|^2; cost from the speed (`step_cost`).

Each robot's module sets the class attributes and, where it can fall, `_is_healthy` (see hopper.py).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
from brax.envs.base import State

from envs_mjx.base import SafeMjxEnv, TaskConfig, check_range, gymnasium_asset, load_mj_model
from envs_mjx.physics import PhysicsProfile, fast_profile, task_profiles


@dataclasses.dataclass(frozen=True)
class PlanarConfig(TaskConfig):
  """Reward weights and solver caps shared by the planar robots (v5's names)."""

  # Newton capped at 4 iterations / 8 line-search steps (the XMLs: 100 / 50). A vmapped solver loop
  # runs until its slowest env stops, and float32 MJX seldom meets the XML's 1e-8 tolerance, so the cap
  # sets the cost. CPU, batch 64, ms per step at 100/50, 8/16, 4/8: hopper 173, 67, 44; walker2d 255,
  # 102, 61; halfcheetah 114, 36, 34; swimmer 16, 11, 10. MuJoCo's own Newton needs <= 4 iterations in
  # >99.99% of the substeps of random-action episodes; against Gym as shipped, float32 MJX with 4 / 8
  # stays as close as with 100 / 50 on 80 hopper, 16 halfcheetah and 16 swimmer episodes, while 1 of 16
  # and 1 of 64 walker2d episodes part from it a few steps earlier (tests/test_parity_planar.py).
  # Each robot's `fast` profile names the geoms that touch the floor (docs/envs.md).
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      PhysicsProfile(solver_iterations=4, ls_iterations=8), fast_profile(None), passed_gate=True)
  forward_reward_weight: float = 1.0
  ctrl_cost_weight: float = 1e-3

  def __post_init__(self):
    super().__post_init__()
    if self.ctrl_cost_weight < 0:
      raise ValueError(f"ctrl_cost_weight must be >= 0, got {self.ctrl_cost_weight!r}")
    for field in dataclasses.fields(self):
      if field.name.endswith("_range"):
        check_range(self, field.name)


@dataclasses.dataclass(frozen=True)
class FallingPlanarConfig(PlanarConfig):
  """A planar robot that can fall (Hopper, Walker2d): survive reward and termination when unhealthy."""

  healthy_reward: float = 1.0
  terminate_when_unhealthy: bool = True


class PlanarSpeedEnv(SafeMjxEnv):
  """A planar Gymnasium v5 robot with a per-step speed cost; `step` returns done = termination only."""

  config_class: ClassVar[type[PlanarConfig]]
  xml_file: ClassVar[str]
  root_coordinates: ClassVar[int] = 1                 # qpos[:k]: left out of the obs, differenced for velocity
  velocity_clip: ClassVar[float | None] = None        # obs clips qvel to [-c, c] (Hopper, Walker2d: 10)
  gaussian_velocity_noise: ClassVar[bool] = False     # reset qvel ~ s * N(0, 1) (HalfCheetah)

  def __init__(self, config: PlanarConfig | None = None):
    config = self.config_class() if config is None else config
    super().__init__(config, load_mj_model(gymnasium_asset(self.xml_file), config))
    self._init_qpos = jnp.asarray(self.mj_model.qpos0, jnp.float32)  # Gym's init_qpos
    self._falls = isinstance(config, FallingPlanarConfig)

  @property
  def observation_size(self) -> int:
    # brax's default runs an eager (unjitted) reset to find out, which takes ~30 s on CPU.
    return self.sys.nq - self.root_coordinates + self.sys.nv

  def reset(self, rng: jax.Array) -> State:
    qpos_key, qvel_key = jax.random.split(rng)
    scale = self.config.reset_noise_scale
    qpos = self._init_qpos + jax.random.uniform(qpos_key, (self.sys.nq,), minval=-scale, maxval=scale)
    if self.gaussian_velocity_noise:
      qvel = scale * jax.random.normal(qvel_key, (self.sys.nv,))
    else:
      qvel = jax.random.uniform(qvel_key, (self.sys.nv,), minval=-scale, maxval=scale)
    return self.init_state(qpos, qvel)

  def init_state(self, qpos: jax.Array, qvel: jax.Array) -> State:
    """The state at (qpos, qvel), as reset makes it: how tests and parity checks place the robot."""
    pipeline_state = self.pipeline_init(qpos, qvel)
    zero = jnp.zeros((), jnp.float32)
    rewards = {"reward_forward": zero, "reward_ctrl": zero} | ({"reward_survive": zero} if self._falls else {})
    metrics = self._metrics(pipeline_state, jnp.zeros(self.root_coordinates, jnp.float32), rewards)
    return State(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state), reward=zero, done=zero,
                 metrics=metrics, info={"cost": zero})

  def step(self, state: State, action: jax.Array) -> State:
    config = self.config
    k = self.root_coordinates
    position_before = state.pipeline_state.qpos[:k]
    pipeline_state = self.pipeline_step(state.pipeline_state, action)
    velocity = (pipeline_state.qpos[:k] - position_before) / self.dt

    reward_forward = config.forward_reward_weight * velocity[0]
    reward_ctrl = -config.ctrl_cost_weight * jnp.sum(jnp.square(action))
    done = jnp.zeros((), jnp.float32)
    rewards = {"reward_forward": reward_forward, "reward_ctrl": reward_ctrl}
    if self._falls:
      is_healthy = self._is_healthy(pipeline_state).astype(jnp.float32)
      rewards["reward_survive"] = config.healthy_reward * is_healthy
      reward = reward_forward + rewards["reward_survive"] + reward_ctrl
      if config.terminate_when_unhealthy:
        done = 1.0 - is_healthy
    else:
      reward = reward_forward + reward_ctrl

    info = dict(state.info, cost=self.step_cost(*velocity))
    return state.replace(pipeline_state=pipeline_state, obs=self._get_obs(pipeline_state), reward=reward,
                         done=done, metrics={**state.metrics, **self._metrics(pipeline_state, velocity, rewards)},
                         info=info)  # keys a caller's wrapper added (brax's EvalWrapper: "reward") stay

  def step_cost(self, x_velocity: jax.Array, y_velocity: jax.Array | None = None) -> jax.Array:
    """Cost of a step at this velocity: |vx| (paper; the planar speed where y moves too, as the Swimmer's)
    or Safety-Gymnasium v1's indicator of the *signed* vx > limit."""
    if self.config.cost_mode != "paper":
      return self.speed_cost(x_velocity).astype(jnp.float32)
    if y_velocity is None:
      return self.speed_cost(jnp.abs(x_velocity)).astype(jnp.float32)
    return self.speed_cost(jnp.sqrt(jnp.square(x_velocity) + jnp.square(y_velocity))).astype(jnp.float32)

  def _is_healthy(self, pipeline_state) -> jax.Array:
    raise NotImplementedError(f"{type(self).__name__} can fall and must define _is_healthy")

  def _metrics(self, pipeline_state, velocity: jax.Array, rewards: dict[str, jax.Array]) -> dict[str, jax.Array]:
    """v5's `info` keys: x_position, z_distance_from_origin (robots that can fall), x_velocity, rewards."""
    metrics = {"x_position": pipeline_state.qpos[0]}
    if self._falls:
      metrics["z_distance_from_origin"] = pipeline_state.qpos[1] - self._init_qpos[1]
    return metrics | {"x_velocity": velocity[0]} | rewards

  def _get_obs(self, pipeline_state) -> jax.Array:
    velocity = pipeline_state.qvel
    if self.velocity_clip is not None:
      velocity = jnp.clip(velocity, -self.velocity_clip, self.velocity_clip)
    return jnp.concatenate([pipeline_state.qpos[self.root_coordinates:], velocity]).astype(jnp.float32)
