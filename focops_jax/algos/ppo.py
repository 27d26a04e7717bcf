"""PPO's update rule (Schulman et al. 2017; supplement D.1, Eq. (27)): K epochs of minibatch Adam steps on
the clipped surrogate, no KL early stop (Table 3: delta N/A for PPO), critics one step per minibatch.
PPO ignores the cost: nu stays at its initial value (0) and is not stepped; cost metrics are still
reported by the trainer. `clipped_update` is the rule PPO-Lagrangian shares, with nu > 0."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from focops_jax.algos import first_order, surrogates
from focops_jax.algos.base import ConstraintEstimate, UpdateFn
from focops_jax.batch import Batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks, Params
from focops_jax.state import AgentState


def clipped_surrogate(ratio: jax.Array, advantages: jax.Array, clip_ratio: jax.Array) -> jax.Array:
  """Per sample min(ratio A, clip(ratio, 1 - eps, 1 + eps) A), Eq. (27)."""
  chex.assert_equal_shape([ratio, advantages])
  return jnp.minimum(ratio * advantages, jnp.clip(ratio, 1.0 - clip_ratio, 1.0 + clip_ratio) * advantages)


def clipped_policy_loss(policy_apply, params: Params, batch: Batch, nu: jax.Array,
                        clip_ratio: jax.Array) -> tuple[jax.Array, dict[str, jax.Array]]:
  """-mean of Eq. (27) on the Lagrangian advantage A - nu A_C (Eq. (28) for nu > 0, PPO's (27) for nu = 0).

  aux `gate_fraction`: the fraction of samples whose term still has a gradient, i.e. is not clipped
  (ratio A <= clip(ratio) A: inside [1 - eps, 1 + eps], or on the side clipping leaves alone).
  """
  ratio = surrogates.likelihood_ratio(policy_apply, params, batch)
  advantages = surrogates.lagrangian_advantages(batch, nu)
  objective = clipped_surrogate(ratio, advantages, clip_ratio)
  unclipped = ratio * advantages <= jnp.clip(ratio, 1.0 - clip_ratio, 1.0 + clip_ratio) * advantages
  return -jnp.mean(objective), {"gate_fraction": jnp.mean(jax.lax.stop_gradient(unclipped).astype(ratio.dtype))}


def clipped_update(agent: AgentState, batch: Batch, key: jax.Array, nu: jax.Array, *, cfg: TrainConfig,
                   networks: Networks, hp: HParams, lr_scale: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
  """K epochs of the clipped objective on A - nu A_C, never stopping early (kl_limit = inf)."""
  loss = lambda params, minibatch: clipped_policy_loss(networks.policy_apply, params, minibatch, nu, hp.clip_ratio)
  return first_order.minibatch_epochs(agent, batch, key, cfg=cfg, networks=networks, hp=hp, lr_scale=lr_scale,
                                      policy_loss=loss, kl_limit=jnp.inf)


def make_update(cfg: TrainConfig, networks: Networks) -> UpdateFn:
  def update(agent: AgentState, batch: Batch, constraint: ConstraintEstimate, hp: HParams,
             lr_scale: jax.Array, key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    del constraint  # PPO does not look at the cost
    no_cost_weight = jnp.zeros((), jnp.float32)
    agent, metrics = clipped_update(agent, batch, key, no_cost_weight, cfg=cfg, networks=networks, hp=hp,
                                    lr_scale=lr_scale)
    return agent, {"nu": agent.nu, **metrics}

  return update
