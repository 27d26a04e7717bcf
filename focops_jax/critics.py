"""Reward and cost critics: squared-error loss with L2 on all their parameters, one Adam step each.

Shared by every algorithm. As the original: L2 = l2_coef * sum of squared parameters (weights and biases)
added to the loss (not decoupled weight decay), no gradient clipping.

V and V_C have the same architecture and independent parameters, so their two steps can run as one: the
parameters stacked on a leading axis of 2 and the step vmapped over it (batched matmuls, half the kernels
of a minibatch step's critic part). `STACK_CRITICS` picks the form at trace time; the math is the same (the
results agree to float rounding: tests/test_batching.py), the speed is an A/B of benchmarks/steps_per_sec.py
(`--critics stacked`).
"""

from __future__ import annotations

from typing import Callable

import chex
import jax
import jax.numpy as jnp

from focops_jax import optim
from focops_jax.state import AgentState

ValueApply = Callable[[chex.ArrayTree, jax.Array], jax.Array]

STACK_CRITICS = False  # process-wide, read when a program is traced: V and V_C in one vmapped step


def value_loss(value_apply: ValueApply, params: chex.ArrayTree, obs: jax.Array, targets: jax.Array,
               l2_coef: jax.Array, half: bool) -> tuple[jax.Array, jax.Array]:
  """(loss to minimise, mean squared error alone)."""
  predictions = value_apply(params, obs)
  chex.assert_equal_shape([predictions, targets])
  squared_error = jnp.mean(jnp.square(predictions - targets))
  l2 = sum(jnp.sum(jnp.square(leaf)) for leaf in jax.tree.leaves(params))
  return (0.5 if half else 1.0) * squared_error + l2_coef * l2, squared_error


def critic_steps(agent: AgentState, value_apply: ValueApply, obs: jax.Array, value_targets: jax.Array,
                 cost_value_targets: jax.Array, l2_coef: jax.Array, learning_rate: jax.Array,
                 half: bool) -> tuple[AgentState, dict[str, jax.Array]]:
  """One step on V and one on V_C (independent parameters, so their order does not matter)."""

  def step(params, opt_state, targets):
    loss_fn = lambda p: value_loss(value_apply, p, obs, targets, l2_coef, half)
    params, opt_state, _, squared_error, _ = optim.gradient_step(loss_fn, params, opt_state, learning_rate)
    return params, opt_state, squared_error

  if STACK_CRITICS:
    stack = lambda a, b: jax.tree.map(lambda x, y: jnp.stack([x, y]), a, b)
    params, opt_state, errors = jax.vmap(step)(stack(agent.value_params, agent.cost_value_params),
                                               stack(agent.value_opt_state, agent.cost_value_opt_state),
                                               jnp.stack([value_targets, cost_value_targets]))
    row = lambda tree, i: jax.tree.map(lambda x: x[i], tree)
    value_params, cost_params = row(params, 0), row(params, 1)
    value_opt_state, cost_opt_state = row(opt_state, 0), row(opt_state, 1)
    value_error, cost_error = errors[0], errors[1]
  else:
    value_params, value_opt_state, value_error = step(agent.value_params, agent.value_opt_state, value_targets)
    cost_params, cost_opt_state, cost_error = step(agent.cost_value_params, agent.cost_value_opt_state,
                                                   cost_value_targets)
  agent = agent.replace(value_params=value_params, value_opt_state=value_opt_state,
                        cost_value_params=cost_params, cost_value_opt_state=cost_opt_state)
  return agent, {"value_loss": value_error, "cost_value_loss": cost_error}


def critic_iterations(agent: AgentState, value_apply: ValueApply, obs: jax.Array, value_targets: jax.Array,
                      cost_value_targets: jax.Array, l2_coef: jax.Array, learning_rate: jax.Array, half: bool,
                      num_steps: int) -> tuple[AgentState, dict[str, jax.Array]]:
  """`num_steps` full-batch `critic_steps` (the second-order algorithms' "80 iterations", Table 3); the
  metrics are means over the steps, each the squared error before its step."""

  def step(agent: AgentState, _):
    return critic_steps(agent, value_apply, obs, value_targets, cost_value_targets, l2_coef, learning_rate, half)

  agent, metrics = jax.lax.scan(step, agent, None, length=num_steps)
  return agent, jax.tree.map(jnp.mean, metrics)
