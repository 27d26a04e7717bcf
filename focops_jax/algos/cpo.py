"""CPO's update rule (Achiam et al. 2017): one step solving the trust-region problem with the linearised
cost constraint in closed form through its dual, a line search on KL and the cost surrogate, then the
critics' full-batch iterations (Table 3: delta 0.01, CG 10 x damping 0.01, backtracking 0.8 x 10, 80).

    max_x  g^T x   s.t.  c + b^T x <= 0,   1/2 x^T H x <= delta          (x = theta - theta_k)

g: gradient of mean_j ratio_j A_j (A standardised; its scale does not move the solution).
b: gradient of J_C in the env's unit, cost_horizon * grad mean_j ratio_j (A^C_j - mean A^C) with the raw
   cost advantages (centred, not rescaled, as safety-starter-agents; they are recovered as
   cost_value_targets - V_C(s), V_C being the critic the batch was built with: the critics train after).
   cost_horizon (HParams) converts the per-sample mean into an episode's (discounted) sum, the job of
   jachiam/cpo's "safety_gradient_rescale" and safety-starter's EpLen rescale.
c: J_C - b_threshold, J_C from `ConstraintEstimate`, the env's unit.

A batch that finished no episode has no J_C-hat (our 32 x 64 batches of 1000-step episodes mostly do not).
CPO then uses its own model: the last J_C-hat plus the cost surrogate's predicted change of every accepted
step since, carried in `AgentState.carried_cost_estimate`. Before any episode has finished there is no
estimate at all: CPO takes the plain trust-region step (case 4, metric cost_margin 0). Not c = 0: on the
bound the line search's cost test has no slack, and the step along the plane fails it at every fraction.

Line search (safety-starter-agents' acceptance): KL <= delta, cost surrogate change <= max(-c, 0), and in
cases 2-4 a reward surrogate no lower than before; in the recovery cases 0 and 1 reward is not checked.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from focops_jax import second_order
from focops_jax.algos import trust_region
from focops_jax.algos.base import ConstraintEstimate, UpdateFn
from focops_jax.batch import Batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks
from focops_jax.state import AgentState

# Optimisation cases (jachiam/cpo's numbering).
INFEASIBLE = 0          # c > 0 and the constraint plane misses the trust region: recovery step on -b only
RECOVERY = 1            # c >= 0, plane intersects the trust region: best feasible point
CONSTRAINED = 2         # c < 0, plane intersects: the cost constraint may be active
TRUST_REGION_ONLY = 3   # c < 0, plane misses the trust region: all of it is feasible, the TRPO step
NO_COST_MODEL = 4       # b ~ 0, or no J_C estimate yet: no linear cost model, the TRPO step
COST_GRADIENT_EPS = 1e-8  # b.b below this: case 4 (jachiam/cpo and safety-starter-agents)
_TINY = 1e-12


class CPOStep(struct.PyTreeNode):
  step: jax.Array     # x = theta - theta_k
  case: jax.Array     # int32, see the constants above
  lam: jax.Array      # dual variable of the trust region
  nu: jax.Array       # dual variable of the cost constraint (case 0: the recovery step's scale)


def cpo_dual(q: jax.Array, r: jax.Array, s: jax.Array, c: jax.Array, delta: jax.Array,
             no_cost_model: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
  """(case, lambda*, nu*) of the problem above, q = g^T H^-1 g, r = g^T H^-1 b, s = b^T H^-1 b; the cost
  constraint is dropped (case 4) where `no_cost_model`.

  Lagrangian dual: min_{lambda, nu >= 0} (q - 2 nu r + nu^2 s) / (2 lambda) + lambda delta - nu c. For a
  fixed lambda the best nu is (lambda c + r)_+ / s, which splits lambda >= 0 into a piece where nu > 0,
      D_a(lambda) = 1/2 (A / lambda + B lambda) - r c / s,   A = q - r^2 / s,  B = 2 delta - c^2 / s,
  and one where nu = 0, D_b(lambda) = 1/2 (q / lambda + 2 delta lambda); each piece's minimiser projected on
  its interval, and the lower of the two wins (the dual is convex in lambda). The primal step is
  x* = (g - nu* b) H^-1 / lambda*. Here r has the sign of the maximisation (jachiam/cpo's r is minus ours).
  """
  s_safe = jnp.maximum(s, _TINY)
  a_term = jnp.maximum(q - r**2 / s_safe, 0.0)  # >= 0 by Cauchy-Schwarz; clamps float error
  b_term = 2.0 * delta - c**2 / s_safe
  case = jnp.where(no_cost_model, NO_COST_MODEL,
                   jnp.where(c < 0, jnp.where(b_term < 0, TRUST_REGION_ONLY, CONSTRAINED),
                             jnp.where(b_term >= 0, RECOVERY, INFEASIBLE))).astype(jnp.int32)

  lam_trust_region = jnp.sqrt(q / (2.0 * delta))
  lam_a_free = jnp.sqrt(a_term / jnp.maximum(b_term, _TINY))
  boundary = -r / jnp.where(c == 0, 1.0, c)  # lambda where lambda c + r = 0 (none for c = 0)
  # nu > 0 piece: c < 0: [0, boundary); c > 0: (boundary, inf); c = 0: everywhere iff r > 0.
  piece_a_exists = (c > 0) | (r > 0)
  piece_b_exists = (c < 0) | (r <= 0)
  lam_a = jnp.where(c < 0, jnp.minimum(lam_a_free, boundary),
                    jnp.where(c > 0, jnp.maximum(lam_a_free, boundary), lam_a_free))
  lam_b = jnp.where(c < 0, jnp.maximum(lam_trust_region, boundary),
                    jnp.where(c > 0, jnp.minimum(lam_trust_region, boundary), lam_trust_region))
  dual_a = 0.5 * (a_term / jnp.maximum(lam_a, _TINY) + b_term * lam_a) - r * c / s_safe
  dual_b = 0.5 * (q / jnp.maximum(lam_b, _TINY) + 2.0 * delta * lam_b)
  use_a = piece_a_exists & (jnp.logical_not(piece_b_exists) | (dual_a <= dual_b))
  lam_both = jnp.where(use_a, lam_a, lam_b)
  nu_both = jnp.maximum(lam_both * c + r, 0.0) / s_safe

  lam = jnp.where(case >= TRUST_REGION_ONLY, lam_trust_region,
                  jnp.where(case == INFEASIBLE, 0.0, lam_both))
  nu = jnp.where(case >= TRUST_REGION_ONLY, 0.0,
                 jnp.where(case == INFEASIBLE, jnp.sqrt(2.0 * delta / s_safe), nu_both))
  return case, lam, nu


def cpo_direction(g: jax.Array, b: jax.Array, c: jax.Array, hvp: second_order.MatVec, delta: jax.Array,
                  cg_iterations: int, cost_known: jax.Array | bool = True) -> CPOStep:
  """The step x* of the problem above; H^-1 by CG, q, r, s from the CG solutions (as the references).
  Without a cost estimate (`cost_known` False) or with b ~ 0 the cost constraint is dropped (case 4)."""
  chex.assert_equal_shape([g, b])
  v = second_order.conjugate_gradient(hvp, g, cg_iterations)   # H^-1 g
  w = second_order.conjugate_gradient(hvp, b, cg_iterations)   # H^-1 b
  h_v, h_w = hvp(v), hvp(w)
  q, r, s = jnp.dot(v, h_v), jnp.dot(w, h_v), jnp.dot(w, h_w)
  no_cost_model = jnp.logical_not(cost_known) | (jnp.dot(b, b) <= COST_GRADIENT_EPS)
  case, lam, nu = cpo_dual(q, r, s, c, delta, no_cost_model)
  step = jnp.where(case == INFEASIBLE, -nu * w, (v - nu * w) / jnp.maximum(lam, _TINY))
  return CPOStep(step=step, case=case, lam=lam, nu=nu)


def make_update(cfg: TrainConfig, networks: Networks) -> UpdateFn:
  def update(agent: AgentState, batch: Batch, constraint: ConstraintEstimate, hp: HParams,
             lr_scale: jax.Array, key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    del key  # no minibatches
    fresh = constraint.known
    known = fresh | agent.cost_estimate_known
    cost_estimate = jnp.where(fresh, constraint.cost_estimate, agent.carried_cost_estimate)
    margin = jnp.where(known, cost_estimate - hp.cost_threshold, 0.0)  # c

    raw_cost_advantages = batch.cost_value_targets - networks.value_apply(agent.cost_value_params, batch.obs)
    chex.assert_equal_shape([raw_cost_advantages, batch.advantages])
    policy = trust_region.flat_policy(networks, agent, batch)
    reward_surrogate = policy.surrogate(batch.advantages)
    centred = raw_cost_advantages - jnp.mean(raw_cost_advantages)
    cost_change = lambda flat: hp.cost_horizon * policy.surrogate(centred)(flat)  # 0 at theta_k
    reward_before, g = jax.value_and_grad(reward_surrogate)(policy.params)
    b = jax.grad(cost_change)(policy.params)
    hvp = policy.fisher_vector_product(hp.cg_damping)
    solution = cpo_direction(g, b, margin, hvp, hp.delta, cfg.cg_iterations, known)
    check_reward = solution.case >= CONSTRAINED

    def accept(step: jax.Array) -> jax.Array:
      candidate = policy.params + step
      kl_ok = policy.mean_kl(candidate) <= hp.delta
      cost_ok = jnp.logical_not(known) | (cost_change(candidate) <= jnp.maximum(-margin, 0.0))
      reward_ok = jnp.logical_not(check_reward) | (reward_surrogate(candidate) >= reward_before)
      return kl_ok & cost_ok & reward_ok

    agent, step, search_metrics = trust_region.line_search_step(agent, policy, solution.step, accept, hp, cfg)
    predicted_change = cost_change(policy.params + step)
    agent = agent.replace(
        nu=solution.nu.astype(jnp.float32),
        carried_cost_estimate=jnp.where(known, cost_estimate + predicted_change, 0.0).astype(jnp.float32),
        cost_estimate_known=known)
    agent, critic_metrics = trust_region.train_critics(agent, networks, batch, hp, lr_scale, cfg)
    metrics = {"nu": solution.nu, "epochs": jnp.ones((), jnp.int32),
               "policy_loss": -reward_surrogate(policy.params + step), "policy_grad_norm": jnp.linalg.norm(g),
               "cost_grad_norm": jnp.linalg.norm(b), "cpo_case": solution.case, "cpo_lambda": solution.lam,
               "cost_margin": margin, "predicted_cost_change": predicted_change, **search_metrics,
               **critic_metrics}
    return agent, metrics

  return update
