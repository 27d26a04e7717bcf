"""`env_vmap`: `jax.vmap` over the env axis that folds any outer `vmap` (over runs) into that one axis.

A grid of runs is `vmap(train)`, so each run's `vmap(env.step)` over its envs becomes a doubly batched MJX
step. That computes what one flat batch of runs x envs computes, but XLA makes a slower program of the
nested form: on 2 CPU cores, one vmapped ant-speed run at 64 envs collected its 10-step rollout in 6.1 s
nested against 2.5 s flat, the bare physics taking 2.2-2.6 s (benchmarks/README.md). The physics of one env
does not depend on the others, so stepping the [runs, envs] batch as [runs * envs] envs changes nothing but
the program; a `custom_vmap` rule does that reshape whenever the env-batched function is itself vmapped.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp


def env_vmap(fn: Callable) -> Callable:
  """`jax.vmap(fn)` over the leading axis of every argument; under further `vmap`s the outer axes merge into
  that leading one (arguments an outer `vmap` does not batch are broadcast), so `fn` is always vmapped once.
  Every output is batched. No reverse-mode autodiff through it (a `custom_vmap` limit): for env steps and resets."""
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
