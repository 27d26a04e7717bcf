"""The baselines' building blocks against independent references: conjugate gradient against a dense solve,
the Fisher-vector product against the explicit Hessian of the mean KL, CPO's closed-form step against
scipy's solution of the same problem in each of its cases, the line search's KL test, and PPO's clip."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from focops_jax import second_order
from focops_jax.algos import cpo, ppo, surrogates, trust_region
from focops_jax.networks import Networks

from batch_testing import sampled_batch


def _random_spd(rng, size, condition=10.0):
  basis, _ = np.linalg.qr(rng.normal(size=(size, size)))
  return basis @ np.diag(np.geomspace(1.0, condition, size)) @ basis.T


# ---- conjugate gradient ----

def test_conjugate_gradient_solves_random_spd_systems():
  rng = np.random.default_rng(0)
  with jax.enable_x64(True):
    for size in (3, 12, 30):
      matrix, rhs = _random_spd(rng, size), rng.normal(size=size)
      solve = jax.jit(lambda b, m=jnp.asarray(matrix), n=size: second_order.conjugate_gradient(lambda v: m @ v, b, n))
      x = np.asarray(solve(jnp.asarray(rhs)))
      exact = np.linalg.solve(matrix, rhs)
      assert np.linalg.norm(x - exact) <= 1e-6 * np.linalg.norm(exact), size
      assert np.linalg.norm(matrix @ x - rhs) <= 1e-6 * np.linalg.norm(rhs), size


def test_conjugate_gradient_stops_at_its_iteration_cap_and_on_a_zero_rhs():
  rng = np.random.default_rng(1)
  matrix, rhs = _random_spd(rng, 8), rng.normal(size=8)
  one_step = np.asarray(second_order.conjugate_gradient(lambda v: jnp.asarray(matrix, jnp.float32) @ v,
                                                        jnp.asarray(rhs, jnp.float32), 1))
  steepest = (rhs @ rhs) / (rhs @ matrix @ rhs) * rhs  # CG's first iterate is the exact steepest-descent step
  np.testing.assert_allclose(one_step, steepest, rtol=1e-5)
  zero = second_order.conjugate_gradient(lambda v: v, jnp.zeros(4), 10)
  np.testing.assert_array_equal(np.asarray(zero), 0.0)


# ---- a tiny policy and batch ----

def _tiny_policy_and_batch(key, batch_size=9, obs_size=3, action_size=2, dtype=jnp.float32):
  networks = Networks(obs_size=obs_size, action_size=action_size, hidden_sizes=(5,), init_scheme="original")
  keys = jax.random.split(key, 4)
  params, _, _ = networks.init_params(keys[0], -0.5)
  # Move theta_k off its initialisation (zero mean head) so every parameter has curvature.
  params = jax.tree.map(lambda p, k: (p + 0.3 * jax.random.normal(k, p.shape)).astype(dtype), params,
                        jax.tree.unflatten(jax.tree.structure(params),
                                           list(jax.random.split(keys[1], len(jax.tree.leaves(params))))))
  obs = jax.random.normal(keys[2], (batch_size, obs_size), dtype)
  old_means, old_log_stds = networks.policy_apply(params, obs)
  batch = sampled_batch(keys[3], obs, old_means, old_log_stds)
  flat, unravel = second_order.ravel(params)
  policy = trust_region.FlatPolicy(params=flat, unravel=unravel, policy_apply=networks.policy_apply, batch=batch)
  return policy, batch


def test_fisher_vector_product_is_the_explicit_hessian_of_the_mean_kl_times_a_vector():
  with jax.enable_x64(True):
    policy, _ = _tiny_policy_and_batch(jax.random.PRNGKey(0), dtype=jnp.float64)
    assert policy.params.dtype == jnp.float64
    damping = 0.01
    vectors = np.random.default_rng(2).normal(size=(3, policy.params.size))

    @jax.jit
    def hessian_and_products(vectors):
      hvp = policy.fisher_vector_product(damping)
      return jax.hessian(policy.mean_kl)(policy.params), jax.vmap(hvp)(vectors)

    hessian, products = map(np.asarray, hessian_and_products(jnp.asarray(vectors)))
    assert hessian.shape == (policy.params.size,) * 2 and np.linalg.norm(hessian) > 1e-2
    np.testing.assert_allclose(products, vectors @ hessian.T + damping * vectors, rtol=1e-9, atol=1e-12)
    assert float(policy.mean_kl(policy.params)) == pytest.approx(0.0, abs=1e-12)  # the KL is to theta_k itself


# ---- CPO's closed-form step against scipy ----

DELTA = 0.01


def _scipy_cpo(g, b, c, hessian):
  """max g.x s.t. c + b.x <= 0, 1/2 x.H.x <= delta; where that is infeasible, the recovery problem
  min b.x s.t. 1/2 x.H.x <= delta (CPO's infeasible case)."""
  trust_region_constraint = {"type": "ineq", "fun": lambda x: DELTA - 0.5 * x @ hessian @ x,
                             "jac": lambda x: -hessian @ x}
  cost_constraint = {"type": "ineq", "fun": lambda x: -(c + b @ x), "jac": lambda x: -b}
  s = b @ np.linalg.solve(hessian, b)
  feasible = c <= 0 or c**2 / s <= 2 * DELTA
  objective, gradient = (lambda x: -g @ x, lambda x: -g) if feasible else (lambda x: b @ x, lambda x: b)
  constraints = [trust_region_constraint, cost_constraint] if feasible else [trust_region_constraint]
  best = None
  for start in (np.zeros_like(g), -np.linalg.solve(hessian, b) * 0.05):
    result = scipy.optimize.minimize(objective, start, jac=gradient, constraints=constraints, method="SLSQP",
                                     options={"ftol": 1e-14, "maxiter": 500})
    if result.success and (best is None or result.fun < best.fun):
      best = result
  assert best is not None
  return best.x


def _problem(seed, case):
  """A random 6-dim problem whose c puts it in `case` (of jachiam/cpo's numbering)."""
  rng = np.random.default_rng(seed)
  hessian, g, b = _random_spd(rng, 6, condition=20.0), rng.normal(size=6), rng.normal(size=6)
  h_inv_g, h_inv_b = np.linalg.solve(hessian, g), np.linalg.solve(hessian, b)
  q, r, s = g @ h_inv_g, g @ h_inv_b, b @ h_inv_b
  plane_reach = np.sqrt(2 * DELTA * s)       # |c| below which the plane c + b.x = 0 cuts the trust region
  trpo_cost_change = np.sqrt(2 * DELTA / q) * r  # b.x of the plain trust-region step
  if case == "feasible, cost inactive (plane misses the trust region)":
    c = -1.5 * plane_reach
  elif case == "feasible, cost inactive (plane cuts the trust region)":
    if trpo_cost_change > 0:  # make the TRPO step decrease cost, so the constraint does not bind
      g, r, trpo_cost_change = -g, -r, -trpo_cost_change
    c = -0.5 * plane_reach
  elif case == "both active":
    if trpo_cost_change < 0:
      g, r, trpo_cost_change = -g, -r, -trpo_cost_change
    c = -0.5 * min(plane_reach, trpo_cost_change)  # the TRPO step would cross the plane
  elif case == "infeasible start, feasible recovery":
    c = 0.5 * plane_reach
  else:  # "infeasible"
    c = 1.5 * plane_reach
  return g, b, c, hessian


CASES = {"feasible, cost inactive (plane misses the trust region)": cpo.TRUST_REGION_ONLY,
         "feasible, cost inactive (plane cuts the trust region)": cpo.CONSTRAINED,
         "both active": cpo.CONSTRAINED,
         "infeasible start, feasible recovery": cpo.RECOVERY,
         "infeasible": cpo.INFEASIBLE}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cpo_step_equals_scipy_solution_of_the_same_problem(case, seed):
  g, b, c, hessian = _problem(seed, case)
  expected = _scipy_cpo(g, b, c, hessian)
  with jax.enable_x64(True):
    step = cpo.cpo_direction(jnp.asarray(g), jnp.asarray(b), jnp.asarray(c), lambda v: jnp.asarray(hessian) @ v,
                             jnp.asarray(DELTA), cg_iterations=6)
    x = np.asarray(step.step)
  assert int(step.case) == CASES[case]
  np.testing.assert_allclose(x, expected, rtol=1e-4, atol=1e-6 * np.linalg.norm(expected))
  kl_bound_active = 0.5 * x @ hessian @ x
  assert kl_bound_active == pytest.approx(DELTA, rel=1e-6)  # every case ends on the trust-region boundary
  if case == "infeasible":  # no feasible point: the step minimises b.x alone, nu is its scale
    assert c + b @ x > 0 and b @ x == pytest.approx(-np.sqrt(2 * DELTA * (b @ np.linalg.solve(hessian, b))))
    return
  cost_active = abs(c + b @ expected) < 1e-6  # scipy's active set: CPO's nu is positive exactly there
  assert cost_active == (float(step.nu) > 0)
  if case == "both active":
    assert cost_active and c + b @ x == pytest.approx(0.0, abs=1e-8)
  elif case.startswith("feasible, cost inactive"):
    assert not cost_active and c + b @ x < 0


def test_cpo_without_a_cost_model_takes_the_trust_region_step():
  g, b, c, hessian = _problem(0, "both active")
  trpo = np.sqrt(2 * DELTA / (g @ np.linalg.solve(hessian, g))) * np.linalg.solve(hessian, g)
  with jax.enable_x64(True):
    matvec = lambda v: jnp.asarray(hessian) @ v
    unknown = cpo.cpo_direction(jnp.asarray(g), jnp.asarray(b), jnp.asarray(c), matvec, jnp.asarray(DELTA), 6,
                                cost_known=False)
    flat_cost = cpo.cpo_direction(jnp.asarray(g), jnp.zeros(6), jnp.asarray(c), matvec, jnp.asarray(DELTA), 6)
  for step in (unknown, flat_cost):
    assert int(step.case) == cpo.NO_COST_MODEL
    np.testing.assert_allclose(np.asarray(step.step), trpo, rtol=1e-8)


# ---- line search ----

def test_line_search_rejects_steps_that_violate_the_kl_bound():
  policy, batch = _tiny_policy_and_batch(jax.random.PRNGKey(4), batch_size=64)
  delta = 0.01
  surrogate = policy.surrogate(batch.advantages)

  @jax.jit
  def searches(multiples):
    """The TRPO step, and line searches (TRPO's acceptance) from `multiples` of it; KLs for the checks."""
    before, gradient = jax.value_and_grad(surrogate)(policy.params)
    hvp = policy.fisher_vector_product(0.01)
    direction = second_order.conjugate_gradient(hvp, gradient, 10)
    step = second_order.trust_region_scale(direction, hvp(direction), delta) * direction

    def accept(candidate_step):
      candidate = policy.params + candidate_step
      return (policy.mean_kl(candidate) <= delta) & (surrogate(candidate) >= before)

    def search(multiple):
      result = second_order.backtracking_line_search(accept, multiple * step, 0.8, 10)
      kl_full, kl_smallest = (policy.mean_kl(policy.params + f * multiple * step) for f in (1.0, 0.8**9))
      return result, policy.mean_kl(policy.params + result.step), kl_full, kl_smallest

    return jax.vmap(search)(multiples)

  results, kl_taken, kl_full, kl_smallest = jax.device_get(searches(jnp.array([100.0, 3.0])))
  # 100 x the trust-region step: even 100 * 0.8^9 = 13 x is outside the region; nothing is accepted.
  assert not results.accepted[0] and results.tries[0] == 10 and kl_smallest[0] > delta
  np.testing.assert_array_equal(results.step[0], 0.0)
  # 3 x: the full step violates the bound, a backtracked one within it is taken.
  assert kl_full[1] > delta and results.accepted[1] and results.tries[1] > 1 and kl_taken[1] <= delta


# ---- PPO's clipped objective ----

def test_clipped_surrogate_gradient_vanishes_outside_the_clip_range():
  eps = 0.2
  ratios = jnp.array([0.5, 0.79, 0.9, 1.0, 1.1, 1.21, 1.5] * 2)
  advantages = jnp.array([1.0] * 7 + [-1.0] * 7)
  per_sample_grad = jax.grad(lambda r: jnp.sum(ppo.clipped_surrogate(r, advantages, eps)))(ratios)
  clipped = ((advantages > 0) & (ratios > 1 + eps)) | ((advantages < 0) & (ratios < 1 - eps))
  np.testing.assert_array_equal(np.asarray(per_sample_grad), np.where(clipped, 0.0, np.asarray(advantages)))


def test_clipped_policy_loss_has_no_gradient_once_every_sample_is_clipped():
  policy, batch = _tiny_policy_and_batch(jax.random.PRNGKey(5), batch_size=32)
  params = policy.unravel(policy.params)
  apply = policy.policy_apply
  loss = jax.jit(jax.grad(lambda p, b, nu: ppo.clipped_policy_loss(apply, p, b, nu, 0.2), has_aux=True))
  # ratio = 1.5 everywhere, advantages positive: the objective is (1 + eps) A, a constant.
  positive = batch.replace(old_log_probs=batch.old_log_probs - jnp.log(1.5), advantages=jnp.abs(batch.advantages),
                           cost_advantages=jnp.zeros_like(batch.advantages))
  grads, aux = loss(params, positive, 0.0)
  assert all(float(jnp.max(jnp.abs(leaf))) == 0.0 for leaf in jax.tree.leaves(grads))
  assert float(aux["gate_fraction"]) == 0.0
  # At ratio 1 the clipped loss has the unclipped surrogate's gradient, on A - nu A_C for PPO-L.
  nu = 0.7
  grads, aux = loss(params, batch, nu)
  unclipped = lambda p: -jnp.mean(surrogates.likelihood_ratio(apply, p, batch)
                                  * (batch.advantages - nu * batch.cost_advantages))
  for got, want in zip(jax.tree.leaves(grads), jax.tree.leaves(jax.jit(jax.grad(unclipped))(params))):
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-5, atol=1e-7)
  assert float(aux["gate_fraction"]) == 1.0
