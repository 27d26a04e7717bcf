"""`env_vmap`: `jax.vmap` over the env axis that folds any outer `vmap` (over runs) into that one axis.

A grid of runs is `vmap(train)`, so each run's `vmap(env.step)` over its envs becomes a doubly batched MJX
step. That gives the same numbers as one flat batch of runs x envs, but XLA compiles the nested form of
MJX's gathers, scatters and solver loop into a slower program: on 2 CPU cores, ant-speed at 64 envs,
10 steps took 6.4 s nested in a vmap over 1 run against 2.8 s flat (benchmarks/README.md). The physics of
one env does not depend on the others, so stepping the [runs, envs] batch as [runs * envs] envs is exact;
a `custom_vmap` rule does that reshape whenever the env-batched function is itself vmapped.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp


def env_vmap(fn: Callable) -> Callable:
  """`jax.vmap(fn)` over the leading axis of every argument; under further `vmap`s the outer axes merge into
  that leading one (arguments an outer `vmap` does not batch are broadcast), so `fn` is always vmapped once.
  Every output is batched. Not differentiable (`custom_vmap` has no JVP rule): meant for env steps and resets."""
  batched = jax.vmap(fn)

  @jax.custom_batching.custom_vmap
  def flat(*args):
    return batched(*args)

  @flat.def_vmap
  def rule(axis_size: int, in_batched, *args):
    def merge(x, is_batched):
      if not is_batched:
        x = jnp.broadcast_to(x, (axis_size,) + x.shape)
      return jnp.reshape(x, (axis_size * x.shape[1],) + x.shape[2:])

    out = flat(*jax.tree.map(merge, args, tuple(in_batched)))  # `flat` again: a third level merges too
    out = jax.tree.map(lambda y: jnp.reshape(y, (axis_size, y.shape[0] // axis_size) + y.shape[1:]), out)
    return out, jax.tree.map(lambda _: True, out)

  return flat
