"""Statistics of the episodes that finished inside one batch, and the constraint estimate J_C-hat from them."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from focops_jax.rollout import Transition


class EpisodeSummary(struct.PyTreeNode):
  """Means over the episodes that ended in the batch (termination or time-out); NaN where none ended.
  First episodes shortened by `rollout.reset(..., stagger=True)` are not counted: the original's episodes
  all start with the full time limit."""

  episodes_finished: jax.Array
  episode_return: jax.Array
  episode_cost: jax.Array
  episode_discounted_cost: jax.Array
  episode_length: jax.Array


def summarize(transitions: Transition) -> EpisodeSummary:
  finished = transitions.done * transitions.episode_full
  count = jnp.sum(finished)

  def mean_over_finished(values):
    return jnp.where(count > 0, jnp.sum(finished * values) / jnp.maximum(count, 1.0), jnp.nan)

  return EpisodeSummary(
      episodes_finished=count,
      episode_return=mean_over_finished(transitions.episode_return),
      episode_cost=mean_over_finished(transitions.episode_cost),
      episode_discounted_cost=mean_over_finished(transitions.episode_discounted_cost),
      episode_length=mean_over_finished(transitions.episode_length),
  )


def cost_estimate(summary: EpisodeSummary, threshold_is_discounted: bool) -> jax.Array:
  """J_C-hat of Algorithm 2: the mean (discounted) cost of the batch's finished episodes, as the original
  `avg_cost = mean(cost_ret_hist)` (episodes cut by the batch end are not in it). The discounted cost uses
  the env's `cost_discount`; the undiscounted one where the env's threshold is undiscounted."""
  return summary.episode_discounted_cost if threshold_is_discounted else summary.episode_cost
