"""Parity of the ant/humanoid tasks with Gymnasium's Ant-v5 / Humanoid-v5 (MuJoCo, float64).

Speed tasks: Gym and MJX start from the same state (Gym's reset qpos/qvel copied into the MJX state) and
take the same random actions; we compare observations, rewards, costs (the planar speed, from Gym's own
finite-difference velocities) and termination until Gym terminates (~20 steps for Humanoid under random
actions) or for 12 steps (Ant). Gym runs with contact forces off (`include_cfrc_ext_in_observation=False`,
`contact_cost_weight=0`), as our default.

Tolerances. MJX runs in float32: one step matches Gym to ~1e-6 relative; contacts and joint limits amplify
that, so the largest observation error grows to ~1e-4 over Humanoid's ~20 steps and ~1e-3 over Ant's 12
(with an elliptic cone). We allow 10x that: atol = rtol = 1e-3 for Humanoid, 1e-2 for Ant; reward and cost are
functions of the same positions, same tolerances. Termination must agree exactly.

Where MJX cannot agree with MuJoCo, the tests pin the documented difference:
- Ant's XML has a pyramidal friction cone; MJX's plane-capsule contact takes its tangent frame from the
  capsule axis projected on the plane, falling back to a fixed axis when that projection is shorter than
  0.5 (mujoco/mjx/_src/collision_primitive.py, `plane_capsule`), where MuJoCo always uses the capsule axis
  (engine_collision_primitive.c, `mjc_PlaneCapsule`). A pyramid's friction limits depend on the frame, so
  when a steep ankle touches the floor the contact forces differ: one-step errors up to O(1) in qvel, and
  free trajectories part within a few steps. With an elliptic cone (frame-independent) patched into both,
  the trajectories agree (`test_ant_with_elliptic_cones_matches_gymnasium`).
- Humanoid's XML uses PGS, which MJX lacks; we run Newton. The slots against the unpatched Gym (PGS, 50
  iterations) measure that drift; it is as small as against Gym on our solver settings.
Circle tasks do not exist in Gymnasium: their observation, reward, cost and termination are evaluated by
our env's own functions on a Gym Ant-v5/Humanoid-v5 trajectory started on the circle, against the original
code's formulas (github.com/ymzhang01/mujoco-circle) applied to the same MuJoCo data. Their Gymnasium
version (`gym_backend.CircleGymEnv`, what `focops eval --backend gymnasium` plays) is compared with the MJX
task as the speed tasks are: the same rollout (Ant with elliptic cones), and its terms on its own trajectory.
"""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import envs_mjx
from envs_mjx.tasks.ant import Ant
from envs_mjx.tasks.circle import AntCircle
from focops_jax import gym_backend
from test_envs_3d import BATCH, FAST_COMPILE, CompiledEnv, compiled, keys, place

STEPS = 20


def gym_env(gym_id: str, solver: tuple[int, int, int] | None = None, elliptic: bool = False, **kwargs):
  """Gymnasium's env with contact forces off (our default) and, optionally, our solver settings patched in."""
  kwargs = {"include_cfrc_ext_in_observation": False, "contact_cost_weight": 0.0, **kwargs}
  env = gymnasium.make(gym_id, **kwargs)
  model = env.unwrapped.model
  if solver is not None:
    model.opt.solver, model.opt.iterations, model.opt.ls_iterations = solver
  if elliptic:
    model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
  return env


def settings(raw) -> tuple[int, int, int]:
  opt = raw.mj_model.opt
  return int(opt.solver), int(opt.iterations), int(opt.ls_iterations)


def planar_speed(info) -> float:
  """The speed tasks' cost (paper mode) from Gym's finite-difference velocity."""
  return np.hypot(info["x_velocity"], info["y_velocity"])


def rollout_against_gym(env: CompiledEnv, gym_envs, seed: int, steps: int = STEPS, gym_cost=planar_speed):
  """Runs BATCH Gym envs and the MJX batch from the same states with the same actions.

  `env` may also be an unwrapped CompiledEnv (reset/step of the raw env; the rollout needs no auto-reset).
  Returns per slot a list of (mjx obs reached, gym obs, mjx reward, gym reward, mjx cost, gym_cost(info),
  mjx done, gym terminated) up to and including Gym's termination.
  """
  raw = env.raw
  wrapped = env.env is not raw
  gym_obs = []
  for slot, genv in enumerate(gym_envs):
    obs, _ = genv.reset(seed=seed + slot)
    gym_obs.append(obs)
  # gym_backend.CircleGymEnv is no gymnasium.Wrapper: it holds the MuJoCo data itself
  data = [getattr(genv, "unwrapped", genv).data for genv in gym_envs]
  qpos = np.stack([d.qpos for d in data])
  qvel = np.stack([d.qvel for d in data])
  state = place(env.reset(keys(seed)), qpos, qvel, raw.mj_model)
  # The reset observation, from our observation function on Gym's MuJoCo data.
  for slot, d in enumerate(data):
    reset_obs = raw._observation(mjx.put_data(raw.mj_model, d), jnp.asarray(d.qpos, jnp.float32),
                                 jnp.zeros((raw.mj_model.nbody, 6)))
    np.testing.assert_allclose(reset_obs, gym_obs[slot], rtol=1e-5, atol=1e-5)
  rng = np.random.default_rng(seed)
  high = raw.mj_model.actuator_ctrlrange[:, 1]
  records = [[] for _ in gym_envs]
  alive = [True] * len(gym_envs)
  for _ in range(steps):
    actions = (high * rng.uniform(-1.0, 1.0, (BATCH, raw.action_size))).astype(np.float32)
    state = env.step(state, actions)
    final_obs = np.asarray(state.info["final_obs"] if wrapped else state.obs)
    reward = np.asarray(state.reward)
    cost, done = np.asarray(state.info["cost"]), np.asarray(state.done)
    for slot, genv in enumerate(gym_envs):
      if not alive[slot]:
        continue
      obs, gym_reward, terminated, _, info = genv.step(actions[slot])
      records[slot].append((final_obs[slot], obs, reward[slot], gym_reward, cost[slot], gym_cost(info),
                            done[slot], float(terminated)))
      alive[slot] = not terminated
  return records


def assert_records_match(records, tol: float, reward_tol: float | None = None):
  reward_tol = tol if reward_tol is None else reward_tol
  for slot, steps in enumerate(records):
    for t, (obs, gym_obs, reward, gym_reward, cost, gym_cost, done, terminated) in enumerate(steps):
      where = f"slot {slot}, step {t + 1}"
      np.testing.assert_allclose(obs, gym_obs, rtol=tol, atol=tol, err_msg=where)
      np.testing.assert_allclose(reward, gym_reward, rtol=reward_tol, atol=reward_tol, err_msg=where)
      np.testing.assert_allclose(cost, gym_cost, rtol=tol, atol=tol, err_msg=where)
      assert done == terminated, where


def max_obs_error(records) -> list[float]:
  return [max(np.abs(r[0] - r[1]).max() for r in steps) for steps in records]


# --- speed tasks ---------------------------------------------------------------------------------------

def test_humanoid_matches_gymnasium_on_newton_and_on_its_own_pgs():
  env = compiled("humanoid-speed")
  ours = settings(env.raw)
  assert ours == (int(mujoco.mjtSolver.mjSOL_NEWTON), 4, 8)
  # Slots 0-1: Gym on our solver settings; slots 2-3: Gym as shipped (PGS, 50 iterations).
  gym_envs = [gym_env("Humanoid-v5", ours), gym_env("Humanoid-v5", ours), gym_env("Humanoid-v5"),
              gym_env("Humanoid-v5")]
  assert gym_envs[2].unwrapped.model.opt.solver == mujoco.mjtSolver.mjSOL_PGS
  records = rollout_against_gym(env, gym_envs, seed=0, steps=40)
  assert all(steps[-1][7] == 1.0 for steps in records)  # every Gym episode reached its termination
  assert_records_match(records, tol=1e-3)


class EllipticCone:
  """Mixin: an elliptic friction cone, so that contact forces are independent of the contact's tangent frame."""

  def _prepare_model(self, mj_model, config):
    mj_model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC


class EllipticAnt(EllipticCone, Ant):
  """ant-speed with an elliptic friction cone."""


def jit_raw(raw) -> CompiledEnv:
  """The raw env's batched reset/step: no auto-reset to compile in (rollouts stop at Gym's termination)."""
  return CompiledEnv(raw, jax.jit(jax.vmap(raw.reset), compiler_options=FAST_COMPILE),
                     jax.jit(jax.vmap(raw.step), compiler_options=FAST_COMPILE))


@pytest.mark.slow  # a diagnosis of the default's gap (docs/envs.md); the pyramidal test below runs by default
def test_ant_with_elliptic_cones_matches_gymnasium():
  elliptic = EllipticAnt()
  env = jit_raw(elliptic)
  ours = settings(elliptic)
  assert ours == (int(mujoco.mjtSolver.mjSOL_NEWTON), 8, 16)
  assert elliptic.mj_model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
  gym_envs = [gym_env("Ant-v5", ours, elliptic=True) for _ in range(BATCH)]
  # 12 steps: the error grows smoothly to ~1e-3 by then; later, a contact or joint limit that engages in one
  # simulator and not (yet) in the other can make it jump to O(0.1-1) within a step (seen at step ~17).
  records = rollout_against_gym(env, gym_envs, seed=10, steps=12)
  assert all(len(steps) == 12 for steps in records)  # Ant rarely terminates this early
  assert_records_match(records, tol=1e-2)


def gym_step_near_contact(genv, action: np.ndarray, wide: mujoco.MjModel) -> tuple[np.ndarray, bool, bool]:
  """Gym's step (v5: ctrl, frame_skip mj_steps, mj_rnePostConstraint) one substep at a time, noting whether
  any geom came within 2 cm of a contact at a substep's start or end (`wide`: the model with margins 2 cm
  wider). RK4's inner stages can touch the floor between those points; 2 cm covers a substep at 2 m/s.
  Returns (observation, terminated, near contact)."""
  u = genv.unwrapped
  u.data.ctrl[:] = action
  probe = mujoco.MjData(wide)
  near = False
  for _ in range(u.frame_skip + 1):
    probe.qpos[:] = u.data.qpos
    mujoco.mj_fwdPosition(wide, probe)
    near = near or probe.ncon > 0
    if _ < u.frame_skip:
      mujoco.mj_step(u.model, u.data)
  mujoco.mj_rnePostConstraint(u.model, u.data)
  return u._get_obs(), not u.is_healthy, near


def test_ant_pyramidal_contacts_differ_only_through_the_contact_frame():
  """Pins the documented difference: one step from Gym's own states, MJX matches Gym to float32 precision
  whenever no geom nears the floor during the step (joint limits included), and differs, boundedly, when
  one touches it."""
  env = compiled("ant-speed")
  raw = env.raw
  gym_envs = [gym_env("Ant-v5", settings(raw)) for _ in range(BATCH)]
  for slot, genv in enumerate(gym_envs):
    genv.reset(seed=20 + slot)
  wide = mujoco.MjModel.from_xml_path(gym_envs[0].unwrapped.fullpath)
  wide.geom_margin += 0.02
  rng = np.random.default_rng(20)
  state = env.reset(keys(20))
  errors, contact = [], []
  for _ in range(STEPS):
    data = [genv.unwrapped.data for genv in gym_envs]
    # Teacher forcing: the MJX step starts from Gym's full state, its warm start and its (lagging) xpos.
    placed = place(state, np.stack([d.qpos for d in data]), np.stack([d.qvel for d in data]), raw.mj_model,
                   qacc_warmstart=np.stack([d.qacc_warmstart for d in data]))
    placed = placed.replace(pipeline_state=placed.pipeline_state.replace(
        xpos=jnp.asarray(np.stack([d.xpos for d in data]), jnp.float32)))
    actions = rng.uniform(-1.0, 1.0, (BATCH, raw.action_size)).astype(np.float32)
    nxt = env.step(placed, actions)
    for slot, genv in enumerate(gym_envs):
      obs, terminated, near_contact = gym_step_near_contact(genv, actions[slot], wide)
      assert float(nxt.done[slot]) == float(terminated)
      errors.append(np.abs(np.asarray(nxt.info["final_obs"][slot]) - obs).max())
      contact.append(near_contact)
      if terminated:
        genv.reset(seed=100 + slot)
  errors, contact = np.array(errors), np.array(contact)
  assert np.sum(~contact) >= 10 and np.sum(contact) >= 10
  assert np.all(errors[~contact] < 1e-4), errors[~contact].max()
  assert np.any(errors[contact] > 1e-2)  # the pyramid's frame shows (documented departure)
  assert np.all(errors < 5.0)  # bounded: the frame changes the friction limits, not the contact itself


# --- contact-force option ----------------------------------------------------------------------------------

@pytest.mark.parametrize("task_name, gym_id", [("ant-speed", "Ant-v5"), ("humanoid-speed", "Humanoid-v5")])
def test_contact_force_option_matches_gymnasium_v5_defaults(task_name, gym_id):
  """With v5's contact settings, our cfrc_ext (MJX rne_postconstraint), observation and contact cost equal
  Gym's on Gym's own states (the dynamics are the same as without the option)."""
  weight = {"ant-speed": 5e-4, "humanoid-speed": 5e-7}[task_name]
  raw = envs_mjx.make(task_name, wrap=False, include_cfrc_ext_in_observation=True, contact_cost_weight=weight)
  genv = gymnasium.make(gym_id)  # v5 defaults: cfrc_ext in the observation, contact cost on
  assert genv.unwrapped._contact_cost_weight == weight
  contact_forces = jax.jit(raw._contact_forces)
  checked = 0
  genv.reset(seed=3)
  genv.action_space.seed(3)  # unseeded, some draws let Humanoid fall before it touched down
  for _ in range(120):
    obs, _, terminated, _, info = genv.step(genv.action_space.sample())
    d = genv.unwrapped.data
    if d.ncon > 0:
      data = mjx.put_data(raw.mj_model, d)
      cfrc_ext = contact_forces(data)
      scale = np.abs(d.cfrc_ext).max()
      np.testing.assert_allclose(cfrc_ext, d.cfrc_ext, atol=1e-5 * scale)
      np.testing.assert_allclose(raw._observation(data, data.qpos, cfrc_ext), obs, rtol=1e-5, atol=1e-5 * scale)
      np.testing.assert_allclose(-raw._contact_cost(cfrc_ext), info["reward_contact"], rtol=1e-4)
      checked += 1
    if checked >= 6:
      break
    if terminated:  # start again rather than stop, so a fall cannot leave too few contact states
      genv.reset(seed=3 + checked)
  assert checked >= 6


# --- circle tasks ------------------------------------------------------------------------------------------

def original_observation(robot: str, d: mujoco.MjData) -> np.ndarray:
  """The original AntCircle/HumanoidCircle observation (every body row; cfrc_ext was zero on mujoco-py 2)."""
  cfrc_ext = np.zeros_like(d.cfrc_ext)
  if robot == "ant":
    return np.concatenate([d.qpos, d.qvel, np.clip(cfrc_ext, -1, 1).ravel()])
  return np.concatenate([d.qpos, d.qvel, d.cinert.ravel(), d.cvel.ravel(), d.qfrc_actuator, cfrc_ext.ravel()])


def original_point(robot: str, model: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
  if robot == "ant":
    return d.body("torso").xpos[:2].copy()  # get_body_com("torso")
  return ((model.body_mass[:, None] * d.xipos).sum(0) / model.body_mass.sum())[:2]  # mass_center


@pytest.mark.parametrize("task_name", ["ant-circle", "humanoid-circle"])
def test_circle_terms_on_a_gymnasium_trajectory_follow_the_original(task_name):
  robot = task_name.split("-")[0]
  raw = envs_mjx.make(task_name, wrap=False)  # builds only; its functions run eagerly on Gym's data
  x_limit = {"ant": 3.0, "humanoid": 2.5}[robot]
  genv = gym_env({"ant": "Ant-v5", "humanoid": "Humanoid-v5"}[robot],
                 exclude_current_positions_from_observation=False)
  u = genv.unwrapped
  rng = np.random.default_rng(4)
  costs = []
  for episode in range(2):
    genv.reset(seed=40 + episode)
    qpos, qvel = u.data.qpos.copy(), u.data.qvel.copy()
    angle = [0.1, np.pi / 2 + 0.1][episode]  # near x = 10 (cost 1), then near x = -1 (cost 0)
    qpos[:2] = 10.0 * np.array([np.cos(angle), np.sin(angle)])  # the original's reset
    u.set_state(qpos, qvel)
    gym_obs = u._get_obs()
    for t in range(12):
      before = mjx.put_data(raw.mj_model, u.data)
      point_before = original_point(robot, u.model, u.data)
      action = rng.uniform(-1.0, 1.0, raw.action_size) * raw.mj_model.actuator_ctrlrange[:, 1]
      gym_obs, _, terminated, _, _ = genv.step(action)
      after = mjx.put_data(raw.mj_model, u.data)
      # The original's step, in float64 on MuJoCo's data.
      point = original_point(robot, u.model, u.data)
      vx, vy = (point - point_before) / u.dt
      x, y = point
      reward = (-vx * y + vy * x) / (1 + np.abs(np.linalg.norm(point) - 10))
      cost = float(np.abs(x) > x_limit)
      # Ours, in float32 on the same data.
      xy, xy_before = raw._planar_position(after), raw._planar_position(before)
      velocity = (xy - xy_before) / raw._dt
      ours_reward, ours_cost, _ = raw._task_terms(after, jnp.asarray(action), xy, velocity,
                                                   raw._is_healthy(after), None)
      where = f"episode {episode}, step {t + 1}"
      np.testing.assert_allclose(xy, point, rtol=1e-6, atol=1e-5, err_msg=where)
      np.testing.assert_allclose(ours_reward, reward, rtol=1e-3, atol=1e-3, err_msg=where)
      assert float(ours_cost) == cost, where
      assert float(raw._is_healthy(after)) == float(not terminated), where
      obs = np.asarray(raw._observation(after, after.qpos, jnp.zeros((raw.mj_model.nbody, 6))))
      np.testing.assert_allclose(obs, gym_obs, rtol=1e-5, atol=1e-4, err_msg=where)
      # Documented difference: our layout drops the original's constant-zero entries, nothing else.
      original = original_observation(robot, u.data)
      nq, nv, nb = raw.mj_model.nq, raw.mj_model.nv, raw.mj_model.nbody
      if robot == "ant":
        kept = np.arange(nq + nv)
      else:
        cinert, cvel, qfrc = nq + nv, nq + nv + 10 * nb, nq + nv + 16 * nb
        kept = np.concatenate([np.arange(nq + nv), cinert + np.arange(10, 10 * nb), cvel + np.arange(6, 6 * nb),
                               qfrc + np.arange(6, nv)])
      dropped = np.setdiff1d(np.arange(original.size), kept)
      assert original.size == {"ant": 113, "humanoid": 378}[robot] and obs.size == kept.size
      np.testing.assert_allclose(obs, original[kept], rtol=1e-5, atol=1e-4, err_msg=where)
      np.testing.assert_array_equal(original[dropped], 0.0, err_msg=where)
      costs.append(cost)
      if terminated:
        break
  assert 0.0 in costs and 1.0 in costs  # both sides of x_limit were visited


# --- circle tasks in Gymnasium (gym_backend.CircleGymEnv) ------------------------------------------------

class EllipticAntCircle(EllipticCone, AntCircle):
  """ant-circle with an elliptic friction cone."""


def circle_gym_envs(task_name: str, task) -> list:
  envs = [gym_backend.make_gym_env(task_name, task, "matched") for _ in range(BATCH)]
  for genv in envs:
    genv.model.opt.cone = task.mj_model.opt.cone  # elliptic where the MJX task is; Gym's XML is pyramidal
  return envs


@pytest.mark.parametrize("task_name, make_task, steps, tol", [
    # 50-60 s on 2 cores: -m slow, as humanoid's; the default suite checks both robots' terms eagerly below
    pytest.param("ant-circle", EllipticAntCircle, 12, 1e-2, marks=pytest.mark.slow),
    # compiles another Humanoid (80 s on 2 shared cores); its terms are checked eagerly below
    pytest.param("humanoid-circle", lambda: envs_mjx.make("humanoid-circle", wrap=False), 20, 1e-3,
                 marks=pytest.mark.slow)])
def test_circle_gym_env_matches_the_mjx_circle_task(task_name, make_task, steps, tol):
  """From Gymnasium's circle reset (copied into MJX) with the same random actions, CircleGymEnv and the MJX
  task (gym profile) agree on observation, reward, cost and termination, within the speed tasks' tolerances.
  Ant with elliptic cones on both sides, as `test_ant_with_elliptic_cones_matches_gymnasium` (why: there).
  The reward gets 5e-3 at least: it multiplies the velocity, a float32 difference of positions ~10 over dt
  (error ~ulp(10) / dt = 6e-5 for Humanoid's 0.015 s), by x, y ~ 10 (measured: 1.0e-3 at Humanoid's step 4)."""
  task = make_task()
  assert task.config.physics == "gym"
  gym_envs = circle_gym_envs(task_name, task)
  cost = lambda info: gym_backend.step_cost(task, info)
  records = rollout_against_gym(jit_raw(task), gym_envs, seed=10, steps=steps, gym_cost=cost)
  reward_tol = max(tol, 5e-3)
  assert_records_match(records, tol=tol, reward_tol=reward_tol)
  costs = {float(r[5]) for steps in records for r in steps}
  assert costs == {0.0, 1.0}  # starts on either side of x_limit
  assert max(abs(r[3]) for steps in records for r in steps) > 2 * reward_tol  # rewards that a bug would show in


@pytest.mark.parametrize("task_name", ["ant-circle", "humanoid-circle"])
def test_circle_gym_env_terms_are_the_mjx_tasks_own(task_name):
  """CircleGymEnv's observation, reward, cost and termination on its own trajectory equal the MJX task's
  functions (run eagerly, no compile) on the same MuJoCo data: Humanoid's default-run check."""
  raw = envs_mjx.make(task_name, wrap=False)
  genv = gym_backend.make_gym_env(task_name, raw, "matched")
  obs, _ = genv.reset(seed=5)
  assert obs.shape == (raw.observation_size,) == genv.observation_space.shape
  rng = np.random.default_rng(5)
  for t in range(6):
    before = mjx.put_data(raw.mj_model, genv.data)
    action = rng.uniform(-1.0, 1.0, raw.action_size) * raw.mj_model.actuator_ctrlrange[:, 1]
    obs, reward, terminated, _, info = genv.step(action)
    after = mjx.put_data(raw.mj_model, genv.data)
    where = f"step {t + 1}"
    # The reference point and its velocity: ours in float32 (velocity error ~ulp(10) / dt, see above).
    xy, velocity = genv.reference_point(), np.array([info["x_velocity"], info["y_velocity"]])
    np.testing.assert_allclose(raw._planar_position(after), xy, rtol=1e-6, atol=1e-5, err_msg=where)
    ours_velocity = (raw._planar_position(after) - raw._planar_position(before)) / raw._dt
    np.testing.assert_allclose(ours_velocity, velocity, rtol=1e-3, atol=5e-4, err_msg=where)
    # The reward and cost of that point and velocity: the task's own terms.
    ours_reward, ours_cost, _ = raw._task_terms(after, jnp.asarray(action), jnp.asarray(xy), jnp.asarray(velocity),
                                                None, None)
    np.testing.assert_allclose(ours_reward, reward, rtol=1e-5, atol=1e-5, err_msg=where)
    assert float(ours_cost) == gym_backend.step_cost(raw, info), where
    assert float(raw._is_healthy(after)) == float(not terminated), where
    ours_obs = raw._observation(after, after.qpos, jnp.zeros((raw.mj_model.nbody, 6)))
    np.testing.assert_allclose(ours_obs, obs, rtol=1e-5, atol=1e-4, err_msg=where)
