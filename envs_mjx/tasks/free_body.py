"""The free-body locomotion skeleton shared by the robots on a free joint (Ant, Humanoid) and their tasks
(speed: ant.py, humanoid.py; circle: circle.py): the robot config's solver and episode-end settings, the
reset/step skeleton with its robot and task hooks, and the Gym v5 speed task as a mixin.

Contact forces (cfrc_ext) are computed only where an option needs them (`needs_contact_forces`): the paper's
Gym v3 on mujoco-py >= 2.0 had them all zero (openai/gym#1636), so the tasks default them off (ant.py).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import mujoco
from brax.envs.base import State
from mujoco import mjx

from envs_mjx.base import SafeMjxEnv, TaskConfig, check_range, gymnasium_asset, load_mj_model

SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}


def check_nonnegative(config: TaskConfig, *names: str) -> None:
  for name in names:
    value = getattr(config, name)
    if not (isinstance(value, (int, float)) and value >= 0):
      raise ValueError(f"{name} must be a number >= 0, got {value!r}")


@dataclasses.dataclass(frozen=True)
class FreeBodyRobotConfig(TaskConfig):
  """Physics and episode-end settings of a robot on a free joint (Ant, Humanoid); no reward weights."""

  solver: str = "newton"  # MJX implements Newton and CG only
  terminate_when_unhealthy: bool = True
  healthy_z_range: tuple[float, float] = (0.0, 1.0)
  include_cfrc_ext_in_observation: bool = False  # off by default: see the module docstring

  def __post_init__(self):
    super().__post_init__()
    if self.solver not in SOLVERS:
      raise ValueError(f"solver must be one of {tuple(SOLVERS)} (MJX has no PGS), got {self.solver!r}")
    check_range(self, "healthy_z_range", strict=True)
    for name in ("terminate_when_unhealthy", "include_cfrc_ext_in_observation"):
      if not isinstance(getattr(self, name), bool):
        raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")


class FreeBodyLocomotionEnv(SafeMjxEnv):
  """Reset/step skeleton of a robot on a free joint; robots fill in physics hooks, tasks the reward hooks.

  Robot hooks: `_sample_initial_state`, `_planar_position`, `_is_healthy`, `_extra_observation`.
  Task hooks: `_task_terms` (reward, cost, metrics) and `_zero_task_metrics`; `exclude_current_positions`.
  """

  xml_file: ClassVar[str] = ""
  exclude_current_positions: ClassVar[bool] = True  # drop qpos[0:2] (x, y of the root) from the observation

  def __init__(self, config: TaskConfig | None = None):
    config = self.config_class() if config is None else config
    mj_model = load_mj_model(gymnasium_asset(self.xml_file), config)
    mj_model.opt.solver = SOLVERS[config.solver]
    self._prepare_model(mj_model, config)
    super().__init__(config, mj_model)
    self._init_qpos = jnp.asarray(mj_model.qpos0, jnp.float32)  # Gym's init_qpos is the model's qpos0
    self._init_qvel = jnp.zeros(mj_model.nv, jnp.float32)
    self._dt = float(mj_model.opt.timestep) * self._n_frames  # Gym's dt; `self.dt` is rounded to float32

  def _prepare_model(self, mj_model: mujoco.MjModel, config: TaskConfig) -> None:
    """Model edits a robot needs beyond the solver settings (none by default)."""

  @property
  def needs_contact_forces(self) -> bool:
    return self.config.include_cfrc_ext_in_observation

  # ---- robot hooks ----
  def _sample_initial_state(self, rng: jax.Array) -> tuple[jax.Array, jax.Array]:
    raise NotImplementedError

  def _planar_position(self, data: mjx.Data) -> jax.Array:
    raise NotImplementedError

  def _is_healthy(self, data: mjx.Data) -> jax.Array:
    raise NotImplementedError

  def _extra_observation(self, data: mjx.Data, cfrc_ext: jax.Array) -> list[jax.Array]:
    """Observation parts after qpos, qvel."""
    raise NotImplementedError

  # ---- task hooks ----
  def _task_terms(self, data: mjx.Data, action: jax.Array, xy: jax.Array, velocity: jax.Array,
                  healthy: jax.Array, cfrc_ext: jax.Array) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
    raise NotImplementedError

  def _zero_task_metrics(self) -> dict[str, jax.Array]:
    raise NotImplementedError

  # ---- brax Env ----
  @property
  def observation_size(self) -> int:
    # Static, so that asking for it does not run an un-jitted reset (minutes for Humanoid on CPU).
    m = self.mj_model
    size = m.nq - 2 * self.exclude_current_positions + m.nv + self._extra_observation_size()
    if self.config.include_cfrc_ext_in_observation:
      size += 6 * (m.nbody - 1)
    return size

  def _extra_observation_size(self) -> int:
    raise NotImplementedError

  def _contact_forces(self, data: mjx.Data) -> jax.Array:
    """cfrc_ext (nbody, 6); zeros unless an option uses it (then computed as Gym v5 does after mj_step)."""
    if not self.needs_contact_forces:
      return jnp.zeros((self.mj_model.nbody, 6), jnp.float32)
    return mjx.rne_postconstraint(self.sys, data)._impl.cfrc_ext

  def _observation(self, data: mjx.Data, qpos: jax.Array, cfrc_ext: jax.Array) -> jax.Array:
    position = qpos[2:] if self.exclude_current_positions else qpos
    parts = [position, data.qvel, *self._extra_observation(data, cfrc_ext)]
    return jnp.concatenate([jnp.ravel(p) for p in parts]).astype(jnp.float32)

  def reset(self, rng: jax.Array) -> State:
    return self.reset_to(*self._sample_initial_state(rng))

  def reset_to(self, qpos: jax.Array, qvel: jax.Array) -> State:
    """The state with these joint positions and velocities, as Gym's `set_state` makes it."""
    qpos = jnp.asarray(qpos, jnp.float32)
    qvel = jnp.asarray(qvel, jnp.float32)
    data = self.pipeline_init(qpos, qvel)
    # MJX's kinematics writes the normalised root quaternion back into qpos; MuJoCo (and so Gym) keeps the
    # noisy one until the first step, so the first observation shows the sampled qpos. Dynamics are the same.
    # Gym's reset calls mj_forward only, which leaves cfrc_ext at zero: so does ours.
    cfrc_ext = jnp.zeros((self.mj_model.nbody, 6), jnp.float32)
    obs = self._observation(data, qpos, cfrc_ext)
    zero = jnp.zeros((), jnp.float32)
    metrics = self._position_metrics(data, self._planar_position(data), jnp.zeros(2, jnp.float32))
    metrics.update(self._zero_task_metrics())
    return State(data, obs, zero, zero, metrics, {"cost": zero})

  def step(self, state: State, action: jax.Array) -> State:
    data0 = state.pipeline_state
    xy_before = self._planar_position(data0)
    data = self.pipeline_step(data0, action)
    xy_after = self._planar_position(data)
    velocity = (xy_after - xy_before) / self._dt
    healthy = self._is_healthy(data)
    cfrc_ext = self._contact_forces(data)
    reward, cost, task_metrics = self._task_terms(data, action, xy_after, velocity, healthy, cfrc_ext)
    obs = self._observation(data, data.qpos, cfrc_ext)
    done = (1.0 - healthy) if self.config.terminate_when_unhealthy else jnp.zeros((), jnp.float32)
    # Keys a caller's wrapper added (brax's EvalWrapper adds "reward") stay, as brax's own envs keep them.
    metrics = {**state.metrics, **self._position_metrics(data, xy_after, velocity), **task_metrics}
    info = dict(state.info, cost=cost.astype(jnp.float32))
    return state.replace(pipeline_state=data, obs=obs, reward=reward.astype(jnp.float32),
                         done=done.astype(jnp.float32), metrics=metrics, info=info)

  def _position_metrics(self, data: mjx.Data, xy: jax.Array, velocity: jax.Array) -> dict[str, jax.Array]:
    # As Gym v5's info: positions from qpos (the root), velocities of the reward's reference point.
    return {
        "x_position": data.qpos[0],
        "y_position": data.qpos[1],
        "distance_from_origin": jnp.linalg.norm(data.qpos[0:2]),
        "x_velocity": velocity[0],
        "y_velocity": velocity[1],
    }


class SpeedTask:
  """Mixin: Gym v5's locomotion reward and the speed cost, for a robot config with v5's reward weights."""

  def _contact_cost(self, cfrc_ext: jax.Array) -> jax.Array:
    raise NotImplementedError

  @property
  def needs_contact_forces(self) -> bool:
    return self.config.include_cfrc_ext_in_observation or self.config.contact_cost_weight > 0

  def _task_terms(self, data, action, xy, velocity, healthy, cfrc_ext):
    c = self.config
    forward = c.forward_reward_weight * velocity[0]
    survive = c.healthy_reward * healthy
    ctrl_cost = c.ctrl_cost_weight * jnp.sum(jnp.square(action))
    contact_cost = self._contact_cost(cfrc_ext) if c.contact_cost_weight > 0 else jnp.zeros((), jnp.float32)
    reward = forward + survive - ctrl_cost - contact_cost
    cost = self.speed_cost(jnp.sqrt(velocity[0] ** 2 + velocity[1] ** 2))
    metrics = {"reward_forward": forward, "reward_ctrl": -ctrl_cost, "reward_contact": -contact_cost,
               "reward_survive": survive}
    return reward, cost, metrics

  def _zero_task_metrics(self):
    zero = jnp.zeros((), jnp.float32)
    return {"reward_forward": zero, "reward_ctrl": zero, "reward_contact": zero, "reward_survive": zero}
