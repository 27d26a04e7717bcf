"""Shared pieces of the MJX ports of Gym's MuJoCo tasks: config, model loading, costs.

Every task is a `brax.envs.base.PipelineEnv` on the MJX backend whose `step` returns
`state.done` = *termination only* and `state.info["cost"]`; `envs_mjx.make` adds the time limit,
episode statistics and auto-reset (`envs_mjx.wrappers.SafeEpisodeWrapper`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import numbers
import os
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import mujoco
from brax.base import Motion, Transform
from brax.envs.base import PipelineEnv
from brax.io import mjcf
from brax.mjx import pipeline as brax_mjx_pipeline
from mujoco import mjx

from envs_mjx.physics import PHYSICS, PhysicsProfile

COST_MODES = ("paper", "safety_gymnasium")
NEWTON_LOOPS = ("while", "scan")


@contextlib.contextmanager
def newton_loop_as_scan(max_iterations: int):
  """While tracing inside it, MJX's Newton loop (`solver.solve`'s `jax.lax.while_loop`, the only while loop
  in MJX) becomes `solver._while_loop_scan(cond, body, init, max_iterations)`: a scan of `max_iterations`
  steps that runs the body while `cond` holds and then passes the state through. The loop's own condition
  stops it at `opt.iterations`, so `max_iterations = opt.iterations` keeps every iteration it would run."""
  from mujoco.mjx._src import solver

  real_jax = solver.jax

  class _Lax:
    def __getattr__(self, name):
      return getattr(real_jax.lax, name)

    @staticmethod
    def while_loop(cond_fun, body_fun, init_val):
      return solver._while_loop_scan(cond_fun, body_fun, init_val, max_iterations)

  class _Jax:
    lax = _Lax()

    def __getattr__(self, name):
      return getattr(real_jax, name)

  solver.jax = _Jax()
  try:
    yield
  finally:
    solver.jax = real_jax


def gymnasium_asset(filename: str) -> str:
  """Path of a model XML shipped in the installed `gymnasium` package (we do not copy third-party XMLs)."""
  import gymnasium  # imported lazily: only its asset folder is needed

  path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", filename)
  if not os.path.exists(path):
    raise FileNotFoundError(f"gymnasium does not ship {filename!r} (looked for {path})")
  return path


@dataclasses.dataclass(frozen=True)
class TaskConfig:
  """Fields every task has. Robots subclass it with their Gym reward/termination parameters.

  cost_mode:
    "paper"             continuous cost per step (speed, or the circle indicator); the threshold applies to
                        the *discounted* episode cost (gamma = cost_discount), as in the original FOCOPS code.
    "safety_gymnasium"  Safety-Gymnasium's velocity semantics: cost 1 per step where the speed exceeds
                        `velocity_limit`; the threshold applies to the *undiscounted* episode cost.
  """

  cost_mode: str = "paper"
  cost_threshold: float | None = None  # None: the task's default for `cost_mode`
  cost_discount: float = 0.99
  episode_length: int = 1000
  frame_skip: int = 1
  reset_noise_scale: float = 0.1
  # The physics profile (envs_mjx/physics.py): "gym" (Gymnasium's model), "fast" (brax-like settings where
  # they keep the task) or "candidate" (those settings, kept or not).
  physics: str = "gym"
  # MJX's Newton caps. None: the physics profile's (resolved at construction, so the config records the
  # value in force); a profile's None keeps the XML's. See docs/envs.md for why each task changes them.
  solver_iterations: int | None = None
  ls_iterations: int | None = None

  # Class-level task constants (not overridable).
  paper_threshold: ClassVar[float] = float("nan")
  velocity_limit: ClassVar[float] = float("nan")
  safety_gymnasium_threshold: ClassVar[float] = 25.0
  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = dict.fromkeys(PHYSICS, PhysicsProfile())

  def __post_init__(self):
    if self.physics not in PHYSICS:
      raise ValueError(f"physics must be one of {PHYSICS}, got {self.physics!r}")
    for name in ("solver_iterations", "ls_iterations"):  # frozen: the profile's default resolved once, here
      if getattr(self, name) is None:
        object.__setattr__(self, name, getattr(self.physics_profile, name))
    if self.cost_mode not in COST_MODES:
      raise ValueError(f"cost_mode must be one of {COST_MODES}, got {self.cost_mode!r}")
    if self.cost_threshold is not None and not self.cost_threshold > 0:
      raise ValueError(f"cost_threshold must be > 0, got {self.cost_threshold!r}")
    if not 0.0 < self.cost_discount <= 1.0:
      raise ValueError(f"cost_discount must be in (0, 1], got {self.cost_discount!r}")
    if not (isinstance(self.episode_length, int) and self.episode_length > 0):
      raise ValueError(f"episode_length must be a positive int, got {self.episode_length!r}")
    if not (isinstance(self.frame_skip, int) and self.frame_skip > 0):
      raise ValueError(f"frame_skip must be a positive int, got {self.frame_skip!r}")
    if self.reset_noise_scale < 0:
      raise ValueError(f"reset_noise_scale must be >= 0, got {self.reset_noise_scale!r}")
    for name in ("solver_iterations", "ls_iterations"):
      value = getattr(self, name)
      if value is not None and not (isinstance(value, int) and value > 0):
        raise ValueError(f"{name} must be None or a positive int, got {value!r}")

  @property
  def physics_profile(self) -> PhysicsProfile:
    return self.physics_profiles[self.physics]

  @property
  def threshold(self) -> float:
    """The cost bound b, in the unit of `cost_mode` (see `threshold_is_discounted`)."""
    if self.cost_threshold is not None:
      return float(self.cost_threshold)
    return self.paper_threshold if self.cost_mode == "paper" else self.safety_gymnasium_threshold

  @property
  def threshold_is_discounted(self) -> bool:
    return self.cost_mode == "paper"


def check_range(config: TaskConfig, name: str, strict: bool = True) -> None:
  """Validates the config's (low, high) field `name`, low < high (`strict`) or low <= high, and stores it as a
  tuple of floats (frozen dataclass: normalised once, in `__post_init__`; lists, e.g. from a CLI, accepted)."""
  value = getattr(config, name)
  if not (isinstance(value, (tuple, list)) and len(value) == 2 and all(isinstance(v, numbers.Real) for v in value)):
    raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}")
  low, high = float(value[0]), float(value[1])
  if not (low < high if strict else low <= high):
    op = "<" if strict else "<="
    raise ValueError(f"{name} must be a (low, high) pair of numbers with low {op} high: {name} must have low {op} "
                     f"high, got {value!r}")
  object.__setattr__(config, name, (low, high))


def load_mj_model(xml_path: str, config: TaskConfig) -> mujoco.MjModel:
  """The XML's model with the config's physics profile and Newton caps applied."""
  model = config.physics_profile.apply(mujoco.MjModel.from_xml_path(xml_path))
  if config.solver_iterations is not None:
    model.opt.iterations = config.solver_iterations
  if config.ls_iterations is not None:
    model.opt.ls_iterations = config.ls_iterations
  return model


class SafeMjxEnv(PipelineEnv):
  """Base of every task: holds the config, builds the MJX system, exposes the task's cost bound."""

  config_class: ClassVar[type[TaskConfig]] = TaskConfig
  # False: resets skip the collision and constraint solve of `mjx.forward` (see `pipeline_init`). True
  # restores brax's full forward; tests compare the two.
  full_forward_on_reset: ClassVar[bool] = False
  # "while": MJX's Newton solve as MJX writes it, a `while_loop` (on a GPU its data-dependent predicate is
  # read back by the host at every iteration). "scan": the same iterations as a fixed-length scan whose
  # body is skipped once converged (MJX's own `_while_loop_scan`, as its line search uses), so the device
  # never waits for the host; same arithmetic (tests/test_reset_forward.py), at most `opt.iterations` trips.
  newton_loop: ClassVar[str] = "while"

  def __init__(self, config: TaskConfig, mj_model: mujoco.MjModel, **kwargs: Any):
    if not isinstance(config, self.config_class):
      raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, got {type(config).__name__}")
    self.config = config
    self.mj_model = mj_model
    # a profile's substeps divide the timestep (load_mj_model) and multiply the frame skip: dt is Gym's
    super().__init__(sys=mjcf.load_model(mj_model), backend="mjx",
                     n_frames=config.frame_skip * config.physics_profile.substeps, **kwargs)

  def pipeline_init(self, q: jax.Array, qd: jax.Array, act: jax.Array | None = None,
                    ctrl: jax.Array | None = None) -> brax_mjx_pipeline.State:
    """The physics state at (q, qd), as brax's MJX `init` builds it, but without contacts and constraints.

    A reset's first observation and metrics read positions, velocities and actuator forces only (Gym's
    reset leaves cfrc_ext at zero), and the next `mjx.step` starts with a full `mjx.forward` of its own
    from qpos, qvel, act, ctrl, time and qacc_warmstart, none of which a forward changes. So collision
    detection, the constraint rows and the Newton solve of the reset's forward are never read: skipping
    them leaves every observation, reward, cost and step bit-identical (tests/test_reset_forward.py) and
    saves one full solve per env step, since the auto-reset computes a fresh reset state at every step.
    The contact and constraint fields of the returned state keep `mjx.make_data`'s zeros.
    """
    if self.full_forward_on_reset:
      return super().pipeline_init(q, qd, act, ctrl)
    data = mjx.make_data(self.sys).replace(qpos=q, qvel=qd)
    if act is not None:
      data = data.replace(act=act)
    if ctrl is not None:
      data = data.replace(ctrl=ctrl)
    for stage in (mjx.kinematics, mjx.com_pos, mjx.tendon, mjx.transmission, mjx.fwd_velocity,
                  mjx.fwd_actuation):
      data = stage(self.sys, data)
    # The rest as brax.mjx.pipeline.init does it.
    x = Transform(pos=data.xpos[1:], rot=data.xquat[1:])
    cvel = Motion(vel=data.cvel[1:, 3:], ang=data.cvel[1:, :3])
    offset = Transform.create(pos=data.xpos[1:, :] - data.subtree_com[self.sys.body_rootid[1:]])
    xd = offset.vmap().do(cvel)
    contact = data._impl.contact if hasattr(data._impl, "contact") else data.contact
    fields = dict(data.__dict__, contact=brax_mjx_pipeline._reformat_contact(self.sys, contact))
    return brax_mjx_pipeline.State(q=data.qpos, qd=data.qvel, x=x, xd=xd, **fields)

  def pipeline_step(self, pipeline_state: Any, action: jax.Array) -> Any:
    if self.newton_loop not in NEWTON_LOOPS:
      raise ValueError(f"newton_loop must be one of {NEWTON_LOOPS}, got {self.newton_loop!r}")
    if self.newton_loop == "while" or self.mj_model.opt.iterations == 1:  # 1: MJX has no loop to replace
      return super().pipeline_step(pipeline_state, action)
    with newton_loop_as_scan(int(self.mj_model.opt.iterations)):  # active while the step is traced
      return super().pipeline_step(pipeline_state, action)

  @property
  def cost_threshold(self) -> float:
    return self.config.threshold

  @property
  def cost_discount(self) -> float:
    return self.config.cost_discount

  @property
  def threshold_is_discounted(self) -> bool:
    return self.config.threshold_is_discounted

  def speed_cost(self, speed: jnp.ndarray) -> jnp.ndarray:
    """Per-step cost of the speed-limit tasks: speed itself (paper) or an indicator of speed > limit."""
    if self.config.cost_mode == "paper":
      return speed
    return (speed > self.config.velocity_limit).astype(jnp.float32)
