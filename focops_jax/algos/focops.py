"""FOCOPS's update rule (Algorithm 2): the nu step, then K epochs of critic steps and the policy step of
Eq. (12), stopping early once the batch-mean KL(pi_theta || pi_theta_k) exceeds delta."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from focops_jax import distributions
from focops_jax.algos import first_order, surrogates
from focops_jax.algos.base import UpdateFn, lagrangian_update
from focops_jax.batch import Batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks, Params
from focops_jax.state import AgentState


def policy_loss(policy_apply, params: Params, batch: Batch, lam: jax.Array, nu: jax.Array,
                eta: jax.Array) -> tuple[jax.Array, dict[str, jax.Array]]:
  """The loss whose gradient is Eq. (12), averaged over the (mini)batch:

      mean_j [ KL(pi_theta || pi_theta_k)[s_j] - (1/lam) ratio_j (A_j - nu A^C_j) ] * 1[KL[s_j] <= eta]

  grad ratio_j = grad pi_theta(a_j|s_j) / pi_theta_k(a_j|s_j), so the gradient is the sample form of (12),
  i.e. of grad D_KL(pi_theta || pi*) (Eq. (11)). The gate is a constant of the gradient (stop_gradient);
  gated-out samples still count in the mean's denominator, as the original's `.mean()`.
  """
  means, log_stds = policy_apply(params, batch.obs)
  kl = distributions.kl(means, log_stds, batch.old_means, batch.old_log_stds)
  ratio = jnp.exp(distributions.log_prob(means, log_stds, batch.actions) - batch.old_log_probs)
  chex.assert_equal_shape([kl, ratio, batch.advantages, batch.cost_advantages])  # no silent [B, B] broadcast
  gate = jax.lax.stop_gradient((kl <= eta).astype(kl.dtype))
  combined_advantages = surrogates.lagrangian_advantages(batch, nu)
  per_sample = (kl - ratio * combined_advantages / lam) * gate
  return jnp.mean(per_sample), {"gate_fraction": jnp.mean(gate)}


def make_update(cfg: TrainConfig, networks: Networks) -> UpdateFn:
  # nu once per iteration, before the epochs, from this batch's J_C-hat (Algorithm 2): `lagrangian_update`.
  def policy_step(agent: AgentState, batch: Batch, nu: jax.Array, hp: HParams, lr_scale: jax.Array,
                  key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    loss = lambda params, minibatch: policy_loss(networks.policy_apply, params, minibatch, hp.lam, nu, hp.eta)
    return first_order.minibatch_epochs(agent, batch, key, cfg=cfg, networks=networks, hp=hp,
                                        lr_scale=lr_scale, policy_loss=loss, kl_limit=hp.delta)

  return lagrangian_update(policy_step)
