"""Diagonal Gaussian policy distribution: log-density, closed-form KL, sampling, entropy.

Means and log-stds broadcast against each other; the action dimension is the last axis and is summed out.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_LOG_2PI = math.log(2.0 * math.pi)


def log_prob(mean: jax.Array, log_std: jax.Array, action: jax.Array) -> jax.Array:
  """log N(action; mean, diag(exp(log_std))^2), summed over the action dimension."""
  z = (action - mean) * jnp.exp(-log_std)
  return jnp.sum(-0.5 * jnp.square(z) - log_std - 0.5 * _LOG_2PI, axis=-1)


def kl(mean_p: jax.Array, log_std_p: jax.Array, mean_q: jax.Array, log_std_q: jax.Array) -> jax.Array:
  """KL(p || q) for diagonal Gaussians p = N(mean_p, std_p), q = N(mean_q, std_q), summed over dimensions.

  FOCOPS uses KL(pi_theta || pi_theta_k) (new policy first), as `gaussian_kl(new, old)` in the original code.
  """
  var_ratio = jnp.exp(2.0 * (log_std_p - log_std_q))
  mean_term = jnp.square(mean_p - mean_q) * jnp.exp(-2.0 * log_std_q)
  return jnp.sum(0.5 * (var_ratio + mean_term - 1.0) - (log_std_p - log_std_q), axis=-1)


def sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
  return mean + jnp.exp(log_std) * jax.random.normal(key, jnp.shape(mean), jnp.result_type(mean))


def entropy(log_std: jax.Array) -> jax.Array:
  return jnp.sum(log_std + 0.5 * (1.0 + _LOG_2PI), axis=-1)
