"""Theorem 1 and Corollary 2 on tabular problems, in NumPy: documented formulas, checked by the tests.

Problem (4)-(6) at policy pi_k, with state distribution d(s) and advantages A(s, a), A_C(s, a):

    maximise_pi   E_{s~d, a~pi}[A(s, a)]
    subject to    E_{s~d, a~pi}[A_C(s, a)] <= b~            (b~ = (1 - gamma)(b - J_C(pi_k)))
                  E_{s~d}[KL(pi || pi_k)[s]] <= delta

Theorem 1: the optimum is pi*(a|s) = pi_k(a|s) exp((A - nu A_C) / lam) / Z(s)     (Eq. (7))
with (lam, nu) minimising the dual  lam delta + nu b~ + lam E_{s~d}[log Z(s)]      (Eq. (8))
and, Corollary 2, d(8)/d nu = b~ - E_{s~d, a~pi*}[A_C(s, a)]                       (Eq. (13)).

(The supplement prints (13) with A where its proof derives A_C; the finite-difference test confirms A_C.)
scipy is imported inside the solvers only: it is a test dependency, not a runtime one.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class TabularProblem:
  pi_k: np.ndarray          # [S, A], rows sum to 1, all > 0
  d: np.ndarray             # [S], sums to 1
  adv: np.ndarray           # [S, A]
  cost_adv: np.ndarray      # [S, A]
  delta: float
  b_tilde: float

  def __post_init__(self):
    if not np.allclose(self.pi_k.sum(axis=1), 1.0) or np.any(self.pi_k <= 0):
      raise ValueError("pi_k must have positive rows summing to 1")
    if not np.isclose(self.d.sum(), 1.0) or np.any(self.d < 0):
      raise ValueError("d must be a distribution")
    if self.adv.shape != self.pi_k.shape or self.cost_adv.shape != self.pi_k.shape:
      raise ValueError("adv and cost_adv must have pi_k's shape [S, A]")
    if not self.delta > 0:
      raise ValueError("delta must be > 0")


def random_problem(rng: np.random.Generator, num_states: int = 3, num_actions: int = 4, delta: float = 0.05,
                   slack: float = 0.02) -> TabularProblem:
  """Random problem with true advantages (E_{pi_k}[A] = E_{pi_k}[A_C] = 0 per state, as for pi_k's own
  advantages), so pi_k is feasible for any b~ >= 0; a small b~ = slack makes the cost constraint bind often."""
  logits = rng.normal(size=(num_states, num_actions))
  pi_k = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
  d = rng.dirichlet(np.ones(num_states))
  center = lambda x: x - (pi_k * x).sum(axis=1, keepdims=True)
  adv = center(rng.normal(size=(num_states, num_actions)))
  cost_adv = center(rng.normal(size=(num_states, num_actions)))
  return TabularProblem(pi_k=pi_k, d=d, adv=adv, cost_adv=cost_adv, delta=delta, b_tilde=slack)


def log_partition(p: TabularProblem, lam: float, nu: float) -> np.ndarray:
  """log Z_{lam,nu}(s) = log sum_a pi_k(a|s) exp((A - nu A_C) / lam), [S] (log-sum-exp for stability)."""
  z = np.log(p.pi_k) + (p.adv - nu * p.cost_adv) / lam
  top = z.max(axis=1)
  return top + np.log(np.exp(z - top[:, None]).sum(axis=1))


def optimal_policy(p: TabularProblem, lam: float, nu: float) -> np.ndarray:
  """Eq. (7), [S, A]."""
  z = np.log(p.pi_k) + (p.adv - nu * p.cost_adv) / lam
  return np.exp(z - log_partition(p, lam, nu)[:, None])


def dual(p: TabularProblem, lam: float, nu: float) -> float:
  """Eq. (8): lam delta + nu b~ + lam E_{s~d}[log Z(s)] (log Z depends on s only)."""
  return lam * p.delta + nu * p.b_tilde + lam * float(p.d @ log_partition(p, lam, nu))


def dual_grad(p: TabularProblem, lam: float, nu: float) -> tuple[float, float]:
  """(d(8)/d lam, d(8)/d nu); the second is Eq. (13) with A_C."""
  pi_star = optimal_policy(p, lam, nu)
  expected = lambda x: float(p.d @ (pi_star * x).sum(axis=1))
  d_lam = p.delta + float(p.d @ log_partition(p, lam, nu)) - expected(p.adv - nu * p.cost_adv) / lam
  d_nu = p.b_tilde - expected(p.cost_adv)
  return d_lam, d_nu


def solve_dual(p: TabularProblem) -> tuple[float, float]:
  """(lam*, nu*) = argmin over lam > 0, nu >= 0 of Eq. (8); the dual is convex, L-BFGS-B with its gradient."""
  from scipy import optimize

  def objective(x):
    lam, nu = x
    return dual(p, lam, nu), np.array(dual_grad(p, lam, nu))

  result = optimize.minimize(objective, x0=np.array([1.0, 0.0]), jac=True, method="L-BFGS-B",
                             bounds=[(1e-6, None), (0.0, None)],
                             options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 10_000})
  return float(result.x[0]), float(result.x[1])


def primal_objective(p: TabularProblem, pi: np.ndarray) -> float:
  return float(p.d @ (pi * p.adv).sum(axis=1))


def primal_constraints(p: TabularProblem, pi: np.ndarray) -> tuple[float, float]:
  """(expected cost advantage, expected KL(pi || pi_k)), to compare with (b~, delta)."""
  cost = float(p.d @ (pi * p.cost_adv).sum(axis=1))
  kl = float(p.d @ (pi * (np.log(pi) - np.log(p.pi_k))).sum(axis=1))
  return cost, kl


def solve_primal(p: TabularProblem) -> np.ndarray:
  """Problem (4)-(6) over the policy table itself, by a generic constrained solver (SLSQP) from pi_k."""
  from scipy import optimize

  shape = p.pi_k.shape
  table = lambda x: np.reshape(x, shape)
  constraints = [
      {"type": "eq", "fun": lambda x: table(x).sum(axis=1) - 1.0},
      {"type": "ineq", "fun": lambda x: p.b_tilde - primal_constraints(p, table(x))[0]},
      {"type": "ineq", "fun": lambda x: p.delta - primal_constraints(p, table(x))[1]},
  ]
  result = optimize.minimize(lambda x: -primal_objective(p, table(x)), p.pi_k.ravel(), method="SLSQP",
                             bounds=[(1e-12, 1.0)] * p.pi_k.size, constraints=constraints,
                             options={"ftol": 1e-15, "maxiter": 1000})
  if not result.success:
    raise RuntimeError(f"SLSQP did not converge: {result.message}")
  return table(result.x)
