"""Running mean / std of observations (Welford's statistics, merged batch-wise with Chan et al.'s formula).

As the original `RunningStats`: sample variance (count - 1), std floored at `std_floor` (1e-2), normalised
obs clipped to +-clip (5). Unlike it, the statistics are updated once per rollout from all of its
observations (the original pushes one observation at a time while collecting), so that one iteration's
rollout, advantages and update all see the same normalisation. Until the first update (count <= 1) the
normaliser is the identity.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct


class RunningStats(struct.PyTreeNode):
  count: jax.Array   # float32: exact for counts that are multiples of the batch size up to ~1e10
  mean: jax.Array
  sum_sq: jax.Array  # sum of squared deviations from the mean (Welford's M2)


def init(obs_size: int) -> RunningStats:
  zeros = jnp.zeros((obs_size,), jnp.float32)
  return RunningStats(count=jnp.zeros((), jnp.float32), mean=zeros, sum_sq=zeros)


def update(stats: RunningStats, obs: jax.Array) -> RunningStats:
  """Adds a batch of observations, any leading shape, last axis = obs_size."""
  chex.assert_axis_dimension(obs, -1, stats.mean.shape[0])
  flat = jnp.reshape(obs, (-1, obs.shape[-1])).astype(jnp.float32)
  batch_count = jnp.asarray(flat.shape[0], jnp.float32)
  batch_mean = jnp.mean(flat, axis=0)
  batch_sum_sq = jnp.sum(jnp.square(flat - batch_mean), axis=0)
  count = stats.count + batch_count
  delta = batch_mean - stats.mean
  new_mean = stats.mean + delta * (batch_count / count)
  sum_sq = stats.sum_sq + batch_sum_sq + jnp.square(delta) * (stats.count * batch_count / count)
  return RunningStats(count=count, mean=new_mean, sum_sq=sum_sq)


def mean(stats: RunningStats) -> jax.Array:
  return jnp.where(stats.count > 1.0, stats.mean, 0.0)


def std(stats: RunningStats, std_floor: float) -> jax.Array:
  sample_var = stats.sum_sq / jnp.maximum(stats.count - 1.0, 1.0)
  return jnp.where(stats.count > 1.0, jnp.maximum(jnp.sqrt(sample_var), std_floor), 1.0)


def normalize(stats: RunningStats, obs: jax.Array, clip: float, std_floor: float) -> jax.Array:
  return jnp.clip((obs - mean(stats)) / std(stats, std_floor), -clip, clip)
