"""TRPO-Lagrangian's update rule (supplement D.2, Eqs. (29)-(33)): the nu step, one TRPO step on the
Lagrangian surrogate, then the critics' full-batch iterations.

    nu     <- clip(nu + nu_lr (J_C-hat - b), 0, nu_max)          (as PPO-L and FOCOPS; Table 3: nu_max 2)
    g~      = grad mean_j ratio_j (A_j - nu A^C_j)                (Eq. (31); A, A_C standardised)
    x       = CG(H + damping I, g~)                               (Eqs. (32)-(33); 10 iterations, 0.01)
    step    = sqrt(2 delta / x^T H x) x                           (1/2 step^T H step = delta = 0.01)
    backtrack step * 0.8^j, j < 10, accepting the first with KL <= delta and a surrogate no lower than
    before (safety-starter-agents' and spinning-up's test); none: the policy is kept.

Eq. (31) writes + nu (J_C - b); the sign that keeps the cost low is -nu, as in (28). The paper says
"maximisation step, then minimisation step"; nu is stepped first here, as in FOCOPS's Algorithm 2, so all
three Lagrangian rules share the order (the step uses this batch's J_C-hat either way).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from focops_jax import second_order
from focops_jax.algos import surrogates, trust_region
from focops_jax.algos.base import UpdateFn, lagrangian_update
from focops_jax.batch import Batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks
from focops_jax.state import AgentState


def make_update(cfg: TrainConfig, networks: Networks) -> UpdateFn:
  def policy_step(agent: AgentState, batch: Batch, nu: jax.Array, hp: HParams, lr_scale: jax.Array,
                  key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    del key  # no minibatches
    policy = trust_region.flat_policy(networks, agent, batch)
    surrogate = policy.surrogate(surrogates.lagrangian_advantages(batch, nu))  # Eq. (31)
    surrogate_before, gradient = jax.value_and_grad(surrogate)(policy.params)
    hvp = policy.fisher_vector_product(hp.cg_damping)
    direction = second_order.conjugate_gradient(hvp, gradient, cfg.cg_iterations)
    full_step = second_order.trust_region_scale(direction, hvp(direction), hp.delta) * direction  # (32)-(33)

    def accept(step: jax.Array) -> jax.Array:
      candidate = policy.params + step
      return (policy.mean_kl(candidate) <= hp.delta) & (surrogate(candidate) >= surrogate_before)

    agent, step, search_metrics = trust_region.line_search_step(agent, policy, full_step, accept, hp, cfg)
    agent, critic_metrics = trust_region.train_critics(agent, networks, batch, hp, lr_scale, cfg)
    metrics = {"epochs": jnp.ones((), jnp.int32), "policy_loss": -surrogate(policy.params + step),
               "policy_grad_norm": jnp.linalg.norm(gradient), **search_metrics, **critic_metrics}
    return agent, metrics

  return lagrangian_update(policy_step)
