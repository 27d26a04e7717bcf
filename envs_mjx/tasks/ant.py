"""ant-speed: Gymnasium's `Ant-v5` on MJX with the FOCOPS speed cost; plus the free-body locomotion skeleton
that Humanoid and the circle tasks reuse.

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
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import mujoco
from brax.envs.base import State
from mujoco import mjx

from envs_mjx.base import SafeMjxEnv, TaskConfig, gymnasium_asset, load_mj_model
from envs_mjx.physics import PhysicsProfile, fast_profile, task_profiles
from envs_mjx.registry import register

# Ant's geoms that touch the floor in practice (benchmarks/results/contacts.json; docs/envs.md): the four lower
# legs, and the torso, on which a flipped ant rests without ending its episode (38% of random-action steps).
# The upper legs touched in 2.5% of random-action steps and never under trained policies, the hips never.
ANT_FLOOR_GEOMS = ("torso_geom", "left_ankle_geom", "right_ankle_geom", "third_ankle_geom", "fourth_ankle_geom")
# The `fast` candidate that failed the gate (results/cpu-2core/fidelity/ant-speed-candidate.md): Euler without
# eulerdamp (at Ant's 0.01 s timestep Euler alone changes the task), Newton 2 / 8, the floor geoms above.
ANT_FAST_CANDIDATE = fast_profile(ANT_FLOOR_GEOMS, solver_iterations=2, ls_iterations=8)
SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}


def check_range(config: TaskConfig, name: str, strict: bool) -> None:
  """Validates a (low, high) field and stores it as a tuple of floats (lists, e.g. from a CLI, are accepted)."""
  value = getattr(config, name)
  ok = isinstance(value, (tuple, list)) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)
  if not ok or not (value[0] < value[1] if strict else value[0] <= value[1]):
    raise ValueError(f"{name} must be a (low, high) pair of numbers with low {'<' if strict else '<='} high, "
                     f"got {value!r}")
  object.__setattr__(config, name, (float(value[0]), float(value[1])))  # frozen dataclass: normalise once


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
  include_cfrc_ext_in_observation: bool = False  # see the module docstring

  def __post_init__(self):
    super().__post_init__()
    if self.solver not in SOLVERS:
      raise ValueError(f"solver must be one of {tuple(SOLVERS)} (MJX has no PGS), got {self.solver!r}")
    check_range(self, "healthy_z_range", strict=True)
    for name in ("terminate_when_unhealthy", "include_cfrc_ext_in_observation"):
      if not isinstance(getattr(self, name), bool):
        raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")


@dataclasses.dataclass(frozen=True)
class AntRobotConfig(FreeBodyRobotConfig):
  """Ant-v5's physics, reset and termination; shared by ant-speed and ant-circle."""

  frame_skip: int = 5
  reset_noise_scale: float = 0.1
  # The XML asks Newton for 100 iterations / 50 line-search steps; a vmapped MJX solve runs as long as its
  # slowest env. 8/16 gave bit-identical steps to 100/50 from 211 Gym states (4/8 did not: up to 0.08 in the
  # observation) at ~0.4x its CPU step time. fast = gym: ANT_FAST_CANDIDATE failed the fidelity gate's
  # transfer test (its policies score 12-27% more in Gymnasium's model than on it; docs/envs.md).
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      PhysicsProfile(solver_iterations=8, ls_iterations=16), ANT_FAST_CANDIDATE, passed_gate=False)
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

  paper_threshold: ClassVar[float] = 103.115  # FOCOPS Table: discounted (0.99) episode speed cost
  velocity_limit: ClassVar[float] = 2.6222  # Safety-Gymnasium SafetyAntVelocity-v1

  def __post_init__(self):
    super().__post_init__()
    check_nonnegative(self, "forward_reward_weight", "ctrl_cost_weight", "contact_cost_weight", "healthy_reward")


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
    self._dt = float(mj_model.opt.timestep) * config.frame_skip  # Gym's dt; `self.dt` is rounded to float32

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

