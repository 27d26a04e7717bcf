"""What TRPO-Lagrangian and CPO share: the policy as a flat vector with its batch-mean KL and Fisher-vector
product, the backtracking line search applied to the policy, and the critics' full-batch iterations.

Neither uses the policy's Adam state or learning rate; both train the critics `cfg.critic_iterations`
full-batch Adam steps per update (Table 3: 80) at the annealed value lr, after the policy step (the batch's
advantages were computed before either moves).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from focops_jax import critics, second_order
from focops_jax.algos import surrogates
from focops_jax.batch import Batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks
from focops_jax.state import AgentState


@dataclasses.dataclass(frozen=True)
class FlatPolicy:
  """pi_theta_k's parameters as one vector, and functions of a candidate vector on this iteration's batch."""

  params: jax.Array
  unravel: Callable[[jax.Array], object]
  policy_apply: Callable
  batch: Batch

  def ratio(self, flat: jax.Array) -> jax.Array:
    return surrogates.likelihood_ratio(self.policy_apply, self.unravel(flat), self.batch)

  def mean_kl(self, flat: jax.Array) -> jax.Array:
    return surrogates.mean_kl(self.policy_apply, self.unravel(flat), self.batch)

  def surrogate(self, advantages: jax.Array) -> Callable[[jax.Array], jax.Array]:
    """theta -> mean_j ratio_j A_j, the importance-sampled objective whose gradient at theta_k is g."""
    return lambda flat: jnp.mean(self.ratio(flat) * advantages)

  def fisher_vector_product(self, damping: jax.Array) -> second_order.MatVec:
    return second_order.fisher_vector_product(self.mean_kl, self.params, damping)


def flat_policy(networks: Networks, agent: AgentState, batch: Batch) -> FlatPolicy:
  flat, unravel = second_order.ravel(agent.policy_params)
  return FlatPolicy(params=flat, unravel=unravel, policy_apply=networks.policy_apply, batch=batch)


def line_search_step(agent: AgentState, policy: FlatPolicy, full_step: jax.Array,
                     accept: Callable[[jax.Array], jax.Array], hp: HParams,
                     cfg: TrainConfig) -> tuple[AgentState, jax.Array, dict[str, jax.Array]]:
  """Backtracks from `full_step` (Table 3: ratio 0.8, 10 tries) until `accept(step)`; none: the old policy.
  Returns the agent, the step taken, and the metrics `kl` (after the step), `line_search_tries`,
  `step_accepted`."""
  result = second_order.backtracking_line_search(accept, full_step, hp.backtrack_coeff, cfg.backtrack_iterations)
  new_params = policy.params + result.step
  metrics = {"kl": policy.mean_kl(new_params), "line_search_tries": result.tries,
             "step_accepted": result.accepted.astype(jnp.float32)}
  return agent.replace(policy_params=policy.unravel(new_params)), result.step, metrics


def train_critics(agent: AgentState, networks: Networks, batch: Batch, hp: HParams, lr_scale: jax.Array,
                  cfg: TrainConfig) -> tuple[AgentState, dict[str, jax.Array]]:
  value_lr = hp.value_lr * lr_scale
  agent, metrics = critics.critic_iterations(
      agent, networks.value_apply, batch.obs, batch.value_targets, batch.cost_value_targets, hp.l2_coef, value_lr,
      cfg.value_loss == "half_mse", cfg.critic_iterations)
  return agent, {"value_lr": value_lr, **metrics}
