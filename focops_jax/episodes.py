"""Statistics of the episodes that finished inside one batch, and the constraint estimate J_C-hat from them."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from focops_jax.config import cost_statistic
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


def discounted_length(length: jax.Array, gamma: float) -> jax.Array:
  """sum_{t<L} gamma^t: an episode's length in the unit of its discounted cost (L itself where gamma = 1)."""
  return length if gamma == 1.0 else (1.0 - jnp.float32(gamma) ** length) / (1.0 - jnp.float32(gamma))


def discounted_steps_estimate(transitions: Transition, gamma: float,
                              carried_length: jax.Array) -> tuple[jax.Array, jax.Array]:
  """J_C-hat from every step of the batch (`TrainConfig.jc_estimator = "discounted_steps"`, docs/focops.md),
  and the discounted length to carry to the next batch:

      J_C-hat = D-bar * sum_j g^t_j c_j / sum_j g^t_j,    g = gamma (gamma_C, or 1 for an undiscounted bound)

  with t_j the step's time in its episode and D-bar the mean discounted length `discounted_length` of the
  full-length episodes that ended in the batch, or `carried_length` where none did. For episodes of a
  stationary policy whose steps the batch samples spread over their episode times (staggered envs), a step
  at time t is in the batch with probability proportional to S(t), the chance an episode lasts beyond t, so
  the ratio estimates sum_t g^t S(t) c(t) / sum_t g^t S(t) = J_C / E[D], and D-bar estimates E[D]. Every
  cost in it follows the current policy's action (only the states carry the past), so its lag does not grow
  with the number of envs or the episode length."""
  g = jnp.float32(gamma)
  weights = g ** transitions.episode_time
  weighted_cost = jnp.sum(weights * transitions.cost) / jnp.sum(weights)
  finished = transitions.done * transitions.episode_full
  count = jnp.sum(finished)
  lengths = discounted_length(transitions.episode_length, gamma)
  mean_length = jnp.where(count > 0, jnp.sum(finished * lengths) / jnp.maximum(count, 1.0), carried_length)
  return mean_length * weighted_cost, mean_length


def cost_estimate(summary: EpisodeSummary, threshold_is_discounted: bool) -> jax.Array:
  """J_C-hat of Algorithm 2: the mean (discounted) cost of the batch's finished episodes, as the original
  `avg_cost = mean(cost_ret_hist)` (episodes cut by the batch end are not in it). The discounted cost uses
  the env's `cost_discount`; the undiscounted one where the env's threshold is undiscounted."""
  return getattr(summary, cost_statistic(threshold_is_discounted, "episode_"))
