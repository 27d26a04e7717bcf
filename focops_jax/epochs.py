"""K epochs of shuffled minibatch updates, with an early stop checked after each epoch, inside one program.

The loop is a `lax.while_loop`, so stopped epochs cost nothing (under `vmap` over hyper-parameters it
becomes a masked loop that runs until every member has stopped).
"""

from __future__ import annotations

from typing import Any, Callable

import chex
import jax
import jax.numpy as jnp
from flax import struct

Metrics = dict[str, jax.Array]
MinibatchStep = Callable[[Any, Any], tuple[Any, Metrics]]    # (carry, minibatch) -> (carry, scalars)
AfterEpoch = Callable[[Any], tuple[jax.Array, Metrics]]      # carry -> (stop?, scalars)


class EpochsResult(struct.PyTreeNode):
  epochs: jax.Array          # epochs performed (>= 1)
  minibatch_means: Metrics   # each minibatch scalar averaged over every minibatch step performed
  after_last_epoch: Metrics  # `after_epoch`'s scalars after the final epoch performed


def shuffled_minibatches(batch: Any, key: jax.Array, minibatch_size: int) -> Any:
  """[B, ...] leaves -> [B / minibatch_size, minibatch_size, ...], rows in a fresh random order."""
  batch_size = jax.tree.leaves(batch)[0].shape[0]
  chex.assert_tree_shape_prefix(batch, (batch_size,))
  order = jax.random.permutation(key, batch_size)
  return jax.tree.map(
      lambda x: jnp.reshape(x[order], (batch_size // minibatch_size, minibatch_size) + x.shape[1:]), batch)


def run_epochs(carry: Any, batch: Any, key: jax.Array, *, num_epochs: int, minibatch_size: int,
               minibatch_step: MinibatchStep, after_epoch: AfterEpoch) -> tuple[Any, EpochsResult]:
  """Up to `num_epochs` passes; after each, `after_epoch(carry)`'s stop flag ends the remaining ones."""

  def epoch(carry, epoch_key):
    minibatches = shuffled_minibatches(batch, epoch_key, minibatch_size)
    carry, stats = jax.lax.scan(minibatch_step, carry, minibatches)
    return carry, jax.tree.map(jnp.sum, stats)

  _, stats_shape = jax.eval_shape(epoch, carry, key)
  _, diagnostics_shape = jax.eval_shape(after_epoch, carry)
  zeros_like = lambda tree: jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), tree)

  def cond(loop):
    epochs_done, stopped = loop[0], loop[1]
    return (epochs_done < num_epochs) & jnp.logical_not(stopped)

  def body(loop):
    epochs_done, _, carry, key, stat_sums, _ = loop
    key, epoch_key = jax.random.split(key)
    carry, stat_totals = epoch(carry, epoch_key)
    stop, diagnostics = after_epoch(carry)
    stat_sums = jax.tree.map(jnp.add, stat_sums, stat_totals)
    return epochs_done + 1, jnp.asarray(stop, jnp.bool_), carry, key, stat_sums, diagnostics

  init = (jnp.zeros((), jnp.int32), jnp.zeros((), jnp.bool_), carry, key, zeros_like(stats_shape),
          zeros_like(diagnostics_shape))
  epochs_done, _, carry, _, stat_sums, diagnostics = jax.lax.while_loop(cond, body, init)
  num_steps = (epochs_done * (jax.tree.leaves(batch)[0].shape[0] // minibatch_size)).astype(jnp.float32)
  means = jax.tree.map(lambda total: total / num_steps, stat_sums)
  return carry, EpochsResult(epochs=epochs_done, minibatch_means=means, after_last_epoch=diagnostics)
