"""Collects `unroll_length` steps from `num_envs` vmapped, auto-resetting envs in one `lax.scan`.

Observations are stored raw; the trainer normalises them with the statistics the policy acted under.
The env functions are batched with `batching.env_vmap`, so a grid of runs steps all its envs as one batch.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import struct

from focops_jax.batching import env_vmap

ActionFn = Callable[[jax.Array, jax.Array], jax.Array]  # (obs [N, obs], key) -> actions [N, act]


class Transition(struct.PyTreeNode):
  """One step of every env; leaves are [N, ...] per step and [T, N, ...] after `collect`."""

  obs: jax.Array          # the observation acted on
  action: jax.Array
  reward: jax.Array
  cost: jax.Array
  done: jax.Array         # termination or time-out
  truncation: jax.Array   # time-out only
  final_obs: jax.Array    # next observation before any auto-reset (bootstrap source)
  episode_return: jax.Array           # the episode_* fields are meaningful only where done == 1
  episode_cost: jax.Array
  episode_discounted_cost: jax.Array
  episode_length: jax.Array
  episode_full: jax.Array             # 0 for a first episode that `stagger` shortened
  episode_time: jax.Array             # float32: the step's index t in its episode (0 at an episode's first step)


def reset(env: Any, key: jax.Array, num_envs: int, stagger: bool = False) -> Any:
  """`num_envs` fresh env states; with `stagger`, each first episode's time limit is shortened by a uniform
  random number of steps (`SafeEpisodeWrapper.stagger`), so that time-outs spread over the batches."""
  state = env_vmap(env.reset)(jax.random.split(key, num_envs))
  if stagger:  # a key folded from `key`, so the resets are those of an unstaggered run
    state = env_vmap(env.stagger)(state, jax.random.split(jax.random.fold_in(key, 1), num_envs))
  return state


def collect(env: Any, act: ActionFn, env_state: Any, key: jax.Array, unroll_length: int) -> tuple[Any, Transition]:
  step = env_vmap(env.step)

  def one_step(env_state, step_key):
    obs = env_state.obs
    action = act(obs, step_key)
    next_state = step(env_state, action)
    info = next_state.info
    transition = Transition(
        obs=obs,
        action=action,
        reward=next_state.reward,
        cost=info["cost"],
        done=next_state.done,
        truncation=info["truncation"],
        final_obs=info["final_obs"],
        episode_return=info["episode_return"],
        episode_cost=info["episode_cost"],
        episode_discounted_cost=info["episode_discounted_cost"],
        episode_length=info["episode_length"].astype(jnp.float32),
        episode_full=info["episode_full"],
        episode_time=env_state.info["steps"].astype(jnp.float32),  # steps taken before this one
    )
    return next_state, transition

  return jax.lax.scan(one_step, env_state, jax.random.split(key, unroll_length))
