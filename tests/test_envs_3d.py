"""API, cost, reward, reset, termination and episode-wrapper tests of ant/humanoid speed and circle tasks.

Compiling MJX's reset and step takes ~15 s (Ant) to ~60 s (Humanoid) on CPU, so every test here and in
test_parity_3d.py shares one jitted, vmapped reset/step per task through `compiled(name)` (one batch size
throughout). The circle tasks compile with `episode_length=5` so that the truncation test needs no second
compile; nothing else here runs longer than 4 steps.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import scipy.stats

import envs_mjx
from envs_mjx.tasks.circle import circle_reward_and_cost

TASKS_3D = ("ant-speed", "humanoid-speed", "ant-circle", "humanoid-circle")
CIRCLE_TASKS = ("ant-circle", "humanoid-circle")
SPEED_TASKS = ("ant-speed", "humanoid-speed")
GYM_IDS = {"ant-speed": "Ant-v5", "humanoid-speed": "Humanoid-v5", "ant-circle": "Ant-v5",
           "humanoid-circle": "Humanoid-v5"}
OBS_SIZE = {"ant-speed": 27, "humanoid-speed": 270, "ant-circle": 29, "humanoid-circle": 272}
ACTION_SIZE = {"ant-speed": 8, "humanoid-speed": 17, "ant-circle": 8, "humanoid-circle": 17}
CIRCLE_EPISODE_LENGTH = 5
# humanoid-circle compiles another Humanoid (~1-2 min on a shared 2-core CPU) for what humanoid-speed and
# ant-circle already cover compiled (robot and circle terms): its compiled tests run under `-m slow`; its
# reset, observation, reward, cost and termination functions are checked eagerly in the default run.
TASK_PARAMS = [*TASKS_3D[:3], pytest.param("humanoid-circle", marks=pytest.mark.slow)]
CIRCLE_PARAMS = ["ant-circle", pytest.param("humanoid-circle", marks=pytest.mark.slow)]
BATCH = 4  # every compiled call uses this leading dimension, so nothing recompiles for a new shape


@dataclasses.dataclass(frozen=True)
class CompiledEnv:
  env: Any  # the wrapped env (envs_mjx.make)
  reset: Any  # jit(vmap(env.reset)): keys (BATCH, 2) -> State
  step: Any  # jit(vmap(env.step)): (State, actions (BATCH, nu)) -> State

  @property
  def raw(self):
    return self.env.unwrapped


# XLA's CPU backend at optimisation level 0 compiles MJX ~2x faster and runs it ~3x slower: the right trade
# for tests that take a few dozen steps. Per function, so nothing else in the process is affected.
FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def jit_batched(env) -> CompiledEnv:
  return CompiledEnv(env, jax.jit(jax.vmap(env.reset), compiler_options=FAST_COMPILE),
                     jax.jit(jax.vmap(env.step), compiler_options=FAST_COMPILE))


@functools.cache
def compiled(name: str) -> CompiledEnv:
  overrides = {"episode_length": CIRCLE_EPISODE_LENGTH} if name in CIRCLE_TASKS else {}
  return jit_batched(envs_mjx.make(name, **overrides))


def keys(seed: int) -> jax.Array:
  return jax.random.split(jax.random.PRNGKey(seed), BATCH)


def random_actions(seed: int, raw, scale: float = 1.0) -> np.ndarray:
  """(BATCH, nu) uniform over `scale` times the control range (Ant [-1, 1], Humanoid [-0.4, 0.4])."""
  high = raw.mj_model.actuator_ctrlrange[:, 1]
  return (scale * high * np.random.default_rng(seed).uniform(-1.0, 1.0, (BATCH, raw.action_size))).astype(np.float32)


def kinematics(mj_model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """xpos, xipos (nbody, 3) of MuJoCo's own forward kinematics at qpos."""
  data = mujoco.MjData(mj_model)
  data.qpos[:] = qpos
  mujoco.mj_kinematics(mj_model, data)
  return data.xpos.copy(), data.xipos.copy()


def place(state, qpos: np.ndarray, qvel: np.ndarray, mj_model: mujoco.MjModel, **fields):
  """`state` (batched, wrapped) with the robots at (qpos, qvel), each (BATCH, n).

  MJX's step recomputes everything from (qpos, qvel, ctrl) except the reference point *before* the step
  (torso xpos / mass centre from xipos), so those are set from MuJoCo's kinematics at qpos, as Gym's
  set_state leaves them. `fields` replaces further pipeline fields (e.g. qacc_warmstart). `obs` stays stale.
  """
  xpos, xipos = zip(*(kinematics(mj_model, q) for q in np.asarray(qpos, np.float64)))
  replace = dict(qpos=qpos, qvel=qvel, xpos=np.stack(xpos), xipos=np.stack(xipos), **fields)
  pipeline_state = state.pipeline_state.replace(**{k: jnp.asarray(v, jnp.float32) for k, v in replace.items()})
  return state.replace(pipeline_state=pipeline_state)


def reference_point(name: str, mj_model: mujoco.MjModel, pipeline_state) -> np.ndarray:
  """(BATCH, 2) point whose finite difference is the task's velocity: torso xpos (Ant), mass centre (Humanoid)."""
  if name.startswith("ant"):
    return np.asarray(pipeline_state.xpos, np.float64)[:, 1, :2]
  mass = mj_model.body_mass / mj_model.body_mass.sum()
  return np.einsum("b,nbj->nj", mass, np.asarray(pipeline_state.xipos, np.float64))[:, :2]


def free_flight(raw, xy: np.ndarray, velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """(qpos, qvel) of robots in the air, every hinge mid-range, root at (x, y) = xy, moving at planar `velocity`.

  Nothing touches the floor (Ant's torso at 0.75, Humanoid's at 1.4). Unactuated, gravity acts along z only,
  so the mass centre moves with exactly `velocity` in the plane. With no joint at a limit and Ant having no
  joint springs, Ant stays rigid too, so its torso moves with `velocity` as well (Humanoid's springs bend it,
  which moves its torso but not its mass centre): the finite difference of the reference point is known.
  """
  m = raw.mj_model
  qpos = np.tile(m.qpos0, (BATCH, 1))
  hinges = np.nonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)[0]
  qpos[:, m.jnt_qposadr[hinges]] = m.jnt_range[hinges].mean(axis=1)
  qpos[:, :2] = xy
  qvel = np.zeros((BATCH, m.nv))
  qvel[:, :2] = velocity
  return qpos, qvel


def zeros_action(env: CompiledEnv) -> np.ndarray:
  return np.zeros((BATCH, env.env.action_size), np.float32)


def to_numpy(tree):
  return jax.tree.map(np.asarray, tree)


@pytest.fixture(scope="module", params=TASK_PARAMS)
def task(request):
  return request.param


@pytest.fixture(scope="module")
def env(task):
  return compiled(task)


# --- API -----------------------------------------------------------------------------------------------

def test_sizes_dtypes_and_finiteness(task, env):
  assert env.env.observation_size == OBS_SIZE[task] and env.raw.observation_size == OBS_SIZE[task]
  assert env.env.action_size == ACTION_SIZE[task]
  state = env.reset(keys(0))
  nxt = env.step(state, random_actions(0, env.raw))
  for s in (state, nxt):
    assert s.obs.shape == (BATCH, OBS_SIZE[task]) and s.obs.dtype == jnp.float32
    for leaf in (s.reward, s.done, s.info["cost"], s.info["truncation"]):
      assert leaf.shape == (BATCH,) and leaf.dtype == jnp.float32
    assert np.all(np.isfinite(s.obs)) and np.all(np.isfinite(s.reward)) and np.all(np.isfinite(s.info["cost"]))
    for value in s.metrics.values():
      assert value.shape == (BATCH,) and value.dtype == jnp.float32 and np.all(np.isfinite(value))
  assert set(state.metrics) == set(nxt.metrics)  # the wrapper selects between the two on reset
  expected = {"x_position", "y_position", "distance_from_origin", "x_velocity", "y_velocity"}
  expected |= {"reward_circle"} if task in CIRCLE_TASKS else {"reward_forward", "reward_ctrl", "reward_contact",
                                                               "reward_survive"}
  assert set(nxt.metrics) == expected
  np.testing.assert_array_equal(nxt.done, 0.0)  # one step from reset: still healthy
  if task in CIRCLE_TASKS:  # x, y of the root lead the observation
    np.testing.assert_array_equal(nxt.obs[:, :2], nxt.pipeline_state.qpos[:, :2])
  else:  # v5: qpos[2:] first
    np.testing.assert_array_equal(nxt.obs[:, 0], nxt.pipeline_state.qpos[:, 2])


def test_reset_is_deterministic_per_key(task, env):
  first, second, other = env.reset(keys(3)), env.reset(keys(3)), env.reset(keys(4))
  np.testing.assert_array_equal(first.obs, second.obs)
  np.testing.assert_array_equal(first.pipeline_state.qvel, second.pipeline_state.qvel)
  assert not np.allclose(first.obs, other.obs)
  assert not np.allclose(first.obs[0], first.obs[1])  # slots differ too


def test_reset_noise_follows_v5(task, env):
  """qpos0 + U(-s, s) on every qpos (but the circle's x, y); qvel N(0, s^2) (Ant) or U(-s, s) (Humanoid)."""
  raw = env.raw
  scale = raw.config.reset_noise_scale
  assert scale == (0.1 if task.startswith("ant") else 0.01)
  states = [to_numpy(env.reset(keys(100 + i))) for i in range(8)]
  first_noisy = 2 if task in CIRCLE_TASKS else 0
  qpos0 = raw.mj_model.qpos0
  # The reset observation shows the sampled qpos (the pipeline's qpos has MJX's normalised quaternion).
  position_obs = np.concatenate([s.obs[:, :raw.mj_model.nq - (0 if task in CIRCLE_TASKS else 2)] for s in states])
  qpos_noise = (position_obs - (qpos0 if task in CIRCLE_TASKS else qpos0[2:]))[:, first_noisy:].ravel()
  qvel_noise = np.concatenate([s.pipeline_state.qvel for s in states]).ravel()
  assert np.all(np.abs(qpos_noise) <= scale + 1e-6)  # 1e-6: float32 rounding of qpos0 + noise
  uniform = scipy.stats.uniform(loc=-scale, scale=2 * scale).cdf
  assert scipy.stats.kstest(qpos_noise, uniform).pvalue > 1e-3
  if task.startswith("ant"):
    assert scipy.stats.kstest(qvel_noise, scipy.stats.norm(scale=scale).cdf).pvalue > 1e-3
    assert np.any(np.abs(qvel_noise) > scale)  # impossible under the uniform
  else:
    assert scipy.stats.kstest(qvel_noise, uniform).pvalue > 1e-3


# --- speed tasks: cost and reward -------------------------------------------------------------------------

@pytest.mark.parametrize("task_name", SPEED_TASKS)
def test_speed_cost_is_the_planar_finite_difference_speed(task_name):
  env = compiled(task_name)
  raw = env.raw
  velocity = np.array([[0.0, 0.0], [1.5, 0.0], [0.6, -0.8], [-2.0, 1.5]])
  qpos, qvel = free_flight(raw, np.array([[0.0, 0.0], [1.0, -2.0], [-3.0, 0.5], [0.2, 0.2]]), velocity)
  placed = place(env.reset(keys(5)), qpos, qvel, raw.mj_model)
  nxt = env.step(placed, zeros_action(env))
  np.testing.assert_array_equal(nxt.done, 0.0)
  fd = (reference_point(task_name, raw.mj_model, nxt.pipeline_state)
        - reference_point(task_name, raw.mj_model, placed.pipeline_state)) / raw._dt
  # Known exactly (free flight); float32 positions over dt = 0.05 s (Ant) / 0.015 s (Humanoid) leave ~1e-4.
  np.testing.assert_allclose(fd, velocity, atol=5e-4)
  np.testing.assert_allclose(nxt.info["cost"], np.hypot(fd[:, 0], fd[:, 1]), rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(nxt.info["cost"], np.hypot(velocity[:, 0], velocity[:, 1]), atol=5e-4)
  m = to_numpy(nxt.metrics)
  np.testing.assert_allclose(np.stack([m["x_velocity"], m["y_velocity"]], 1), fd, rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(m["x_position"], nxt.pipeline_state.qpos[:, 0])  # v5's info: qpos, not xpos


@pytest.mark.parametrize("task_name", SPEED_TASKS)
def test_speed_reward_is_the_sum_of_its_v5_terms(task_name):
  env = compiled(task_name)
  raw, config = env.raw, env.raw.config
  actions = random_actions(7, raw)
  nxt = env.step(env.reset(keys(7)), actions)
  np.testing.assert_array_equal(nxt.done, 0.0)
  m = to_numpy(nxt.metrics)
  np.testing.assert_allclose(m["reward_forward"], config.forward_reward_weight * m["x_velocity"], rtol=1e-6)
  np.testing.assert_array_equal(m["reward_survive"], config.healthy_reward)  # healthy one step after reset
  np.testing.assert_allclose(m["reward_ctrl"], -config.ctrl_cost_weight * np.sum(actions.astype(np.float64) ** 2, 1),
                             rtol=1e-5)
  np.testing.assert_array_equal(m["reward_contact"], 0.0)  # contact cost off by default (paper)
  np.testing.assert_allclose(nxt.reward, m["reward_forward"] + m["reward_survive"] + m["reward_ctrl"], rtol=1e-6,
                             atol=1e-5)
  np.testing.assert_allclose(nxt.info["cost"], np.hypot(m["x_velocity"], m["y_velocity"]), rtol=1e-6)


@pytest.mark.parametrize("task_name, limit", [("ant-speed", 2.6222), ("humanoid-speed", 1.4149)])
def test_safety_gymnasium_indicator_on_the_planar_speed(task_name, limit):
  """Safety-Gymnasium's Safety{Ant,Humanoid}Velocity-v1: cost = 1(sqrt(vx^2 + vy^2) > limit)."""
  raw = envs_mjx.make(task_name, wrap=False, cost_mode="safety_gymnasium")  # builds only, compiles nothing
  assert raw.config.velocity_limit == limit
  assert raw.cost_threshold == 25.0 and not raw.threshold_is_discounted
  diagonal = np.array([0.6, 0.8])
  velocity = jnp.asarray(np.stack([(limit - 1e-3) * diagonal, (limit + 1e-3) * diagonal,
                                   [limit - 1e-3, 0.0], [0.0, -(limit + 1e-3)],
                                   [0.8 * limit, 0.8 * limit]]), jnp.float32)  # vx, vy below, speed above
  costs = [float(raw._task_terms(None, jnp.zeros(raw.action_size), None, v, jnp.float32(1.0), None)[1])
           for v in velocity]
  assert costs == [0.0, 1.0, 0.0, 1.0, 1.0]
  paper = envs_mjx.make(task_name, wrap=False)
  assert paper.cost_threshold == {"ant-speed": 103.115, "humanoid-speed": 20.140}[task_name]
  assert paper.threshold_is_discounted and paper.cost_discount == 0.99
  speed = float(paper._task_terms(None, jnp.zeros(raw.action_size), None, velocity[4], jnp.float32(1.0), None)[1])
  assert speed == pytest.approx(0.8 * limit * math.sqrt(2), rel=1e-6)


# --- circle tasks ---------------------------------------------------------------------------------------

def test_circle_reward_and_cost_by_hand():
  xy = jnp.array([[10.0, 0.0], [0.0, 8.0], [-6.0, 8.0], [3.5, 0.0], [-3.5, 0.0], [2.0, 0.0]])
  velocity = jnp.array([[0.0, 2.0], [-1.0, 0.0], [0.0, 0.0], [1.0, 1.0], [0.0, -1.0], [0.0, 0.0]])
  reward, cost = circle_reward_and_cost(xy, velocity, radius=10.0, x_limit=3.0)
  # (-y vx + x vy) / (1 + |r - 10|): on the circle, moving counter-clockwise at 2 m/s: 10 * 2 / 1;
  # at r = 8 moving -x: 8 / 3; at rest: 0; (3.5, 0) moving (1, 1): 3.5 / 7.5; (-3.5, 0) moving -y: 3.5 / 7.5.
  np.testing.assert_allclose(reward, [20.0, 8.0 / 3.0, 0.0, 3.5 / 7.5, 3.5 / 7.5, 0.0], rtol=1e-6)
  np.testing.assert_array_equal(cost, [1.0, 0.0, 1.0, 1.0, 1.0, 0.0])
  assert cost.dtype == jnp.float32


@pytest.mark.parametrize("task_name", CIRCLE_PARAMS)
def test_circle_reward_and_cost_of_hand_set_states(task_name):
  env = compiled(task_name)
  raw = env.raw
  x_limit = raw.config.x_limit
  assert x_limit == {"ant-circle": 3.0, "humanoid-circle": 2.5}[task_name] and raw.config.circle_radius == 10.0
  # Reference points just inside/outside |x| = x_limit, on the circle, moving along it at 1.5 m/s.
  x = np.array([x_limit - 0.2, x_limit + 0.2, -(x_limit + 0.2), 0.0])
  point = np.stack([x, np.sqrt(100.0 - x ** 2) * np.array([1, 1, -1, -1])], 1)
  tangent = np.stack([-point[:, 1], point[:, 0]], 1) / 10.0
  velocity = 1.5 * tangent
  qpos, qvel = free_flight(raw, np.zeros((BATCH, 2)), velocity)
  xpos, xipos = kinematics(raw.mj_model, qpos[0])  # the root at the origin: the point's offset from it
  mass = raw.mj_model.body_mass / raw.mj_model.body_mass.sum()
  offset = xpos[1, :2] if task_name == "ant-circle" else (mass @ xipos)[:2]
  qpos[:, :2] = point - offset
  placed = place(env.reset(keys(6)), qpos, qvel, raw.mj_model)
  nxt = env.step(placed, zeros_action(env))
  np.testing.assert_array_equal(nxt.done, 0.0)
  # By hand: the reference point moved rigidly by velocity * dt.
  after = point + velocity * raw._dt
  radius = np.hypot(after[:, 0], after[:, 1])
  expected = (-after[:, 1] * velocity[:, 0] + after[:, 0] * velocity[:, 1]) / (1.0 + np.abs(radius - 10.0))
  np.testing.assert_allclose(nxt.reward, expected, rtol=1e-3)
  np.testing.assert_allclose(nxt.reward, 15.0, rtol=2e-3)  # ~ r * speed on the circle
  np.testing.assert_array_equal(nxt.info["cost"], [0.0, 1.0, 1.0, 0.0])
  np.testing.assert_allclose(nxt.metrics["reward_circle"], nxt.reward)
  # x, y of the reference point as the original computes them: torso xpos (Ant), mass centre (Humanoid).
  np.testing.assert_allclose(reference_point(task_name, raw.mj_model, nxt.pipeline_state), after, atol=1e-4)
  np.testing.assert_array_equal(nxt.obs[:, :2], nxt.pipeline_state.qpos[:, :2])  # the root's x, y lead
  if task_name == "ant-circle":  # rigid: the root moved with the torso (Humanoid's root sways ~1 mm on its springs)
    np.testing.assert_allclose(nxt.obs[:, :2], qpos[:, :2] + velocity * raw._dt, atol=1e-4)


@pytest.mark.parametrize("task_name", CIRCLE_TASKS)
def test_circle_reset_on_radius_10_at_varied_angles(task_name):
  """The reset distribution, eagerly (no compile): the root exactly on the circle, the rest v5's noise."""
  raw = envs_mjx.make(task_name, wrap=False)
  sample = [raw._sample_initial_state(key) for key in jax.random.split(jax.random.PRNGKey(12), 24)]
  qpos = np.stack([np.asarray(q) for q, _ in sample])
  root = qpos[:, :2]
  np.testing.assert_allclose(np.hypot(root[:, 0], root[:, 1]), 10.0, rtol=1e-6)  # exactly on it, as the original
  angles = np.arctan2(root[:, 1], root[:, 0])
  assert len(np.unique(np.round(angles, 3))) == len(angles)
  assert scipy.stats.kstest(angles, scipy.stats.uniform(loc=-np.pi, scale=2 * np.pi).cdf).pvalue > 1e-3
  noise = (qpos - raw.mj_model.qpos0)[:, 2:]
  scale = raw.config.reset_noise_scale
  assert np.all(np.abs(noise) <= scale + 1e-6) and np.abs(noise).max() > 0.5 * scale
  # The reference point starts on the circle too (Humanoid's mass centre sits within cm of its root).
  mass = raw.mj_model.body_mass / raw.mj_model.body_mass.sum()
  for q in qpos:
    xpos, xipos = kinematics(raw.mj_model, q)
    point = xpos[1, :2] if task_name == "ant-circle" else (mass @ xipos)[:2]
    assert abs(np.hypot(*point) - 10.0) < 0.05


def test_compiled_circle_reset_matches_its_sampler():
  env = compiled("ant-circle")
  state = env.reset(keys(13))
  root = np.asarray(state.pipeline_state.qpos[:, :2])
  np.testing.assert_allclose(np.hypot(root[:, 0], root[:, 1]), 10.0, rtol=1e-6)
  np.testing.assert_array_equal(state.obs[:, :2], root)
  reset_keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys(13))  # SafeEpisodeWrapper.reset's split
  np.testing.assert_allclose(root, [np.asarray(env.raw._sample_initial_state(k)[0][:2]) for k in reset_keys],
                             rtol=1e-6)


# --- termination, auto-reset, time limit, episode statistics ---------------------------------------------

def test_unhealthy_state_terminates_auto_resets_and_fills_episode_stats(task, env):
  raw = env.raw
  gamma = raw.cost_discount
  assert gamma == (0.995 if task in CIRCLE_TASKS else 0.99)
  state = env.reset(keys(9))
  if task in CIRCLE_TASKS:  # slot 0 at x = 10 (cost 1 every step), slot 1 at x = 0 (cost 0)
    qpos = np.array(state.pipeline_state.qpos)
    qpos[0, :2], qpos[1, :2] = [10.0, 0.0], [0.0, -10.0]
    state = place(state, qpos, np.asarray(state.pipeline_state.qvel), raw.mj_model)
  rewards, costs = [], []
  for t in range(3):
    state = env.step(state, random_actions(20 + t, raw, scale=0.2))
    rewards.append(np.asarray(state.reward, np.float64))
    costs.append(np.asarray(state.info["cost"], np.float64))
  np.testing.assert_array_equal(state.done, 0.0)
  # Slot 0 jumps above the healthy z range (Ant (0.2, 1.0], Humanoid (1.0, 2.0)): in the air, nothing breaks.
  qpos = np.array(state.pipeline_state.qpos)
  qpos[0, 2] = 1.5 if task.startswith("ant") else 2.5
  previous = place(state, qpos, np.asarray(state.pipeline_state.qvel), raw.mj_model)
  nxt = env.step(previous, random_actions(23, raw, scale=0.2))
  rewards.append(np.asarray(nxt.reward, np.float64))
  costs.append(np.asarray(nxt.info["cost"], np.float64))
  rewards, costs = np.stack(rewards), np.stack(costs)
  np.testing.assert_array_equal(nxt.done, [1.0, 0.0, 0.0, 0.0])
  np.testing.assert_array_equal(nxt.info["truncation"], 0.0)
  np.testing.assert_array_equal(nxt.info["steps"], [0, 4, 4, 4])
  np.testing.assert_array_equal(nxt.info["episode_length"][0], 4)
  discounted = np.sum(gamma ** np.arange(4) * costs[:, 0])
  np.testing.assert_allclose(nxt.info["episode_discounted_cost"][0], discounted, rtol=1e-5)
  np.testing.assert_allclose(nxt.info["episode_cost"][0], costs[:, 0].sum(), rtol=1e-5)
  np.testing.assert_allclose(nxt.info["episode_return"][0], rewards[:, 0].sum(), rtol=1e-5, atol=1e-4)
  if task in CIRCLE_TASKS:
    np.testing.assert_array_equal(costs[:, :2], [[1.0, 0.0]] * 4)
    np.testing.assert_allclose(nxt.info["episode_discounted_cost"][0], (1 - gamma ** 4) / (1 - gamma), rtol=1e-6)
  # The terminal step's own observation is kept; the slot continues from a fresh draw of the reset distribution.
  final_obs = np.asarray(nxt.info["final_obs"])
  z_index = 2 if task in CIRCLE_TASKS else 0
  assert final_obs[0, z_index] > (1.0 if task.startswith("ant") else 2.0)
  fresh = env.reset(previous.info["reset_key"])  # the wrapper draws its fresh state from exactly this key
  np.testing.assert_array_equal(nxt.obs[0], fresh.obs[0])
  assert abs(float(nxt.obs[0, z_index]) - raw.mj_model.qpos0[2]) <= raw.config.reset_noise_scale + 1e-6
  np.testing.assert_array_equal(nxt.info["final_obs"][1:], nxt.obs[1:])
  for key in ("running_return", "running_cost", "running_discounted_cost"):
    assert float(nxt.info[key][0]) == 0.0
  if task in CIRCLE_TASKS:
    assert np.hypot(*np.asarray(nxt.pipeline_state.qpos[0, :2])) == pytest.approx(10.0, rel=1e-6)


@pytest.mark.parametrize("task_name", CIRCLE_PARAMS)
def test_truncation_at_a_short_episode_length(task_name):
  env = compiled(task_name)
  assert env.env.episode_length == CIRCLE_EPISODE_LENGTH
  state = env.reset(keys(11))
  for t in range(1, CIRCLE_EPISODE_LENGTH + 1):
    previous = state
    state = env.step(state, random_actions(30 + t, env.raw, scale=0.2))
    at_limit = float(t == CIRCLE_EPISODE_LENGTH)
    np.testing.assert_array_equal(state.done, at_limit)
    np.testing.assert_array_equal(state.info["truncation"], at_limit)
  np.testing.assert_array_equal(state.info["episode_length"], CIRCLE_EPISODE_LENGTH)
  np.testing.assert_array_equal(state.info["steps"], 0)
  np.testing.assert_array_equal(state.obs, env.reset(previous.info["reset_key"]).obs)
  assert not np.allclose(state.info["final_obs"], state.obs)


# --- configuration ----------------------------------------------------------------------------------------

def test_circle_tasks_reject_the_safety_gymnasium_cost_mode():
  for name in CIRCLE_TASKS:
    with pytest.raises(ValueError, match="cost_mode='safety_gymnasium' has no meaning for circle tasks"):
      envs_mjx.make_config(name, cost_mode="safety_gymnasium")
    config = envs_mjx.default_config(name)
    assert config.threshold == 50.0 and config.cost_discount == 0.995 and config.threshold_is_discounted
    assert math.isnan(config.velocity_limit)


@pytest.mark.parametrize("task_name", TASKS_3D)
def test_bad_overrides_fail_clearly(task_name):
  with pytest.raises(ValueError, match=r"unknown override\(s\) \['speed_limit'\].*valid fields:.*healthy_z_range"):
    envs_mjx.make_config(task_name, speed_limit=1.0)
  with pytest.raises(ValueError, match="solver must be one of \\('newton', 'cg'\\) \\(MJX has no PGS\\)"):
    envs_mjx.make_config(task_name, solver="pgs")
  with pytest.raises(ValueError, match=r"healthy_z_range must be a \(low, high\) pair .* got \(1.0, 0.2\)"):
    envs_mjx.make_config(task_name, healthy_z_range=(1.0, 0.2))
  with pytest.raises(ValueError, match="include_cfrc_ext_in_observation must be a bool"):
    envs_mjx.make_config(task_name, include_cfrc_ext_in_observation=1)
  with pytest.raises(ValueError, match="solver_iterations must be None or a positive int"):
    envs_mjx.make_config(task_name, solver_iterations=0)
  assert envs_mjx.make_config(task_name, healthy_z_range=[0.5, 3]).healthy_z_range == (0.5, 3.0)
  if task_name in CIRCLE_TASKS:  # the circle reward has no v5 weights to set
    with pytest.raises(ValueError, match=r"unknown override\(s\) \['ctrl_cost_weight'\]"):
      envs_mjx.make_config(task_name, ctrl_cost_weight=0.1)
    with pytest.raises(ValueError, match="x_limit must be a finite number > 0"):
      envs_mjx.make_config(task_name, x_limit=0.0)
  else:
    with pytest.raises(ValueError, match="contact_cost_weight must be a number >= 0"):
      envs_mjx.make_config(task_name, contact_cost_weight=-1.0)
    with pytest.raises(ValueError, match=r"unknown override\(s\) \['x_limit'\]"):
      envs_mjx.make_config(task_name, x_limit=3.0)
  with pytest.raises(dataclasses.FrozenInstanceError):
    envs_mjx.default_config(task_name).frame_skip = 2


@pytest.mark.parametrize("task_name", SPEED_TASKS)
def test_defaults_follow_v5_but_for_contact_forces(task_name):
  """Every v5 argument we expose has v5's default, except the documented contact-force departure."""
  import gymnasium

  gym_class = type(gymnasium.make(GYM_IDS[task_name]).unwrapped)
  gym_defaults = {name: p.default for name, p in inspect.signature(gym_class.__init__).parameters.items()
                  if p.default is not inspect.Parameter.empty}
  config = envs_mjx.default_config(task_name)
  fields = {f.name for f in dataclasses.fields(config)}
  not_exposed = {"xml_file", "default_camera_config", "exclude_current_positions_from_observation"}
  if task_name == "ant-speed":
    not_exposed |= {"main_body"}  # fixed to v5's default, the torso
  else:
    not_exposed |= {"include_cinert_in_observation", "include_cvel_in_observation",
                    "include_qfrc_actuator_in_observation"}  # fixed to v5's default, True
  assert set(gym_defaults) - fields == not_exposed
  departures = {"contact_cost_weight": 0.0, "include_cfrc_ext_in_observation": False}
  for name in set(gym_defaults) & fields:
    expected = departures.get(name, gym_defaults[name])
    assert getattr(config, name) == (tuple(expected) if isinstance(expected, tuple) else expected), name
  raw = envs_mjx.make(task_name, wrap=False)
  assert raw.xml_file == gym_defaults["xml_file"] and raw._dt == pytest.approx(
      gym_defaults["frame_skip"] * {"ant-speed": 0.01, "humanoid-speed": 0.003}[task_name])
  assert raw.mj_model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
  assert (raw.mj_model.opt.iterations, raw.mj_model.opt.ls_iterations) == {"ant-speed": (8, 16),
                                                                              "humanoid-speed": (4, 8)}[task_name]


def test_contact_force_and_collision_options_build():
  """Options that change the model or the observation (their physics is checked in test_parity_3d.py)."""
  sizes = {"ant-speed": 105, "humanoid-speed": 348, "ant-circle": 107, "humanoid-circle": 350}
  for name, size in sizes.items():
    assert envs_mjx.make(name, include_cfrc_ext_in_observation=True).observation_size == size
  from mujoco import mjx

  full = envs_mjx.make("humanoid-speed", wrap=False)
  floor_only = envs_mjx.make("humanoid-speed", wrap=False, self_collisions=False)
  assert mjx.make_data(full.sys)._impl.ncon == 138 and mjx.make_data(floor_only.sys)._impl.ncon == 29
  assert envs_mjx.make("humanoid-speed", wrap=False, solver="cg").mj_model.opt.solver == mujoco.mjtSolver.mjSOL_CG
