"""Parity of the four planar speed tasks with Gymnasium's v5 tasks (MuJoCo, float64).

Eight episodes per task, Gym seeds 0..7: each MJX env slot starts from Gym's reset qpos/qvel and both take
the same uniform random actions for up to 50 steps (hopper and walker2d topple and terminate within
10-50 steps). Gym runs with MJX's solver caps (4 Newton / 8 line-search iterations) patched into its
model; `test_drift_from_the_unpatched_gym_task` compares with Gym as shipped (the XML's 100 / 50).

Tolerance: |mjx - gym| <= TOL * (1 + |gym|), TOL = 1e-3, on observations, rewards and costs. MJX runs in
float32, Gym in float64: one step agrees to ~1e-6 (rounding of positions ~1 and velocities up to 10),
and contacts then amplify the rounding. Largest normalised differences measured on these episodes:
hopper 8.7e-6, walker2d 2.3e-4, swimmer 3.0e-6 (all steps), halfcheetah 1.7e-4 over its first 5
steps, 3.5e-4 by step 10, 3e-2 by step 20 and ~5 by step 50; rewards and costs within 3e-5
(halfcheetah: first 5 steps). A modelling error (a missing reward term, the v4 XML, another dt, reset
or clipping) shows above 1e-2 within the first steps. Halfcheetah's contacts (feet and head,
stick/slip) part the float32 trajectory from Gym's: here after 15-50 steps, on 16 other episodes
after 6-35 (median 18). So it is compared over its first 5 steps, and its divergence after that is
pinned (finite, bounded, same mean speed);
MJX in float64 follows Gym over all 50 steps (`test_halfcheetah_float64_follows_gym`, slow): the
divergence is float32 rounding, not a modelling difference.
"""

from __future__ import annotations

import functools

import gymnasium
import jax
import numpy as np
import pytest

from env_testing import BATCH, GYM_IDS, PLANAR_TASKS, compiled, keys, place

TOL = 1e-3
HORIZON = 50
# Steps over which float32 MJX and float64 Gym trajectories must agree within TOL (see the docstring).
AGREEING_STEPS = {"hopper-speed": HORIZON, "walker2d-speed": HORIZON, "swimmer-speed": HORIZON,
                  "halfcheetah-speed": 5}


def make_gym(task, solver_iterations=None, ls_iterations=None):
  env = gymnasium.make(GYM_IDS[task]).unwrapped  # no TimeLimit: 50 steps never reach it
  if solver_iterations is not None:
    env.model.opt.iterations = solver_iterations
  if ls_iterations is not None:
    env.model.opt.ls_iterations = ls_iterations
  return env


def gym_rollouts(task, actions, solver_iterations=None, ls_iterations=None):
  """Gym episodes with seeds 0..BATCH-1, each until termination or HORIZON steps."""
  episodes = []
  for seed in range(BATCH):
    env = make_gym(task, solver_iterations, ls_iterations)
    env.reset(seed=seed)
    episode = dict(qpos=env.data.qpos.copy(), qvel=env.data.qvel.copy(), obs=[], reward=[], terminated=[],
                   info=[])
    for t in range(HORIZON):
      obs, reward, terminated, _, info = env.step(actions[t, seed])
      episode["obs"].append(obs)
      episode["reward"].append(reward)
      episode["terminated"].append(terminated)
      episode["info"].append(info)
      if terminated:
        break
    episodes.append(episode)
  return episodes


def gym_cost(task, info):
  if task == "swimmer-speed":
    return np.hypot(info["x_velocity"], info["y_velocity"])
  return abs(info["x_velocity"])


@functools.cache
def rollout(task):
  """(task, actions, Gym episodes with MJX's solver settings, the MJX steps of the same episodes)."""
  env = compiled(task)
  config = env.raw.config
  actions = np.random.default_rng(1234).uniform(-1.0, 1.0, (HORIZON, BATCH, env.env.action_size)).astype(np.float32)
  episodes = gym_rollouts(task, actions, config.solver_iterations, config.ls_iterations)
  state = env.reset(keys(0))
  state = place(state, np.stack([e["qpos"] for e in episodes]), np.stack([e["qvel"] for e in episodes]))
  steps = []
  for t in range(HORIZON):
    state = env.step(state, actions[t])
    steps.append(jax.tree.map(np.asarray, dict(obs=state.info["final_obs"], reward=state.reward, done=state.done,
                                               truncation=state.info["truncation"], cost=state.info["cost"],
                                               metrics=state.metrics)))
  return task, actions, episodes, steps


@pytest.fixture(scope="module", params=PLANAR_TASKS)
def task(request):
  return request.param


@pytest.fixture(scope="module")
def rollouts(task):
  return rollout(task)


def normalised_error(mjx_value, gym_value):
  """max |mjx - gym| / (1 + |gym|): the tolerance is absolute for small entries, relative for large ones."""
  gym_value = np.asarray(gym_value, np.float64)
  return float(np.max(np.abs(np.asarray(mjx_value, np.float64) - gym_value) / (1.0 + np.abs(gym_value))))


def compared_steps(task, episodes):
  """(step, slot) pairs to compare: while Gym's episode runs, within the agreeing horizon."""
  return [(t, b) for b, e in enumerate(episodes) for t in range(min(len(e["obs"]), AGREEING_STEPS[task]))]


def test_observations_rewards_costs_agree(rollouts):
  task, _, episodes, steps = rollouts
  pairs = compared_steps(task, episodes)
  assert len(pairs) >= BATCH * min(8, AGREEING_STEPS[task])
  worst = dict(obs=0.0, reward=0.0, cost=0.0)
  for t, b in pairs:
    episode, step = episodes[b], steps[t]
    worst["obs"] = max(worst["obs"], normalised_error(step["obs"][b], episode["obs"][t]))
    worst["reward"] = max(worst["reward"], normalised_error(step["reward"][b], episode["reward"][t]))
    worst["cost"] = max(worst["cost"], normalised_error(step["cost"][b], gym_cost(task, episode["info"][t])))
  assert all(value <= TOL for value in worst.values()), worst


def test_reward_terms_agree(rollouts):
  """Each reward term and velocity of v5's info, on the steps where MJX's metrics are the step's own."""
  task, _, episodes, steps = rollouts
  for t, b in compared_steps(task, episodes):
    if steps[t]["done"][b]:
      continue  # the wrapper replaced the metrics with the next episode's reset metrics
    info = episodes[b]["info"][t]
    for key in steps[t]["metrics"]:
      assert key in info, key
      np.testing.assert_allclose(steps[t]["metrics"][key][b], info[key], rtol=TOL, atol=TOL,
                                 err_msg=f"{key} at step {t}")


def test_termination_agrees(rollouts):
  task, _, episodes, steps = rollouts
  for b, episode in enumerate(episodes):
    for t, terminated in enumerate(episode["terminated"]):
      assert steps[t]["done"][b] == float(terminated), (b, t)
      assert steps[t]["truncation"][b] == 0.0
  if task in ("hopper-speed", "walker2d-speed"):
    # Random actions topple both robots within the horizon: the unhealthy checks are exercised.
    assert sum(e["terminated"][-1] for e in episodes) >= BATCH // 2
    terminal = [(len(e["obs"]) - 1, b) for b, e in enumerate(episodes) if e["terminated"][-1]]
    for t, b in terminal:  # v5 gives no survive reward on the terminal step
      assert episodes[b]["info"][t]["reward_survive"] == 0.0
      assert normalised_error(steps[t]["reward"][b], episodes[b]["reward"][t]) <= TOL


def test_halfcheetah_divergence_is_bounded():
  """After its first steps the float32 halfcheetah parts from Gym (see the docstring): pin how far."""
  task, _, episodes, steps = rollout("halfcheetah-speed")
  errors = np.array([[normalised_error(steps[t]["obs"][b], episodes[b]["obs"][t]) for b in range(BATCH)]
                     for t in range(HORIZON)])
  assert np.all(np.isfinite(errors))
  assert np.max(errors[:AGREEING_STEPS[task]]) <= TOL
  assert np.max(errors[AGREEING_STEPS[task]:]) > TOL  # it does part: else compare longer
  assert np.max(errors) < 30.0  # different gaits, same physics: obs stay in the same range
  mjx_speed = np.mean([steps[t]["metrics"]["x_velocity"] for t in range(HORIZON)])
  gym_speed = np.mean([e["info"][t]["x_velocity"] for e in episodes for t in range(HORIZON)])
  assert abs(mjx_speed - gym_speed) < 0.5, (mjx_speed, gym_speed)


def agreeing_steps(mjx_obs, gym_obs):
  """Leading steps over which two observation sequences stay within the tolerance."""
  n = min(len(mjx_obs), len(gym_obs))
  errors = [normalised_error(a, b) for a, b in zip(mjx_obs[:n], gym_obs[:n])]
  parted = np.nonzero(np.array(errors) > TOL)[0]
  return int(parted[0]) if parted.size else n


def test_drift_from_the_unpatched_gym_task(rollouts):
  """MJX's defaults against Gym as shipped (the XML's 100 / 50 iterations), not patched to MJX's cap.

  Wherever MJX parts from the unpatched Gym earlier than from the patched one, the cap alone explains
  it: Gym itself, capped the same way, parts from the unpatched Gym no later. Measured here: walker2d
  episode 1 (42 steps) agrees with Gym as shipped for 24 steps, with the patched Gym for all 42.
  """
  task, actions, episodes, steps = rollouts
  unpatched = gym_rollouts(task, actions)
  mjx_obs = np.stack([step["obs"] for step in steps])  # (HORIZON, BATCH, obs)
  affected = 0
  for b, (patched_episode, xml_episode) in enumerate(zip(episodes, unpatched)):
    horizon = min(len(xml_episode["obs"]), AGREEING_STEPS[task])
    vs_unpatched = agreeing_steps(mjx_obs[:, b], xml_episode["obs"])
    if vs_unpatched < horizon:
      affected += 1
      gym_vs_gym = agreeing_steps(patched_episode["obs"], xml_episode["obs"])
      assert vs_unpatched >= gym_vs_gym, (b, vs_unpatched, gym_vs_gym)
  assert affected <= 1  # the cap binds rarely (MuJoCo needs > 4 Newton iterations in < 0.01% of substeps)


@pytest.mark.slow
def test_halfcheetah_float64_follows_gym():
  """MJX in float64 follows Gym over 50 halfcheetah steps: the float32 divergence is rounding, not physics.

  Compiles a float64 step (~30 s) and is the one place jax_enable_x64 is on (a scoped context)."""
  import envs_mjx

  with jax.enable_x64(True):
    raw = envs_mjx.make("halfcheetah-speed", wrap=False)
    actions = np.random.default_rng(1234).uniform(-1.0, 1.0, (HORIZON, BATCH, raw.action_size))
    episodes = gym_rollouts("halfcheetah-speed", actions, raw.config.solver_iterations, raw.config.ls_iterations)
    init_state, step = jax.jit(jax.vmap(raw.init_state)), jax.jit(jax.vmap(raw.step))
    state = init_state(np.stack([e["qpos"] for e in episodes]), np.stack([e["qvel"] for e in episodes]))
    worst = 0.0
    for t in range(HORIZON):
      state = step(state, actions[t])
      qpos, qvel = np.asarray(state.pipeline_state.qpos), np.asarray(state.pipeline_state.qvel)
      mjx_obs = np.concatenate([qpos[:, 1:], qvel], axis=1)  # not state.obs: that is cast to float32
      worst = max(worst, max(np.max(np.abs(mjx_obs[b] - episodes[b]["obs"][t])) for b in range(BATCH)))
  assert worst < 1e-4, worst
