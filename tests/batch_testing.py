"""Shared helper of the loss tests: a `Batch` of sampled actions from a given old policy, with random
reward and cost advantages and zero value targets (the policy losses under test never read the targets)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from focops_jax import distributions
from focops_jax.batch import Batch


def sampled_batch(key: jax.Array, obs: jax.Array, old_means: jax.Array, old_log_stds: jax.Array) -> Batch:
  """Actions drawn from N(old_means, exp(old_log_stds)) at `obs`, their log-probabilities, and standard
  normal `advantages` and `cost_advantages`."""
  batch_size = obs.shape[0]
  action_key, advantage_key = jax.random.split(key)
  actions = distributions.sample(action_key, old_means, old_log_stds)
  advantages, cost_advantages = jax.random.normal(advantage_key, (2, batch_size), obs.dtype)
  return Batch(obs=obs, actions=actions, old_means=old_means, old_log_stds=old_log_stds,
               old_log_probs=distributions.log_prob(old_means, old_log_stds, actions), advantages=advantages,
               cost_advantages=cost_advantages, value_targets=jnp.zeros(batch_size, obs.dtype),
               cost_value_targets=jnp.zeros(batch_size, obs.dtype))
