"""Sim-to-sim: the same policy on Gymnasium's CPU MuJoCo version of an MJX speed task (MuJoCo, float64).

    gym_env = make_gym_env(task, physics="matched")   # task: the bare MJX task (env.env)
    episodes = run_gym_episodes(task, gym_env, policy, seeds, episodes, stochastic, episode_length, gamma)

The Gymnasium env is the one the parity tests compare with (tests/test_parity_*.py): the `*-v5` id of the
robot, built with the task config's fields that Gymnasium's constructor has (reward weights, healthy
ranges, reset noise, frame skip, contact forces off for Ant/Humanoid as in our default) and the task's
XML. physics="matched" also copies what the task's `gym` physics profile changes in the model (solver type
and iteration caps, Humanoid's contact filter when self_collisions is off) so that what differs is only
MJX/float32 vs MuJoCo/float64; physics="shipped" leaves Gymnasium's model as it ships (the XMLs' 100/50
iterations, Humanoid's PGS solver). Either way Gymnasium keeps its own integrator and collisions: a policy
trained under the `fast` profile is played in Gymnasium's model, which is the fidelity gate of docs/envs.md.

`focops eval` starts the Gymnasium episodes from the MJX episodes' initial states and gives the stochastic
ones the same N(0, 1) draws, so episode i of each backend has the same start and, step for step, the same
noise: per-episode differences (`evaluate.paired_difference`) are then the simulators' alone.

Cost per step: the task's own rule applied to Gymnasium's finite-difference velocities in `info`
(`step_cost`), checked against the task's JAX rule in tests/test_evaluate.py. Episodes end at Gymnasium's
termination or at the MJX task's `episode_length`; the discounted cost uses the task's cost_discount.
Observations are cast to float32 before the policy sees them, as MJX's are.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any, Sequence

import numpy as np

from focops_jax.numpy_policy import NumpyPolicy

# The Gymnasium task each MJX speed task ports (the circle tasks have none in Gymnasium).
GYM_IDS = {"ant-speed": "Ant-v5", "halfcheetah-speed": "HalfCheetah-v5", "hopper-speed": "Hopper-v5",
           "humanoid-speed": "Humanoid-v5", "swimmer-speed": "Swimmer-v5", "walker2d-speed": "Walker2d-v5"}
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
  Safety-Gymnasium mode: 1(signed vx > limit) for the planar robots, 1(planar speed > limit) for Ant/Humanoid."""
  from envs_mjx.tasks.planar import PlanarSpeedEnv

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
