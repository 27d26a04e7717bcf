"""Sim-to-sim: the same policy on Gymnasium's CPU MuJoCo version of an MJX task (MuJoCo, float64).

    gym_env = make_gym_env(env_name, task, physics="matched")   # task: the bare MJX task (env.env)
    episodes = run_gym_episodes(task, gym_env, policy, seeds, episodes, stochastic, episode_length, gamma)

The Gymnasium env is the one the parity tests compare with (tests/test_parity_*.py): the `*-v5` id of the
robot, built with the task config's fields that Gymnasium's constructor has (reward weights, healthy
ranges, reset noise, frame skip, contact forces off for Ant/Humanoid as in our default) and the task's
XML. physics="matched" also copies what the task's `gym` physics profile changes in the model (solver type
and iteration caps, Humanoid's contact filter when self_collisions is off) so that what differs is only
MJX/float32 vs MuJoCo/float64; physics="shipped" leaves Gymnasium's model as it ships (the XMLs' 100/50
iterations, Humanoid's PGS solver). Either way Gymnasium keeps its own integrator and collisions: a policy
trained under the `fast` profile is played in Gymnasium's model, which is the fidelity gate of docs/envs.md.

The circle tasks have no Gymnasium id: ant-circle / humanoid-circle play in the robot's Ant-v5 / Humanoid-v5,
built as above but with the root's x, y kept in the observation (29 / 272 numbers), inside `CircleGymEnv`,
which swaps in circle.py's reward and cost (`circle_reward_and_cost` in NumPy, of the reference point and
Gymnasium's own finite-difference velocity of it) and its reset (root x, y on the circle at a uniform random
angle). Dynamics and termination stay Gymnasium's; tests/test_parity_3d.py checks the whole against MJX.

`focops eval` starts the Gymnasium episodes from the MJX episodes' initial states and gives the stochastic
ones the same N(0, 1) draws, so episode i of each backend has the same start and, step for step, the same
noise: per-episode differences (`evaluate.paired_difference`) are then the simulators' alone.

Cost per step: the task's own rule applied to Gymnasium's finite-difference velocities in `info`
(`step_cost`), checked against the task's JAX rule in tests/test_evaluate.py; circle tasks: `CircleGymEnv`'s
cost in `info`. Episodes end at Gymnasium's termination or at the MJX task's `episode_length`; the
discounted cost uses the task's cost_discount (0.995 for the circle tasks).
Observations are cast to float32 before the policy sees them, as MJX's are.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any, Sequence

import numpy as np

from focops_jax.numpy_policy import NumpyPolicy

# The Gymnasium env each MJX task is played in: the task's port, or for a circle task its robot's, wrapped in
# `CircleGymEnv` (Gymnasium has no circle task).
GYM_IDS = {"ant-speed": "Ant-v5", "halfcheetah-speed": "HalfCheetah-v5", "hopper-speed": "Hopper-v5",
           "humanoid-speed": "Humanoid-v5", "swimmer-speed": "Swimmer-v5", "walker2d-speed": "Walker2d-v5",
           "ant-circle": "Ant-v5", "humanoid-circle": "Humanoid-v5"}
PHYSICS = ("matched", "shipped")


def gym_id(env_name: str) -> str:
  if env_name not in GYM_IDS:
    raise ValueError(f"--backend gymnasium: {env_name!r} has no Gymnasium counterpart; the ones that do: "
                     f"{', '.join(sorted(GYM_IDS))}")
  return GYM_IDS[env_name]


def gym_kwargs(task: Any, gym_class: type) -> dict[str, Any]:
  """The task config's fields that Gymnasium's constructor takes (same names by design), plus the XML."""
  from envs_mjx.base import gymnasium_asset

  accepted = set(inspect.signature(gym_class.__init__).parameters)
  config = task.config
  kwargs = {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.name in accepted}
  kwargs["xml_file"] = gymnasium_asset(task.xml_file)
  if "include_cfrc_ext_in_observation" in accepted:
    kwargs.setdefault("include_cfrc_ext_in_observation", False)
  if hasattr(task, "exclude_current_positions"):  # Ant, Humanoid: the circle tasks keep the root's x, y
    kwargs["exclude_current_positions_from_observation"] = task.exclude_current_positions
  return kwargs


def make_gym_env(env_name: str, task: Any, physics: str = "matched") -> Any:
  """Gymnasium's env for `task` (unwrapped: the episode limit is the MJX task's, applied by the runner)."""
  import gymnasium
  from gymnasium.envs.registration import load_env_creator

  if physics not in PHYSICS:
    raise ValueError(f"--gym-physics: expected one of {', '.join(PHYSICS)}, got {physics!r}")
  name = gym_id(env_name)
  gym_class = load_env_creator(gymnasium.spec(name).entry_point)
  env = gymnasium.make(name, **gym_kwargs(task, gym_class)).unwrapped
  if is_circle(task):
    env = CircleGymEnv(env, task.config.circle_radius, task.config.x_limit)
  ours, theirs = gym_profile_model(task), env.model
  if (ours.nq, ours.nv, ours.ngeom, ours.nu) != (theirs.nq, theirs.nv, theirs.ngeom, theirs.nu):
    raise ValueError(f"{name}'s model differs from {env_name}'s (nq, nv, ngeom, nu): "
                     f"{(theirs.nq, theirs.nv, theirs.ngeom, theirs.nu)} vs {(ours.nq, ours.nv, ours.ngeom, ours.nu)}")
  if physics == "matched":
    theirs.opt.solver, theirs.opt.iterations, theirs.opt.ls_iterations = (ours.opt.solver, ours.opt.iterations,
                                                                          ours.opt.ls_iterations)
    theirs.geom_contype[:], theirs.geom_conaffinity[:] = ours.geom_contype, ours.geom_conaffinity
  size = int(np.prod(env.observation_space.shape))
  if size != int(task.observation_size):
    raise ValueError(f"{name} observes {size} numbers, {env_name} {task.observation_size}: not the same task")
  return env


def gym_profile_model(task: Any) -> Any:
  """The task's MjModel under the `gym` physics profile, whatever profile `task` runs: what "matched" copies."""
  if task.config.physics == "gym":
    return task.mj_model
  # solver caps back to None: resolved again from the gym profile, not kept at the fast profile's
  config = dataclasses.replace(task.config, physics="gym", solver_iterations=None, ls_iterations=None)
  return type(task)(config).mj_model


def step_cost(task: Any, info: dict[str, Any]) -> float:
  """The task's per-step cost from Gymnasium's `info` velocities (see each task's `step_cost`/`speed_cost`):
  paper mode: |vx| (hopper, walker2d, halfcheetah) or sqrt(vx^2 + vy^2) (swimmer, ant, humanoid);
  Safety-Gymnasium mode: 1(signed vx > limit) for the planar robots, 1(planar speed > limit) for Ant/Humanoid.
  Circle tasks: `CircleGymEnv`'s cost in `info`, 1(|x| > x_limit) of the reference point."""
  from envs_mjx.tasks.planar import PlanarSpeedEnv

  if is_circle(task):
    return float(info["cost"])
  vx, vy = float(info["x_velocity"]), float(info.get("y_velocity", 0.0))
  planar_robot = isinstance(task, PlanarSpeedEnv)
  paper = task.config.cost_mode == "paper"
  if planar_robot and not paper:
    value = vx  # Safety-Gymnasium v1 compares the signed x-velocity for these robots
  elif planar_robot and task.root_coordinates == 1:
    value = abs(vx)
  else:
    value = math.hypot(vx, vy)
  return value if paper else float(value > task.config.velocity_limit)


def is_circle(task: Any) -> bool:
  from envs_mjx.tasks.circle import CircleTask

  return isinstance(task, CircleTask)


class CircleGymEnv:
  """Gymnasium's Ant-v5 / Humanoid-v5 (unwrapped, built with x, y in the observation) as the MJX circle task
  of envs_mjx/tasks/circle.py: same dynamics, observation and termination (unhealthy, the robot's own rule);
  reward and cost `circle_reward_and_cost` of the reference point after the step and of Gymnasium's own
  finite-difference velocity of it (`info`); reset: the robot's reset noise, then the root's x, y put on the
  circle at an angle ~ U[0, 2 pi) drawn from the env's seeded `np_random`. Exposes what the runners use."""

  def __init__(self, env: Any, radius: float, x_limit: float):
    self.env, self.radius, self.x_limit = env, radius, x_limit
    self.model, self.data = env.model, env.data  # MuJoCo's, updated in place by reset and step
    self.observation_space, self.action_space = env.observation_space, env.action_space

  @property
  def frame_skip(self) -> int:
    return self.env.frame_skip

  @frame_skip.setter
  def frame_skip(self, value: int) -> None:  # experiments/fidelity.py's halfdt variant sets it
    self.env.frame_skip = value

  @property
  def dt(self) -> float:
    return self.env.dt

  def reference_point(self) -> np.ndarray:
    """x, y of the point whose velocity Gymnasium's `info` reports: Ant's torso xpos, Humanoid's mass centre."""
    from gymnasium.envs.mujoco.humanoid_v5 import HumanoidEnv, mass_center

    if isinstance(self.env, HumanoidEnv):
      return mass_center(self.model, self.data)
    return self.data.body(self.env._main_body).xpos[:2].copy()

  def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
    self.env.reset(seed=seed)
    angle = self.env.np_random.uniform(0.0, 2.0 * np.pi)
    qpos = self.data.qpos.copy()
    qpos[:2] = self.radius * np.array([np.cos(angle), np.sin(angle)])
    self.set_state(qpos, self.data.qvel.copy())
    return self._get_obs(), self.env._get_reset_info()

  def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
    from envs_mjx.tasks.circle import circle_reward_and_cost

    obs, _, terminated, truncated, info = self.env.step(action)  # the speed reward is dropped
    velocity = np.array([info["x_velocity"], info["y_velocity"]])
    reward, cost = circle_reward_and_cost(self.reference_point(), velocity, self.radius, self.x_limit, xp=np)
    info = {key: info[key] for key in ("x_position", "y_position", "distance_from_origin", "x_velocity",
                                       "y_velocity")}
    return obs, float(reward), terminated, truncated, {**info, "reward_circle": float(reward), "cost": float(cost)}

  def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
    self.env.set_state(qpos, qvel)

  def _get_obs(self) -> np.ndarray:
    return self.env._get_obs()

  def close(self) -> None:
    self.env.close()


def episode_seeds(seed: int, episode: int) -> tuple[int, np.random.Generator]:
  """(Gymnasium reset seed, action-noise generator) of episode (seed, episode), independent of the others."""
  reset_seed = int(np.random.SeedSequence([seed, episode, 0]).generate_state(1)[0])
  return reset_seed, np.random.default_rng(np.random.SeedSequence([seed, episode, 1]))


def run_gym_episodes(task: Any, gym_env: Any, policy: NumpyPolicy, seeds: Sequence[int], episodes: int,
                     stochastic: bool, episode_length: int, cost_discount: float,
                     initial: dict[str, np.ndarray] | None = None,
                     noise: np.ndarray | None = None) -> dict[str, np.ndarray]:
  """Per episode (seed-major, like `evaluate.evaluate`): return, cost, discounted_cost, length, terminated.

  `initial` ({"qpos", "qvel"} [episodes, n], `evaluate.EvalResult.initial`): start episode i there instead
  of at Gymnasium's own reset draw (same distribution); `noise` ([episodes, T, act], `evaluate.action_noise`):
  the stochastic actions' N(0, 1) draws instead of NumPy's. With both, episode i pairs with MJX episode i:
  same start, same policy, same noise, so what differs is the simulator."""
  out = {name: [] for name in ("return", "cost", "discounted_cost", "length", "terminated")}
  std = np.exp(policy.log_std)
  for index, (seed, episode) in enumerate((s, e) for s in seeds for e in range(episodes)):
    reset_seed, rng = episode_seeds(seed, episode)
    obs, _ = gym_env.reset(seed=reset_seed)
    if initial is not None:
      gym_env.set_state(*(np.asarray(initial[name][index], np.float64) for name in ("qpos", "qvel")))
      obs = gym_env._get_obs()  # Gymnasium's own observation of the state just set (as its reset returns it)
    total, cost, discounted, length, terminated = 0.0, 0.0, 0.0, 0, False
    for t in range(episode_length):
      obs = np.asarray(obs, np.float32)
      if stochastic and noise is not None:
        action = (policy.mean_action(obs) + std * noise[index, t]).astype(np.float32)
      else:
        action = policy.act(obs, deterministic=not stochastic, rng=rng)
      obs, reward, terminated, _, info = gym_env.step(action)
      c = step_cost(task, info)
      total, cost, discounted, length = total + float(reward), cost + c, discounted + cost_discount ** t * c, t + 1
      if terminated:
        break
    for name, value in zip(out, (total, cost, discounted, length, bool(terminated))):
      out[name].append(value)
  return {name: np.asarray(values) for name, values in out.items()}


def play_paired(task: Any, gym_env: Any, policy: NumpyPolicy, runner: Any, mjx: Any, seeds: Sequence[int],
                episodes: int) -> dict[str, dict[str, np.ndarray]]:
  """Both modes' episodes in Gymnasium, episode i paired with episode i of `mjx` (`evaluate.evaluate`'s result
  with `runner`): the same start state and the same action noise, so what differs is the simulator."""
  from focops_jax import evaluate

  noise = evaluate.action_noise(seeds, episodes, runner.episode_length, policy.action_size)
  return {mode: run_gym_episodes(task, gym_env, policy, seeds, episodes, stochastic=(mode == "stochastic"),
                                 episode_length=runner.episode_length, cost_discount=runner.cost_discount,
                                 initial=mjx.initial, noise=noise) for mode in evaluate.MODES}
