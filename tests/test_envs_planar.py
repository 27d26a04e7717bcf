"""API, cost, termination, episode-wrapper and determinism tests of the four planar speed tasks.

All tests share one compiled step per task (tests/env_testing.py, which also explains how reset states
come out of it). Extra compiles, the real reset and the end-to-end safety-gymnasium / short-episode
configuration, run for swimmer (the quickest to compile) by default and for every robot under -m slow.
"""

from __future__ import annotations

import dataclasses
import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

import envs_mjx
from env_testing import BATCH, GYM_IDS, KEY_SPEC, PLANAR_TASKS, compiled, keys, place, random_actions, to_numpy

OBS_SIZE = {"hopper-speed": 11, "halfcheetah-speed": 17, "walker2d-speed": 17, "swimmer-speed": 8}
ACTION_SIZE = {"hopper-speed": 3, "halfcheetah-speed": 6, "walker2d-speed": 6, "swimmer-speed": 2}
# v5's reset noise: (scale, distribution of the qvel noise); qpos noise is uniform for all four.
RESET_NOISE = {"hopper-speed": (5e-3, "uniform"), "halfcheetah-speed": (0.1, "normal"),
               "walker2d-speed": (5e-3, "uniform"), "swimmer-speed": (0.1, "uniform")}
TERMINATING = ("hopper-speed", "walker2d-speed")
SAFETY_LIMIT = {"hopper-speed": 0.7402, "halfcheetah-speed": 3.2096, "walker2d-speed": 2.3415,
                "swimmer-speed": 0.2282}
# The one non-default configuration compiled here (cost indicator and time limit end to end).
SECOND_CONFIG = dict(cost_mode="safety_gymnasium", episode_length=5)
# Each extra compile costs 15-50 s of CPU: swimmer, the quickest to compile, covers them by default.
SWIMMER_BY_DEFAULT = [pytest.param(name, marks=() if name == "swimmer-speed" else pytest.mark.slow)
                      for name in PLANAR_TASKS]


@pytest.fixture(scope="module", params=PLANAR_TASKS)
def task(request):
  return request.param


@pytest.fixture(scope="module")
def env(task):
  return compiled(task)


def reset_and_step(env, seed=0):
  state = env.reset(keys(seed))
  return state, env.step(state, random_actions(seed, env.env.action_size))


def airborne(task, x_velocity, y_velocity=None):
  """(qpos, qvel) batches of a robot in free flight with root x-velocity `x_velocity` and nothing else moving.

  Away from the floor, with the joints inside their limits, at rest and unactuated, gravity acts along z
  only, so the root's x-velocity stays exactly `x_velocity` over the step: the finite difference is known.
  """
  n = len(x_velocity)
  if task == "swimmer-speed":  # moves in the plane; gravity (along z) cannot act on it
    qpos, qvel = np.zeros((n, 5)), np.zeros((n, 5))
    qvel[:, 0], qvel[:, 1] = x_velocity, y_velocity
    return qpos, qvel
  nq = {"hopper-speed": 6, "halfcheetah-speed": 9, "walker2d-speed": 9}[task]
  qpos, qvel = np.zeros((n, nq)), np.zeros((n, nq))
  # rootz: hopper/walker2d stand at 1.25 (walker2d is healthy below 2.0); the half-cheetah's torso at 0.
  qpos[:, 1] = {"hopper-speed": 2.5, "halfcheetah-speed": 1.0, "walker2d-speed": 1.9}[task]
  if task != "halfcheetah-speed":
    qpos[:, 3:5] = -0.1  # thigh and knee ranges end at 0: keep off the limits
    if task == "walker2d-speed":
      qpos[:, 6:8] = -0.1
  qvel[:, 0] = x_velocity
  return qpos, qvel


# --- API ---------------------------------------------------------------------------------------------

def test_sizes_dtypes_and_finiteness(task, env):
  raw = env.raw
  assert raw.observation_size == OBS_SIZE[task] and env.env.observation_size == OBS_SIZE[task]
  assert raw.action_size == ACTION_SIZE[task] and env.env.action_size == ACTION_SIZE[task]
  state, nxt = reset_and_step(env)
  for s in (state, nxt):
    assert s.obs.shape == (BATCH, OBS_SIZE[task]) and s.obs.dtype == jnp.float32
    for leaf in (s.reward, s.done, s.info["cost"], s.info["truncation"]):
      assert leaf.shape == (BATCH,) and leaf.dtype == jnp.float32
    assert np.all(np.isfinite(s.obs)) and np.all(np.isfinite(s.reward)) and np.all(np.isfinite(s.info["cost"]))
  assert set(state.metrics) == set(nxt.metrics)  # the wrapper selects between the two on reset
  assert {"x_position", "x_velocity", "reward_forward", "reward_ctrl"} <= set(nxt.metrics)
  assert np.all(np.asarray(nxt.done) == 0) and np.all(np.asarray(nxt.info["cost"]) >= 0)


def test_reward_is_the_sum_of_its_terms(task, env):
  _, nxt = reset_and_step(env, seed=1)
  m = to_numpy(nxt.metrics)
  total = m["reward_forward"] + m["reward_ctrl"] + m.get("reward_survive", 0.0)
  np.testing.assert_allclose(np.asarray(nxt.reward), total, rtol=1e-6, atol=1e-6)
  actions = random_actions(1, env.env.action_size)
  weight = env.raw.config.ctrl_cost_weight
  np.testing.assert_allclose(m["reward_ctrl"], -weight * np.sum(actions.astype(np.float64) ** 2, axis=1), rtol=1e-5)
  np.testing.assert_allclose(m["reward_forward"], m["x_velocity"], rtol=1e-6)  # forward_reward_weight 1
  if "reward_survive" in m:
    np.testing.assert_array_equal(m["reward_survive"], 1.0)  # healthy after one step from reset


def test_reset_noise_follows_v5(task, env):
  scale, qvel_distribution = RESET_NOISE[task]
  qpos0 = env.raw.mj_model.qpos0
  states = [to_numpy(env.reset(keys(100 + i)).pipeline_state) for i in range(16)]
  qpos_noise = np.concatenate([s.qpos - qpos0 for s in states]).ravel()
  qvel_noise = np.concatenate([s.qvel for s in states]).ravel()
  assert np.all(np.abs(qpos_noise) <= scale + 1e-6)  # 1e-6: float32 rounding of qpos0 + noise
  uniform = scipy.stats.uniform(loc=-scale, scale=2 * scale).cdf
  assert scipy.stats.kstest(qpos_noise, uniform).pvalue > 1e-3
  reference = scipy.stats.norm(scale=scale).cdf if qvel_distribution == "normal" else uniform
  assert scipy.stats.kstest(qvel_noise, reference).pvalue > 1e-3
  if qvel_distribution == "normal":
    assert np.any(np.abs(qvel_noise) > scale)  # would be impossible under the uniform


@pytest.mark.parametrize("task_name", SWIMMER_BY_DEFAULT)
def test_reset_through_the_step_equals_reset(task_name):
  """The helper's reset (out of the compiled step, see env_testing) is the wrapped env's real reset."""
  env = compiled(task_name)
  real = jax.jit(jax.vmap(env.env.reset)).lower(KEY_SPEC).compile()(keys(12))
  via_step = env.reset(keys(12))
  assert jax.tree.structure(real) == jax.tree.structure(via_step)
  for (path, expected), actual in zip(jax.tree_util.tree_leaves_with_path(real), jax.tree.leaves(via_step)):
    np.testing.assert_allclose(np.asarray(actual), np.asarray(expected), rtol=1e-6, atol=1e-6,
                               err_msg=jax.tree_util.keystr(path))


def test_same_key_same_trajectory(task, env):
  def rollout(seed):
    state = env.reset(keys(seed))
    observations = [state.obs]
    for t in range(4):
      state = env.step(state, random_actions(t, env.env.action_size))
      observations.append(state.obs)
    return np.stack(observations), np.asarray(state.info["cost"])

  first, second, other = rollout(3), rollout(3), rollout(4)
  np.testing.assert_array_equal(first[0], second[0])
  np.testing.assert_array_equal(first[1], second[1])
  assert not np.allclose(first[0][0], other[0][0])


# --- cost --------------------------------------------------------------------------------------------

def test_cost_is_the_finite_difference_speed(task, env):
  x_velocity = np.array([-2.0, -0.5, 0.0, 0.3, 0.7, 1.5, 3.0, 5.0])
  y_velocity = np.array([0.4, -0.3, 0.25, 0.0, -0.6, 0.1, 0.0, -0.2])
  state = env.reset(keys(5))
  placed = place(state, *airborne(task, x_velocity, y_velocity))
  nxt = env.step(placed, np.zeros((BATCH, env.env.action_size), np.float32))
  assert np.all(np.asarray(nxt.done) == 0)
  qpos_before = np.asarray(placed.pipeline_state.qpos, np.float64)
  qpos_after = np.asarray(nxt.pipeline_state.qpos, np.float64)
  dt = float(env.raw.dt)
  cost = np.asarray(nxt.info["cost"])
  if task == "swimmer-speed":
    fd_velocity = (qpos_after[:, :2] - qpos_before[:, :2]) / dt
    np.testing.assert_allclose(cost, np.hypot(fd_velocity[:, 0], fd_velocity[:, 1]), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(nxt.metrics["y_velocity"], fd_velocity[:, 1], rtol=1e-4, atol=1e-5)
    # The fluid only slows it over one step (by up to 13% at 5 m/s: the drag is quadratic).
    speed = np.hypot(x_velocity, y_velocity)
    assert np.all(cost <= speed + 1e-5) and np.all(cost >= 0.8 * speed)
  else:
    np.testing.assert_allclose(cost, np.abs(x_velocity), rtol=1e-4, atol=1e-4)  # exactly known: free flight
    np.testing.assert_allclose(nxt.metrics["x_velocity"], x_velocity, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("task_name", PLANAR_TASKS)
def test_safety_gymnasium_cost_rule(task_name):
  """Safety-Gymnasium v1 thresholds the signed x-velocity for all four (the swimmer's y does not count)."""
  raw = envs_mjx.make(task_name, wrap=False, cost_mode="safety_gymnasium")
  limit = SAFETY_LIMIT[task_name]
  assert raw.config.velocity_limit == limit
  x_velocity = jnp.array([limit - 1e-3, limit + 1e-3, -(limit + 1.0), 0.0])
  y_velocity = jnp.array([5.0, 0.0, 0.0, 5.0])
  args = (x_velocity, y_velocity) if task_name == "swimmer-speed" else (x_velocity,)
  np.testing.assert_array_equal(raw.step_cost(*args), [0.0, 1.0, 0.0, 0.0])
  paper = envs_mjx.make(task_name, wrap=False)
  expected = np.hypot(x_velocity, y_velocity) if task_name == "swimmer-speed" else np.abs(x_velocity)
  np.testing.assert_allclose(paper.step_cost(*args), expected, rtol=1e-6)


@pytest.mark.parametrize("task_name", SWIMMER_BY_DEFAULT)
def test_safety_gymnasium_mode_and_short_episodes(task_name):
  """End to end: the indicator cost on both sides of the limit, and truncation at episode_length=5."""
  env = compiled(task_name, **SECOND_CONFIG)
  assert env.raw.config.cost_mode == "safety_gymnasium" and env.env.episode_length == 5
  assert env.raw.cost_threshold == 25.0 and not env.raw.threshold_is_discounted
  limit = SAFETY_LIMIT[task_name]
  x_velocity = np.array([limit - 0.05, limit + 0.05, -(limit + 0.5), 0.0, 0.5 * limit, 2 * limit, -limit, limit + 0.2])
  y_velocity = np.zeros(BATCH)
  state = place(env.reset(keys(7)), *airborne(task_name, x_velocity, y_velocity))
  zeros = np.zeros((BATCH, env.env.action_size), np.float32)
  nxt = env.step(state, zeros)
  fd_x_velocity = np.asarray(nxt.metrics["x_velocity"])
  if task_name != "swimmer-speed":  # the fluid slows the swimmer slightly; others keep their velocity
    np.testing.assert_allclose(fd_x_velocity, x_velocity, atol=1e-4)
  np.testing.assert_array_equal(nxt.info["cost"], (fd_x_velocity > limit).astype(np.float32))
  np.testing.assert_array_equal(nxt.info["cost"], [0, 1, 0, 0, 0, 1, 0, 1])

  state = env.reset(keys(8))
  for t in range(1, 11):
    state = env.step(state, zeros)
    at_limit = t % 5 == 0
    np.testing.assert_array_equal(state.done, float(at_limit))
    np.testing.assert_array_equal(state.info["truncation"], float(at_limit))
    np.testing.assert_array_equal(state.info["steps"], 0 if at_limit else t % 5)
  np.testing.assert_array_equal(state.info["episode_length"], 5)


# --- termination, auto-reset, time limit, episode statistics ------------------------------------------

@pytest.mark.parametrize("task_name", TERMINATING)
def test_unhealthy_state_terminates_and_auto_resets(task_name):
  env = compiled(task_name)
  state = env.reset(keys(9))
  qpos, qvel = np.array(state.pipeline_state.qpos), np.array(state.pipeline_state.qvel)
  # Slot 0 stays healthy. 1: torso angle out of range. 2: hopper, rootz velocity out of the
  # state range (obs clips it to 10; v5 checks the raw qvel); walker2d, torso above its z range.
  qpos[1, 2] = 1.5
  if task_name == "hopper-speed":
    qvel[2, 1] = 150.0
  else:
    qpos[2, 1] = 2.5
  placed = place(state, qpos, qvel)
  nxt = env.step(placed, np.zeros((BATCH, env.env.action_size), np.float32))
  done = np.asarray(nxt.done)
  np.testing.assert_array_equal(done[:3], [0.0, 1.0, 1.0])
  np.testing.assert_array_equal(nxt.info["truncation"], 0.0)
  np.testing.assert_array_equal(nxt.info["steps"][:3], [1, 0, 0])
  np.testing.assert_array_equal(nxt.info["episode_length"][1:3], [1, 1])
  np.testing.assert_allclose(nxt.info["episode_return"][1:3], nxt.reward[1:3])
  np.testing.assert_allclose(nxt.info["episode_cost"][1:3], nxt.info["cost"][1:3])
  np.testing.assert_allclose(nxt.info["episode_discounted_cost"][1:3], nxt.info["cost"][1:3])
  # The terminal step earns no survive reward (v5): unactuated, the reward is the small forward term only.
  assert np.all(np.abs(np.asarray(nxt.reward[1:3])) < 0.5)
  fresh = env.reset(state.info["reset_key"])  # the wrapper draws its fresh state from exactly this key
  np.testing.assert_array_equal(nxt.obs[1:3], fresh.obs[1:3])
  np.testing.assert_array_equal(nxt.metrics["x_velocity"][1:3], 0.0)
  final_obs = np.asarray(nxt.info["final_obs"])
  assert abs(final_obs[1, 1]) > 1.0  # the unhealthy observation itself, not the reset one
  np.testing.assert_array_equal(final_obs[0], nxt.obs[0])


@pytest.mark.parametrize("task_name", ["halfcheetah-speed", "swimmer-speed"])
def test_non_terminating_tasks_ignore_wild_states(task_name):
  env = compiled(task_name)
  state = env.reset(keys(10))
  qpos = np.array(state.pipeline_state.qpos)
  qpos[:, 2] = 3.0  # upside down / turned around: v5 never terminates these two
  nxt = env.step(place(state, qpos, np.asarray(state.pipeline_state.qvel)), random_actions(10, env.env.action_size))
  np.testing.assert_array_equal(nxt.done, 0.0)


def test_time_limit_at_1000_steps_and_discounted_cost():
  env = compiled("swimmer-speed")  # no termination and the quickest step
  state = env.reset(keys(11))
  gamma = env.raw.cost_discount
  costs, rewards = [], []
  for t in range(1, 1001):
    previous = state
    state = env.step(state, random_actions(t, env.env.action_size, scale=0.5))
    costs.append(np.asarray(state.info["cost"], np.float64))
    rewards.append(np.asarray(state.reward, np.float64))
    if t < 1000:
      assert not np.any(np.asarray(state.done)), t
  costs, rewards = np.stack(costs), np.stack(rewards)
  assert np.all(costs > 0)
  np.testing.assert_array_equal(state.done, 1.0)
  np.testing.assert_array_equal(state.info["truncation"], 1.0)
  np.testing.assert_array_equal(state.info["steps"], 0)
  np.testing.assert_array_equal(state.info["episode_length"], 1000)
  discounted = np.sum(gamma ** np.arange(1000)[:, None] * costs, axis=0)
  np.testing.assert_allclose(state.info["episode_discounted_cost"], discounted, rtol=1e-4)
  np.testing.assert_allclose(state.info["episode_cost"], costs.sum(0), rtol=1e-4)
  np.testing.assert_allclose(state.info["episode_return"], rewards.sum(0), rtol=1e-4, atol=1e-3)
  # The observation is the next episode's first, drawn from the carried reset key; final_obs is the last one.
  np.testing.assert_array_equal(state.obs, env.reset(previous.info["reset_key"]).obs)
  assert not np.allclose(state.info["final_obs"], state.obs)


# --- configuration errors ----------------------------------------------------------------------------

def test_unknown_task_lists_the_valid_names():
  with pytest.raises(ValueError, match=r"unknown task 'hoper-speed' \(did you mean 'hopper-speed'\?\)") as error:
    envs_mjx.make("hoper-speed")
  for name in PLANAR_TASKS:
    assert name in str(error.value)
  assert set(PLANAR_TASKS) <= set(envs_mjx.names())
  with pytest.raises(ValueError, match=r"unknown task 'Swimmer_Speed' \(did you mean 'swimmer-speed'\?\)"):
    envs_mjx.make("Swimmer_Speed")
  with pytest.raises(ValueError) as error:
    envs_mjx.make("cartpole")
  assert "did you mean" not in str(error.value)


@pytest.mark.parametrize("task_name", PLANAR_TASKS)
def test_bad_overrides_fail_clearly(task_name):
  with pytest.raises(ValueError, match=r"unknown override\(s\) \['speed_limit'\].*valid fields:.*ctrl_cost_weight"):
    envs_mjx.make_config(task_name, speed_limit=1.0)
  with pytest.raises(ValueError, match=r"cost_mode must be one of \('paper', 'safety_gymnasium'\), got 'x'"):
    envs_mjx.make(task_name, cost_mode="x")
  with pytest.raises(ValueError, match="episode_length must be a positive int, got 0"):
    envs_mjx.make(task_name, episode_length=0)
  with pytest.raises(ValueError, match="ctrl_cost_weight must be >= 0"):
    envs_mjx.make_config(task_name, ctrl_cost_weight=-1.0)
  with pytest.raises(ValueError, match="solver_iterations must be None or a positive int"):
    envs_mjx.make_config(task_name, solver_iterations=0)


def test_bad_health_ranges_fail_clearly():
  with pytest.raises(ValueError, match=r"healthy_z_range must have low < high, got \(1.0, 0.5\)"):
    envs_mjx.make_config("hopper-speed", healthy_z_range=(1.0, 0.5))
  with pytest.raises(ValueError, match="healthy_angle_range must be a \\(low, high\\) pair"):
    envs_mjx.make_config("walker2d-speed", healthy_angle_range=0.5)
  config = envs_mjx.make_config("walker2d-speed", healthy_z_range=[0.5, 3])
  assert config.healthy_z_range == (0.5, 3.0)
  with pytest.raises(dataclasses.FrozenInstanceError):
    config.frame_skip = 2


@pytest.mark.parametrize("task_name", PLANAR_TASKS)
def test_defaults_and_model_follow_v5(task_name):
  """Every Gym v5 constructor argument we expose has v5's default; the rest are fixed to v5's default."""
  import gymnasium

  gym_env = gymnasium.make(GYM_IDS[task_name]).unwrapped
  gym_class = type(gym_env)
  gym_defaults = {name: p.default for name, p in inspect.signature(gym_class.__init__).parameters.items()
                  if p.default is not inspect.Parameter.empty}
  config = envs_mjx.default_config(task_name)
  fields = {f.name for f in dataclasses.fields(config)}
  assert set(gym_defaults) - fields == {"xml_file", "default_camera_config",
                                        "exclude_current_positions_from_observation"}
  assert gym_defaults["exclude_current_positions_from_observation"] is True
  for name in set(gym_defaults) & fields:
    assert getattr(config, name) == gym_defaults[name], name
  raw = envs_mjx.make(task_name, wrap=False)
  assert raw.xml_file == gym_defaults["xml_file"]
  thresholds = {"hopper-speed": 82.748, "halfcheetah-speed": 151.989, "walker2d-speed": 81.886,
                "swimmer-speed": 24.516}
  assert config.threshold == thresholds[task_name] and config.threshold_is_discounted
  assert float(raw.dt) == pytest.approx(gym_env.dt)
