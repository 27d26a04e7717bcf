"""The cost multiplier nu: one projected step per iteration (Algorithm 2; Corollary 2's derivative)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def update_multiplier(nu: jax.Array, cost_estimate: jax.Array, known: jax.Array,
                      cost_threshold: jax.Array, nu_lr: jax.Array, nu_max: jax.Array) -> jax.Array:
  """nu <- proj_[0, nu_max](nu - nu_lr (b - J_C-hat)).

  A gradient step on the dual (8): by Eq. (13) dL/dnu = b~ - E_{pi*}[A_C] with b~ = (1 - gamma)(b - J_C),
  which Algorithm 2 replaces by b - J_C-hat (E[A_C] ~ 0 near pi_k; (1 - gamma) folded into nu_lr). Where
  the batch gave no J_C-hat (`known` False: the finished-episodes estimator on a batch in which no episode
  ended) nu is left unchanged (the original would take mean([]) = nan; its 2048-step batches of <=1000-step
  episodes always finish one, ours of 32 x 64 steps need not).
  """
  stepped = jnp.clip(nu + nu_lr * (cost_estimate - cost_threshold), 0.0, nu_max)
  return jnp.where(known, stepped, nu)
