"""Theorem 1 and Corollary 2 numerically, on random tabular problems (focops_jax.theory)."""

import numpy as np
import pytest

from focops_jax import theory

SEEDS = range(8)


@pytest.fixture(scope="module")
def solved():
  problems = []
  for seed in SEEDS:
    p = theory.random_problem(np.random.default_rng(seed), num_states=3, num_actions=4)
    lam, nu = theory.solve_dual(p)
    problems.append((p, lam, nu, theory.solve_primal(p)))
  return problems


def test_eq7_with_dual_multipliers_is_the_constrained_optimum(solved):
  active = 0
  for p, lam, nu, primal_pi in solved:
    dual_pi = theory.optimal_policy(p, lam, nu)
    np.testing.assert_allclose(dual_pi, primal_pi, atol=1e-5)
    cost, kl = theory.primal_constraints(p, dual_pi)
    assert cost <= p.b_tilde + 1e-7 and kl <= p.delta + 1e-7
    # Strong duality: the dual value (8) equals the primal optimum.
    assert theory.dual(p, lam, nu) == pytest.approx(theory.primal_objective(p, primal_pi), abs=1e-7)
    active += nu > 1e-4
  assert 2 <= active < len(solved)  # both cases occur: the cost constraint binding (nu > 0) and slack


def test_pi_star_is_a_distribution_and_nu_zero_lam_inf_is_pi_k():
  p = theory.random_problem(np.random.default_rng(42))
  pi = theory.optimal_policy(p, 0.7, 0.4)
  np.testing.assert_allclose(pi.sum(axis=1), 1.0, rtol=1e-12)
  np.testing.assert_allclose(theory.optimal_policy(p, 1e9, 0.0), p.pi_k, rtol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_corollary_2_derivative_matches_finite_difference(seed):
  p = theory.random_problem(np.random.default_rng(100 + seed))
  eps = 1e-6
  for lam, nu in [(0.5, 0.0), (1.3, 0.8), (3.0, 2.5)]:
    finite_difference = (theory.dual(p, lam, nu + eps) - theory.dual(p, lam, nu - eps)) / (2 * eps)
    _, d_nu = theory.dual_grad(p, lam, nu)
    assert d_nu == pytest.approx(finite_difference, abs=1e-7)
    # Eq. (13) as printed (with A instead of A_C) does not match: the proof's A_C is the right one.
    pi_star = theory.optimal_policy(p, lam, nu)
    printed = p.b_tilde - float(p.d @ (pi_star * p.adv).sum(axis=1))
    assert abs(printed - finite_difference) > 1e-3
    d_lam, _ = theory.dual_grad(p, lam, nu)
    fd_lam = (theory.dual(p, lam + eps, nu) - theory.dual(p, lam - eps, nu)) / (2 * eps)
    assert d_lam == pytest.approx(fd_lam, abs=1e-6)
