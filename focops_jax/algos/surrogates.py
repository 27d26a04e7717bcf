"""Per-sample policy terms the update rules build their objectives from, all against pi_theta_k's
statistics stored in the batch."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from focops_jax import distributions
from focops_jax.batch import Batch
from focops_jax.networks import Params


def likelihood_ratio(policy_apply, params: Params, batch: Batch) -> jax.Array:
  """pi_theta(a_j | s_j) / pi_theta_k(a_j | s_j), [B]."""
  means, log_stds = policy_apply(params, batch.obs)
  return jnp.exp(distributions.log_prob(means, log_stds, batch.actions) - batch.old_log_probs)


def mean_kl(policy_apply, params: Params, batch: Batch) -> jax.Array:
  """Batch mean of KL(pi_theta || pi_theta_k)[s_j] (new policy first, as FOCOPS and Eq. (30))."""
  means, log_stds = policy_apply(params, batch.obs)
  return jnp.mean(distributions.kl(means, log_stds, batch.old_means, batch.old_log_stds))


def lagrangian_advantages(batch: Batch, nu: jax.Array) -> jax.Array:
  """A - nu A_C, the advantage of the Lagrangian objectives (FOCOPS (12), PPO-L (28), TRPO-L (31))."""
  return batch.advantages - nu * batch.cost_advantages
