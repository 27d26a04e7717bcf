"""From one rollout to the flat batch every update rule consumes: normalised obs, the behaviour policy's
statistics, GAE advantages and value targets for reward and cost."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from focops_jax import distributions, gae, normalization
from focops_jax.networks import Networks
from focops_jax.rollout import Transition
from focops_jax.state import AgentState


class Batch(struct.PyTreeNode):
  """Leaves [batch_size, ...], rows in (time, env) order; shuffled later by the epoch loop."""

  obs: jax.Array                 # normalised with the statistics the policy acted under
  actions: jax.Array
  old_means: jax.Array           # pi_theta_k, fixed for the whole update
  old_log_stds: jax.Array
  old_log_probs: jax.Array
  advantages: jax.Array          # standardised over the batch
  cost_advantages: jax.Array     # standardised over the batch
  value_targets: jax.Array       # unstandardised advantage + V(s)
  cost_value_targets: jax.Array


def make_batch(networks: Networks, agent: AgentState, transitions: Transition,
               obs_stats: normalization.RunningStats, *, obs_clip: float, obs_std_floor: float,
               gamma: jax.Array, gae_lambda: jax.Array, cost_gamma: float, cost_gae_lambda: jax.Array,
               bootstrap_on_truncation: bool) -> Batch:
  num_steps, num_envs = transitions.reward.shape
  normalize = lambda x: normalization.normalize(obs_stats, x, obs_clip, obs_std_floor)
  obs = normalize(transitions.obs)
  final_obs = normalize(transitions.final_obs)
  chex.assert_equal_shape([obs, final_obs])

  if bootstrap_on_truncation:
    terminations = transitions.done * (1.0 - transitions.truncation)
  else:  # the original: a time-out is terminal
    terminations = transitions.done

  def advantages_and_targets(params, rewards, discount, lambda_):
    values = networks.value_apply(params, obs)
    next_values = networks.value_apply(params, final_obs)
    advantages = gae.generalized_advantages(rewards, values, next_values, terminations, transitions.done,
                                            discount, lambda_)
    return advantages, advantages + values  # targets from the raw advantages, before standardising

  advantages, value_targets = advantages_and_targets(agent.value_params, transitions.reward, gamma, gae_lambda)
  cost_advantages, cost_value_targets = advantages_and_targets(
      agent.cost_value_params, transitions.cost, jnp.float32(cost_gamma), cost_gae_lambda)

  old_means, old_log_stds = networks.policy_apply(agent.policy_params, obs)
  old_log_probs = distributions.log_prob(old_means, old_log_stds, transitions.action)

  flat = lambda x: jnp.reshape(x, (num_steps * num_envs,) + x.shape[2:])
  batch = Batch(
      obs=flat(obs), actions=flat(transitions.action), old_means=flat(old_means),
      old_log_stds=flat(old_log_stds), old_log_probs=flat(old_log_probs),
      advantages=gae.standardize(flat(advantages)), cost_advantages=gae.standardize(flat(cost_advantages)),
      value_targets=flat(value_targets), cost_value_targets=flat(cost_value_targets))
  batch_size = num_steps * num_envs
  chex.assert_shape([batch.old_log_probs, batch.advantages, batch.cost_advantages, batch.value_targets,
                     batch.cost_value_targets], (batch_size,))
  chex.assert_shape([batch.actions, batch.old_means, batch.old_log_stds], (batch_size, networks.action_size))
  chex.assert_shape(batch.obs, (batch_size, networks.obs_size))
  return jax.tree.map(jax.lax.stop_gradient, batch)
