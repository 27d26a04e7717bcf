"""Physics profiles (envs_mjx/physics.py): selection, what each profile does to the model, where it is recorded.

Model edits are checked on the MjModel (no compile); stepping under jit/vmap compiles, so the default suite
steps swimmer-speed (the cheapest compile) and `-m slow` the other seven tasks.
"""

from __future__ import annotations

import dataclasses
import os
import re

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import envs_mjx
from envs_mjx.physics import PHYSICS, PhysicsProfile, colliding_pairs, keep_only_floor_contacts

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TASKS = envs_mjx.names()
STEPPED_BY_DEFAULT = ("swimmer-speed",)  # the cheapest compile; the other seven under -m slow
# Tasks whose fast candidates failed the fidelity gate, or that are not gated: `fast` keeps their gym settings
# (docs/envs.md).
FAST_IS_GYM = ("halfcheetah-speed", "humanoid-circle")
FAST_IS_CANDIDATE2 = ("ant-speed", "ant-circle", "walker2d-speed")  # first candidate failed, the second passed


def _docs_floor_geoms() -> dict[str, set[str]]:
  """docs/envs.md's physics-profile table: task -> the geoms that keep floor contacts under `fast`."""
  with open(os.path.join(ROOT, "docs", "envs.md")) as f:
    text = f.read()
  block = text.split("<!-- physics-profiles -->")[1].split("<!-- /physics-profiles -->")[0]
  rows = {}
  for line in block.splitlines():
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    if len(cells) >= 5 and cells[0] in TASKS:
      geoms = cells[4]
      rows[cells[0]] = set() if geoms in ("none", "—") else (
          None if geoms.startswith("the XML's") else set(re.findall(r"`([a-z0-9_]+)`", geoms)))
  return rows


@pytest.mark.parametrize("task", TASKS)
def test_gym_profile_is_gymnasiums_model_with_the_documented_caps(task):
  env = envs_mjx.make(task, wrap=False)
  assert env.config.physics == "gym"
  m = env.mj_model
  xml = mujoco.MjModel.from_xml_path(envs_mjx.base.gymnasium_asset(env.xml_file))
  assert m.opt.integrator == xml.opt.integrator  # RK4 for all but HalfCheetah (Euler)
  assert m.opt.disableflags == xml.opt.disableflags
  np.testing.assert_array_equal(m.geom_contype, xml.geom_contype)
  if task.startswith("humanoid"):
    return  # its self_collisions option is tested in test_envs_3d.py
  np.testing.assert_array_equal(m.geom_conaffinity, xml.geom_conaffinity)
  assert (m.opt.iterations, m.opt.ls_iterations) == (env.config.solver_iterations, env.config.ls_iterations)


@pytest.mark.parametrize("task", FAST_IS_GYM)
def test_fast_keeps_the_gym_model_where_the_gate_failed(task):
  gym, fast = envs_mjx.make(task, wrap=False), envs_mjx.make(task, wrap=False, physics="fast")
  assert fast.config.physics_profile == gym.config.physics_profile
  assert (fast.mj_model.opt.integrator, fast.mj_model.opt.iterations) == (gym.mj_model.opt.integrator,
                                                                         gym.mj_model.opt.iterations)
  assert _docs_floor_geoms()[task] is None  # docs/envs.md's table says so too


@pytest.mark.parametrize("task", TASKS)
def test_candidate_is_fast_where_the_gate_passed_and_selectable_where_it_failed(task):
  profiles = type(envs_mjx.make_config(task)).physics_profiles
  assert tuple(profiles) == PHYSICS
  candidate = profiles["candidate"]
  assert candidate.integrator == "euler" and not candidate.eulerdamp and candidate.solver_iterations == 2
  if task.startswith("ant"):  # the tasks with a second candidate (docs/envs.md)
    assert profiles["candidate2"] == dataclasses.replace(candidate, solver_iterations=3, substeps=2)
  elif task == "halfcheetah-speed":
    assert profiles["candidate2"] == dataclasses.replace(candidate, ls_iterations=8)
  elif task == "walker2d-speed":
    assert profiles["candidate2"] == dataclasses.replace(candidate, solver_iterations=3, ls_iterations=8)
  else:
    assert profiles["candidate2"] == candidate
  if task in FAST_IS_GYM:
    assert profiles["fast"] == profiles["gym"] != candidate
  elif task in FAST_IS_CANDIDATE2:
    assert profiles["fast"] == profiles["candidate2"] != candidate
  else:
    assert profiles["fast"] == candidate != profiles["gym"]
  assert envs_mjx.make_config(task, physics="candidate").solver_iterations == 2


@pytest.mark.parametrize("task", [t for t in TASKS if t not in FAST_IS_GYM])
def test_fast_profile_edits_the_model_as_docs_envs_md_says(task):
  env = envs_mjx.make(task, wrap=False, physics="fast")
  m = env.mj_model
  assert env.config.physics == "fast"
  assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
  assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
  caps = {"ant-speed": (3, 8), "ant-circle": (3, 8), "walker2d-speed": (3, 8),
          "humanoid-speed": (2, 8)}.get(task, (2, 4))
  assert (env.config.solver_iterations, env.config.ls_iterations) == caps == (m.opt.iterations, m.opt.ls_iterations)
  documented = _docs_floor_geoms()[task]
  profile = env.config.physics_profile
  pairs = set(colliding_pairs(m))
  if profile.floor_geoms is None:  # the XML's collisions (Swimmer: none at all)
    xml = mujoco.MjModel.from_xml_path(envs_mjx.base.gymnasium_asset(env.xml_file))
    assert documented is None or documented == set()
    assert pairs == set(colliding_pairs(xml))
  else:
    assert set(profile.floor_geoms) == documented
    assert pairs == {tuple(sorted(("floor", g))) for g in documented}  # no robot-robot pair left


def test_fast_prunes_collisions_it_measured_as_unused():
  """The fast models collide fewer pairs than Gymnasium's where contacts.json found pairs that never touch."""
  for task, pairs in (("hopper-speed", (7, 2)), ("walker2d-speed", (7, 4))):  # the planar robots that prune pairs
    assert (len(colliding_pairs(envs_mjx.make(task, wrap=False).mj_model)),
            len(colliding_pairs(envs_mjx.make(task, wrap=False, physics="fast").mj_model))) == pairs
  from envs_mjx.tasks.ant import ANT_FAST_CANDIDATE  # candidates not in use (docs/envs.md)
  from envs_mjx.tasks.halfcheetah import HALFCHEETAH_FAST_CANDIDATE
  from envs_mjx.tasks.humanoid import HUMANOID_FAST_CANDIDATE
  from envs_mjx.tasks.walker2d import WALKER2D_FAST_CANDIDATE

  for xml, candidate, pairs in (("ant.xml", ANT_FAST_CANDIDATE, 5), ("humanoid.xml", HUMANOID_FAST_CANDIDATE, 2),
                                ("walker2d_v5.xml", WALKER2D_FAST_CANDIDATE, 4),
                                ("half_cheetah.xml", HALFCHEETAH_FAST_CANDIDATE, 6)):
    model = mujoco.MjModel.from_xml_path(envs_mjx.base.gymnasium_asset(xml))
    assert len(colliding_pairs(candidate.apply(model))) == pairs


def test_substeps_halve_the_timestep_and_keep_the_control_step():
  """Ant's second candidate integrates at 0.005 s with 10 substeps: Gym's dt (0.05 s) and so its velocities
  (finite differences over dt), rewards and costs keep their meaning."""
  gym, candidate2 = (envs_mjx.make("ant-speed", wrap=False, physics=p) for p in ("gym", "candidate2"))
  assert candidate2.mj_model.opt.timestep == gym.mj_model.opt.timestep / 2 == 0.005
  assert (gym._n_frames, candidate2._n_frames) == (5, 10)
  assert candidate2.dt == gym.dt and candidate2._dt == gym._dt == pytest.approx(0.05, abs=1e-15)
  assert (candidate2.config.solver_iterations, candidate2.config.ls_iterations) == (3, 8)
  assert len(colliding_pairs(candidate2.mj_model)) == 5
  hopper = envs_mjx.make("hopper-speed", wrap=False, physics="candidate2")  # no second candidate: the first
  assert hopper.config.physics_profile == envs_mjx.make_config("hopper-speed", physics="candidate").physics_profile
  with pytest.raises(ValueError, match="substeps must be a positive int, got 0"):
    PhysicsProfile(substeps=0)
  from envs_mjx.physics import task_profiles

  with pytest.raises(ValueError, match="candidate2_passed without a candidate2"):
    task_profiles(PhysicsProfile(), PhysicsProfile(integrator="euler"), False, candidate2_passed=True)


def test_explicit_solver_caps_win_over_the_profile():
  config = envs_mjx.make_config("hopper-speed", physics="fast", solver_iterations=2, ls_iterations=6)
  assert (config.solver_iterations, config.ls_iterations) == (2, 6)
  assert envs_mjx.make_config("hopper-speed", physics="fast") == envs_mjx.make_config(
      "hopper-speed", physics="fast", solver_iterations=2, ls_iterations=4)  # resolved, so configs compare


def test_unknown_profile_and_bad_profiles_fail_clearly():
  with pytest.raises(ValueError, match=r"physics must be one of \('gym', 'fast', 'candidate', 'candidate2'\), got 'fastest'"):
    envs_mjx.make_config("hopper-speed", physics="fastest")
  with pytest.raises(ValueError, match="integrator must be None or one of"):
    PhysicsProfile(integrator="pgs")
  model = mujoco.MjModel.from_xml_path(envs_mjx.base.gymnasium_asset("hopper.xml"))
  with pytest.raises(ValueError, match=r"floor_geoms \['shoe'\] are not robot geoms.*foot_geom"):
    keep_only_floor_contacts(model, ("foot_geom", "shoe"))
  assert PHYSICS == ("gym", "fast", "candidate", "candidate2")


def test_train_config_records_physics_and_refuses_it_for_probe_envs():
  from focops_jax.config import TrainConfig, paper_config

  assert paper_config("hopper-speed").physics == "gym"
  assert paper_config("hopper-speed", physics="fast").physics == "fast"
  with pytest.raises(ValueError, match="TrainConfig.physics must be one of"):
    TrainConfig(env="hopper-speed", physics="exact")
  with pytest.raises(ValueError, match="must be 'gym' for 'probe-speed'"):
    TrainConfig(env="probe-speed", physics="fast")
  from focops_jax import envs

  with pytest.raises(ValueError, match="physics must be 'gym' for 'probe-speed'"):
    envs.make_env("probe-speed", physics="fast")  # the env lookup itself refuses it too (benchmarks call it)
  assert envs.make_env("probe-speed", physics="gym").episode_length == 100


def test_resume_refuses_another_physics_and_accepts_checkpoints_older_than_the_field():
  from focops_jax import checkpoint
  from focops_jax.cli import train_identity
  from focops_jax.config import paper_config

  def meta_of(config, drop=()):
    identity = checkpoint.jsonable(train_identity(config))
    for name in drop:
      identity["config"].pop(name, None)
    return {"format_version": checkpoint.FORMAT_VERSION, "kind": "train", "identity": identity}

  gym, fast = paper_config("hopper-speed"), paper_config("hopper-speed", physics="fast")
  checkpoint.check_compatible(meta_of(fast), train_identity(fast), "RUN")
  with pytest.raises(checkpoint.CheckpointMismatch, match=r"config.physics: the checkpoint has 'fast'"):
    checkpoint.check_compatible(meta_of(fast), train_identity(gym), "RUN")
  # A checkpoint written before the field existed ran Gymnasium's model: resumable as gym, not as fast.
  checkpoint.check_compatible(meta_of(gym, drop=("physics",)), train_identity(gym), "RUN")
  with pytest.raises(checkpoint.CheckpointMismatch, match=r"config.physics: not in the checkpoint"):
    checkpoint.check_compatible(meta_of(gym, drop=("physics",)), train_identity(fast), "RUN")


def test_a_run_records_the_model_fast_names_and_refuses_a_checkpoint_of_another():
  """`fast` follows the gate (ant-speed's changed from gym's settings to candidate2): a checkpoint whose
  recorded model differs is refused; one written before the record existed is not; gym records nothing."""
  from focops_jax import checkpoint
  from focops_jax.cli import train_identity
  from focops_jax.config import paper_config

  fast = paper_config("ant-speed", physics="fast")
  identity = train_identity(fast)
  assert identity["physics_model"]["substeps"] == 2 and identity["physics_model"]["solver_iterations"] == 3
  assert "physics_model" not in train_identity(paper_config("ant-speed"))
  meta = {"format_version": checkpoint.FORMAT_VERSION, "kind": "train", "identity": checkpoint.jsonable(identity)}
  checkpoint.check_compatible(meta, identity, "RUN")
  older = dict(meta, identity={k: v for k, v in meta["identity"].items() if k != "physics_model"})
  checkpoint.check_compatible(older, identity, "RUN")  # written before runs recorded the model
  other = dict(meta, identity=dict(meta["identity"], physics_model=dict(identity["physics_model"], substeps=1)))
  with pytest.raises(checkpoint.CheckpointMismatch, match="physics_model"):
    checkpoint.check_compatible(other, identity, "RUN")
  assert checkpoint.same_identity(older["identity"], checkpoint.jsonable(identity))  # a study's "finished" check
  assert not checkpoint.same_identity(other["identity"], checkpoint.jsonable(identity))


def test_gymnasium_backend_plays_fast_policies_in_the_gym_profiles_model():
  """`focops eval --backend gymnasium` of a fast-trained run copies the gym profile's caps and contacts into
  Gymnasium's model (and keeps Gymnasium's RK4), never the fast profile's."""
  pytest.importorskip("gymnasium")
  from focops_jax import gym_backend

  fast = envs_mjx.make("hopper-speed", wrap=False, physics="fast")
  gym_env = gym_backend.make_gym_env("hopper-speed", fast, "matched")
  theirs = gym_env.model
  assert theirs.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
  assert (theirs.opt.iterations, theirs.opt.ls_iterations) == (4, 8)
  assert len(colliding_pairs(theirs)) == 7
  gym_env.close()


def _step_a_few(task: str, physics: str, steps: int = 3, batch: int = 2):
  env = envs_mjx.make(task, physics=physics)
  keys = jax.random.split(jax.random.key(0), batch)

  @jax.jit
  def run(keys):
    state = jax.vmap(env.reset)(keys)

    def body(state, key):
      action = jax.random.uniform(key, (batch, env.action_size), minval=-1.0, maxval=1.0)
      state = jax.vmap(env.step)(state, action)
      return state, (state.obs, state.reward, state.info["cost"])
    return jax.lax.scan(body, state, jax.random.split(jax.random.key(1), steps))

  return env, run(keys)


@pytest.mark.parametrize("task", [pytest.param(t, marks=() if t in STEPPED_BY_DEFAULT else pytest.mark.slow)
                                  for t in TASKS])
def test_fast_models_step_under_jit_and_vmap(task):
  env, (state, (obs, reward, cost)) = _step_a_few(task, "fast")
  assert obs.shape == (3, 2, env.observation_size) and reward.shape == cost.shape == (3, 2)
  for leaf in (obs, reward, cost, state.pipeline_state.qpos):
    assert bool(jnp.all(jnp.isfinite(leaf)))
  assert bool(jnp.all(cost >= 0))
