"""The minibatch loop of the first-order algorithms (FOCOPS, PPO, PPO-Lagrangian): K epochs over shuffled
minibatches, each minibatch one Adam step on V and V_C and one on the policy's loss, the batch-mean KL
after each epoch and an early stop once it exceeds `kl_limit` (inf: never)."""

from __future__ import annotations

from typing import Callable

import jax

from focops_jax import critics, epochs, optim
from focops_jax.algos import surrogates
from focops_jax.batch import Batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks, Params
from focops_jax.state import AgentState

PolicyLoss = Callable[[Params, Batch], tuple[jax.Array, dict[str, jax.Array]]]  # (params, minibatch) -> (loss, aux)


def minibatch_epochs(agent: AgentState, batch: Batch, key: jax.Array, *, cfg: TrainConfig, networks: Networks,
                     hp: HParams, lr_scale: jax.Array, policy_loss: PolicyLoss,
                     kl_limit: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
  """Returns the agent and the metrics `epochs`, `kl`, `policy_lr`, `value_lr` and the minibatch means of
  `policy_loss`, `policy_grad_norm`, `value_loss`, `cost_value_loss` and of `policy_loss`'s aux."""
  half_value_loss = cfg.value_loss == "half_mse"
  policy_lr = hp.policy_lr * lr_scale
  value_lr = hp.value_lr * lr_scale

  def minibatch_step(agent: AgentState, minibatch: Batch):
    agent, critic_metrics = critics.critic_steps(
        agent, networks.value_apply, minibatch.obs, minibatch.value_targets, minibatch.cost_value_targets,
        hp.l2_coef, value_lr, half_value_loss)
    policy_params, policy_opt_state, loss, aux, grad_norm = optim.gradient_step(
        lambda params: policy_loss(params, minibatch), agent.policy_params, agent.policy_opt_state, policy_lr,
        hp.max_grad_norm)
    agent = agent.replace(policy_params=policy_params, policy_opt_state=policy_opt_state)
    return agent, {"policy_loss": loss, "policy_grad_norm": grad_norm, **aux, **critic_metrics}

  def after_epoch(agent: AgentState):
    kl = surrogates.mean_kl(networks.policy_apply, agent.policy_params, batch)
    return kl > kl_limit, {"kl": kl}

  agent, result = epochs.run_epochs(agent, batch, key, num_epochs=cfg.num_epochs,
                                    minibatch_size=cfg.minibatch_size, minibatch_step=minibatch_step,
                                    after_epoch=after_epoch)
  return agent, {"epochs": result.epochs, "policy_lr": policy_lr, "value_lr": value_lr,
                 **result.minibatch_means, **result.after_last_epoch}
