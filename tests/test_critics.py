"""The critics' minibatch step: V and V_C stacked and vmapped (critics.STACK_CRITICS) is the same step as
the two made one after the other (the A/B of benchmarks/steps_per_sec.py --critics)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import critics
from focops_jax.config import TrainConfig
from focops_jax.train import make_train


@pytest.fixture(scope="module")
def agent_and_batch():
  trainer = make_train(TrainConfig(env="probe-speed", num_envs=2, unroll_length=16, minibatch_size=16,
                                   total_samples=32))
  agent = trainer.init(None, trainer.hparams()).agent
  obs = jax.random.normal(jax.random.key(1), (16, trainer.networks.obs_size))
  targets = jax.random.normal(jax.random.key(2), (2, 16))
  return trainer.networks, agent, obs, targets


@pytest.mark.parametrize("half", [False, True])
def test_stacked_critic_steps_equal_the_sequential_ones(agent_and_batch, monkeypatch, half):
  networks, agent, obs, targets = agent_and_batch
  results = {}
  for stacked in (False, True):
    monkeypatch.setattr(critics, "STACK_CRITICS", stacked)
    step = jax.jit(lambda a: critics.critic_iterations(a, networks.value_apply, obs, targets[0], targets[1],
                                                       jnp.float32(1e-3), jnp.float32(3e-4), half, num_steps=3))
    results[stacked] = step(agent)
  (sequential, seq_metrics), (stacked, stacked_metrics) = results[False], results[True]
  for name in ("value_params", "cost_value_params", "value_opt_state", "cost_value_opt_state"):
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7),
                 getattr(sequential, name), getattr(stacked, name))
  for name in ("value_loss", "cost_value_loss"):
    np.testing.assert_allclose(stacked_metrics[name], seq_metrics[name], rtol=1e-5)
  # The steps moved both critics, each toward its own targets.
  assert not np.allclose(jax.tree.leaves(sequential.value_params)[0], jax.tree.leaves(agent.value_params)[0])
  assert not np.allclose(jax.tree.leaves(stacked.value_params)[-1], jax.tree.leaves(stacked.cost_value_params)[-1])
