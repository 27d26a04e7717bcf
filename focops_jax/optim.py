"""Adam with a traced, per-iteration learning rate; torch-style gradient-norm clipping; the lr schedule.

The learning rate is applied outside optax so that it can be an `HParams` scalar times the schedule.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import optax

# torch.optim.Adam's defaults, as the original.
ADAM = optax.scale_by_adam(b1=0.9, b2=0.999, eps=1e-8)


def adam_init(params: chex.ArrayTree) -> optax.OptState:
  return ADAM.init(params)


def adam_step(params: chex.ArrayTree, grads: chex.ArrayTree, opt_state: optax.OptState,
              learning_rate: jax.Array) -> tuple[chex.ArrayTree, optax.OptState]:
  """params - lr * Adam(grads)."""
  direction, opt_state = ADAM.update(grads, opt_state, params)
  params = jax.tree.map(lambda p, d: p - learning_rate * d, params, direction)
  return params, opt_state


def clip_by_global_norm(grads: chex.ArrayTree, max_norm: jax.Array) -> tuple[chex.ArrayTree, jax.Array]:
  """torch.nn.utils.clip_grad_norm_: scale by max_norm / (norm + 1e-6) when that is < 1; inf never clips."""
  norm = jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in jax.tree.leaves(grads)))
  scale = jnp.minimum(1.0, max_norm / (norm + 1e-6))
  return jax.tree.map(lambda g: g * scale, grads), norm


def linear_anneal(iteration: jax.Array, num_iterations: int) -> jax.Array:
  """Original LambdaLR: max(1 - it / max_iter, 0); iteration 0 trains at the full rate."""
  return jnp.maximum(1.0 - iteration.astype(jnp.float32) / num_iterations, 0.0)


def gradient_step(loss_fn, params: chex.ArrayTree, opt_state: optax.OptState, learning_rate: jax.Array,
                  max_grad_norm: jax.Array | float = jnp.inf):
  """One Adam step on `loss_fn(params) -> (loss, aux)`; returns (params, opt_state, loss, aux, grad_norm)."""
  (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
  grads, grad_norm = clip_by_global_norm(grads, max_grad_norm)
  params, opt_state = adam_step(params, grads, opt_state, learning_rate)
  return params, opt_state, loss, aux, grad_norm
