"""The bare tasks under brax's own training wrappers (what brax PPO wraps them in, benchmarks/steps_per_sec.py):
traced only (jax.eval_shape), so no compile. brax's EvalWrapper adds "reward" to `state.metrics` and its scan
needs `step` to keep that key."""

import jax
import jax.numpy as jnp
import pytest
from brax.envs.wrappers import training

import envs_mjx


@pytest.mark.parametrize("task_name", ["hopper-speed", "swimmer-speed", "ant-speed", "ant-circle", "humanoid-speed"])
def test_step_keeps_the_metrics_a_brax_wrapper_added(task_name):
  env = training.EvalWrapper(training.wrap(envs_mjx.make(task_name, wrap=False), episode_length=1000))
  keys = jax.random.split(jax.random.PRNGKey(0), 2)  # raw keys, as brax PPO passes them

  def reset_and_step(keys):
    state = env.reset(keys)
    return state, env.step(state, jnp.zeros((2, env.action_size)))

  state, nxt = jax.eval_shape(reset_and_step, keys)
  assert "reward" in state.metrics
  assert jax.tree.structure(nxt.metrics) == jax.tree.structure(state.metrics)
