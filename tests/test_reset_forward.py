"""The speed-only options of SafeMjxEnv change nothing: resets skip mjx.forward's contacts and constraint
solve (`pipeline_init`), and the Newton solve may run as a fixed-length scan (`newton_loop = "scan"`).

Each task runs the same wrapped rollout twice, once each way, with a 4-step time limit so that most steps
of the rollout auto-reset some env. Every observation, reward, cost, done flag and metric must be
bit-identical, and so must every field of the reset state that the light reset computes and that a reader
of the state might use.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx

BATCH, STEPS, EPISODE_LENGTH = 3, 10, 4
RESET_FIELDS = ("qpos", "qvel", "xpos", "xquat", "xipos", "ximat", "subtree_com", "cinert", "cvel",
                "qfrc_actuator", "qacc_warmstart", "act", "ctrl", "time")


@functools.lru_cache(maxsize=None)  # the light-reset, while-loop rollout serves both tests
def _rollout(name: str, full_forward: bool, newton_loop: str = "while", physics: str = "gym"):
  env = envs_mjx.make(name, episode_length=EPISODE_LENGTH, physics=physics)
  env.unwrapped.full_forward_on_reset = full_forward  # instance attributes: this env only
  env.unwrapped.newton_loop = newton_loop
  keys = jax.random.split(jax.random.key(0), BATCH)
  actions = jax.random.uniform(jax.random.key(1), (STEPS, BATCH, env.action_size), minval=-1.0, maxval=1.0)

  @jax.jit
  def run(keys, actions):
    state = jax.vmap(env.reset)(keys)
    reset_fields = {f: getattr(state.pipeline_state, f) for f in RESET_FIELDS}

    def body(state, action):
      state = jax.vmap(env.step)(state, action)
      out = dict(obs=state.obs, reward=state.reward, done=state.done, cost=state.info["cost"],
                 final_obs=state.info["final_obs"], qpos=state.pipeline_state.qpos, **state.metrics)
      return state, out

    _, trajectory = jax.lax.scan(body, state, actions)
    return reset_fields, dict(trajectory, first_obs=state.obs)

  return jax.device_get(run(keys, actions))


@pytest.mark.parametrize("name, physics", [
    # hopper's Euler model (`fast`, its floor contacts kept) compiles in a fraction of its RK4 one, and the reset
    # skips the same collision and solve; the gym models compile 1-3 min each on 2 cores: -m slow
    ("hopper-speed", "fast"),
    *[pytest.param(n, "gym", marks=pytest.mark.slow) for n in
      ("hopper-speed", "ant-speed", "walker2d-speed", "halfcheetah-speed", "swimmer-speed", "ant-circle",
       "humanoid-speed", "humanoid-circle")],
])
def test_light_reset_is_bit_identical_to_a_full_forward(name, physics):
  light_reset, light = _rollout(name, full_forward=False, physics=physics)
  full_reset, full = _rollout(name, full_forward=True, physics=physics)
  assert light["done"].sum() >= BATCH * (STEPS // EPISODE_LENGTH)  # resets happened mid-rollout
  for key in full:
    np.testing.assert_array_equal(light[key], full[key], err_msg=f"{name}: {key}")
  for field in RESET_FIELDS:
    np.testing.assert_array_equal(light_reset[field], full_reset[field], err_msg=f"{name}: reset {field}")


def test_light_reset_leaves_contact_fields_as_make_data_does():
  env = envs_mjx.make("hopper-speed").unwrapped
  state = jax.jit(env.reset)(jax.random.key(0))
  data = state.pipeline_state
  assert np.all(np.asarray(data.qfrc_constraint) == 0.0)  # no solve ran
  assert np.all(np.isfinite(np.asarray(state.obs)))


# newton_loop = "scan" is an opt-in speed option (off by default): its third compile (~50 s of CPU) runs under
# -m slow; the default suite keeps the jaxpr check below that the option is wired in and validated.
@pytest.mark.slow
@pytest.mark.parametrize("name", ["hopper-speed", "ant-speed"])
def test_newton_loop_as_a_scan_is_bit_identical_to_the_while_loop(name):
  _, as_while = _rollout(name, full_forward=False)  # the light-reset test's call: the same cached rollout
  _, as_scan = _rollout(name, full_forward=False, newton_loop="scan")
  for key in as_while:
    np.testing.assert_array_equal(as_scan[key], as_while[key], err_msg=f"{name}: {key}")


def test_newton_loop_as_a_scan_leaves_no_while_loop_and_bad_values_are_named():
  env = envs_mjx.make("hopper-speed")
  state = jax.eval_shape(env.reset, jax.random.key(0))  # traced only: neither compiled nor run
  count = lambda: str(jax.make_jaxpr(env.step)(state, jnp.zeros(env.action_size))).count("while[")
  assert count() > 0
  env.unwrapped.newton_loop = "scan"
  assert count() == 0
  env.unwrapped.newton_loop = "for"
  with pytest.raises(ValueError, match="newton_loop must be one of"):
    jax.eval_shape(env.step, state, jnp.zeros(env.action_size))
