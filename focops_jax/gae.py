"""Generalised advantage estimation with separate termination and time-out handling, and standardisation."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

ADVANTAGE_EPS = 1e-6  # original: (adv - mean) / (std + 1e-6)


def generalized_advantages(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminations: jax.Array,
    dones: jax.Array,
    gamma: jax.Array,
    lambda_: jax.Array,
) -> jax.Array:
  """GAE(gamma, lambda) advantages, all arrays [T, N] (time first).

  next_values[t] = V(s'_t), the value of the observation the step reached *before* any auto-reset; it
  is dropped where terminations[t] (V(terminal) = 0) and kept on a time-out, and at the end of the unroll.
  dones[t] (termination or time-out) cuts the recursion: the next row belongs to a new episode.
  """
  chex.assert_equal_shape([rewards, values, next_values, terminations, dones])
  deltas = rewards + gamma * (1.0 - terminations) * next_values - values

  def backward(next_advantage, step):
    delta, done = step
    advantage = delta + gamma * lambda_ * (1.0 - done) * next_advantage
    return advantage, advantage

  _, advantages = jax.lax.scan(backward, jnp.zeros_like(rewards[0]), (deltas, dones), reverse=True)
  return advantages


def standardize(x: jax.Array) -> jax.Array:
  """Batch mean 0, std 1 (population std, + eps), over every element."""
  return (x - jnp.mean(x)) / (jnp.std(x) + ADVANTAGE_EPS)
