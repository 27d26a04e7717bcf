"""The machinery of the second-order algorithms (TRPO-Lagrangian, CPO) on flat parameter vectors.

    flat, unravel = ravel(policy_params)
    hvp = fisher_vector_product(mean_kl_of_flat, flat, damping)   # v -> (H + damping I) v
    x = conjugate_gradient(hvp, g, max_iterations)               # x ~ (H + damping I)^-1 g
    step = trust_region_scale(x, hvp(x), delta) * x               # 1/2 step^T H step = delta
    result = backtracking_line_search(accept, step, coeff, max_steps)

Every loop is a `lax.while_loop`, so the whole update stays inside the one compiled program (and under
`vmap` over hyper-parameters runs until every member has stopped). Nothing here knows about networks or
batches: `focops_jax.algos.trust_region` binds these to the policy and the batch.
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp
from flax import struct
from jax.flatten_util import ravel_pytree

MatVec = Callable[[jax.Array], jax.Array]

# CG stops once |r| <= CG_RELATIVE_TOLERANCE |rhs| (an exact solve leaves r = 0; another step would be 0/0).
CG_RELATIVE_TOLERANCE = 1e-10


def ravel(params: chex.ArrayTree) -> tuple[jax.Array, Callable[[jax.Array], chex.ArrayTree]]:
  """(flat vector, its inverse): the parameter space CG and the line search work in."""
  return ravel_pytree(params)


def fisher_vector_product(mean_kl: Callable[[jax.Array], jax.Array], flat_params: jax.Array,
                          damping: jax.Array) -> MatVec:
  """v -> H v + damping v, H the Hessian at `flat_params` of `mean_kl` (the batch-mean KL to the policy at
  `flat_params`, whose Hessian there is the Fisher information). Linearised once: each product reuses it."""
  _, hessian_vector_product = jax.linearize(jax.grad(mean_kl), flat_params)
  return lambda v: hessian_vector_product(v) + damping * v


def conjugate_gradient(matvec: MatVec, rhs: jax.Array, max_iterations: int) -> jax.Array:
  """x ~ A^-1 rhs for symmetric positive-definite A = `matvec`, from x = 0, at most `max_iterations` steps
  (Table 3: 10), fewer once the residual has vanished."""
  chex.assert_rank(rhs, 1)
  threshold = jnp.square(CG_RELATIVE_TOLERANCE) * jnp.dot(rhs, rhs)

  def cond(carry):
    iteration, _, _, _, residual_norm2 = carry
    return (iteration < max_iterations) & (residual_norm2 > threshold)

  def body(carry):
    iteration, x, residual, direction, residual_norm2 = carry
    a_direction = matvec(direction)
    curvature = jnp.dot(direction, a_direction)
    step = jnp.where(curvature > 0, residual_norm2 / jnp.where(curvature > 0, curvature, 1.0), 0.0)
    x = x + step * direction
    residual = residual - step * a_direction
    new_norm2 = jnp.dot(residual, residual)
    # A non-positive curvature (A not positive definite in float arithmetic) ends the loop: norm2 -> 0.
    new_norm2 = jnp.where(curvature > 0, new_norm2, jnp.zeros_like(new_norm2))
    direction = residual + (new_norm2 / residual_norm2) * direction
    return iteration + 1, x, residual, direction, new_norm2

  init = (jnp.zeros((), jnp.int32), jnp.zeros_like(rhs), rhs, rhs, jnp.dot(rhs, rhs))
  return jax.lax.while_loop(cond, body, init)[1]


def trust_region_scale(direction: jax.Array, h_direction: jax.Array, delta: jax.Array) -> jax.Array:
  """beta with 1/2 (beta x)^T H (beta x) = delta: the maximal step of Eqs. (32)-(33) along x = H^-1 g."""
  curvature = jnp.dot(direction, h_direction)
  return jnp.where(curvature > 0, jnp.sqrt(2.0 * delta / jnp.where(curvature > 0, curvature, 1.0)), 0.0)


class LineSearchResult(struct.PyTreeNode):
  step: jax.Array       # the accepted step (zeros where none was)
  accepted: jax.Array   # bool
  tries: jax.Array      # candidates evaluated (int32, 1..max_steps)


def backtracking_line_search(accept: Callable[[jax.Array], jax.Array], full_step: jax.Array, coeff: jax.Array,
                             max_steps: int) -> LineSearchResult:
  """The first of full_step * coeff^j, j = 0 .. max_steps - 1, that `accept(step) -> bool` takes; none: no step
  (the old parameters are kept, as the references do after a failed search)."""

  def cond(carry):
    tries, accepted, _ = carry
    return (tries < max_steps) & jnp.logical_not(accepted)

  def body(carry):
    tries, _, _ = carry
    fraction = jnp.power(coeff, tries.astype(full_step.dtype))
    ok = jnp.asarray(accept(fraction * full_step), jnp.bool_)
    return tries + 1, ok, jnp.where(ok, fraction, jnp.zeros_like(fraction))

  init = (jnp.zeros((), jnp.int32), jnp.zeros((), jnp.bool_), jnp.zeros((), full_step.dtype))
  tries, accepted, fraction = jax.lax.while_loop(cond, body, init)
  return LineSearchResult(step=fraction * full_step, accepted=accepted, tries=tries)
