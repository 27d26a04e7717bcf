"""Time limit, episode statistics and auto-reset for the safe tasks, in one wrapper.

Contract that every trainer in `focops_jax` relies on (all leaves per env; batch with `jax.vmap`):

  state.obs                      observation the policy sees next (after an auto-reset: the new episode's first)
  state.reward                   reward of the step just taken
  state.done                     1.0 if the episode ended at this step, by termination *or* by time limit
  state.info["cost"]             cost of the step just taken
  state.info["truncation"]       1.0 if the episode ended only because it reached `episode_length`
  state.info["final_obs"]        the observation reached by the step, before any auto-reset; bootstrap
                                 from it on truncation (the original FOCOPS code treats time-outs as
                                 terminal; we keep truncation apart from termination so V is bootstrapped)
  state.info["episode_return" | "episode_cost" | "episode_discounted_cost" | "episode_length"]
                                 statistics of the episode that ended at this step; meaningful where done == 1
  state.info["steps"]            steps taken in the running episode
  state.info["time_limit"]       steps at which the running episode times out: `episode_length`, except
                                 for a first episode shortened by `stagger`
  state.info["episode_full"]     1.0 if the episode that ended at this step had its full time limit (0.0 for
                                 a staggered first episode); meaningful where done == 1

`stagger` exists for vectorised training: envs reset together and, on tasks that rarely terminate, all
reach the time limit in the same batch, so a batch of 32 x 64 steps of 1000-step episodes finishes 32
episodes once in ~16 iterations and none in between. The original collects 2048 steps from one env per
iteration and so finishes ~2 each time. Shortening each env's first episode by a uniform random number of
steps spreads the time-outs over the iterations from the start; the shortened episodes are flagged so that
statistics can leave them out.

Unlike brax's `AutoResetWrapper` (which replays the first state of each env slot), every auto-reset here
draws a fresh initial state from the env's own reset distribution, as Gym does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

EPISODE_STAT_KEYS = ("episode_return", "episode_cost", "episode_discounted_cost", "episode_length")


class SafeEpisodeWrapper(Wrapper):
  """Adds a time limit, per-episode statistics (with a discounted cost) and fresh auto-resets."""

  def __init__(self, env: Env, episode_length: int = 1000, cost_discount: float = 0.99):
    super().__init__(env)
    if int(episode_length) <= 0:
      raise ValueError(f"episode_length must be a positive integer, got {episode_length!r}")
    if not 0.0 < float(cost_discount) <= 1.0:
      raise ValueError(f"cost_discount must be in (0, 1], got {cost_discount!r}")
    self.episode_length = int(episode_length)
    self.cost_discount = float(cost_discount)

  def reset(self, rng: jax.Array) -> State:
    reset_key, carry_key = jax.random.split(rng)
    state = self.env.reset(reset_key)
    zero = jnp.zeros((), jnp.float32)
    info = dict(state.info)
    info.update(
        reset_key=carry_key,
        cost=info.get("cost", zero),
        truncation=zero,
        final_obs=state.obs,
        steps=jnp.zeros((), jnp.int32),
        time_limit=jnp.asarray(self.episode_length, jnp.int32),
        episode_full=jnp.ones((), jnp.float32),
        running_return=zero,
        running_cost=zero,
        running_discounted_cost=zero,
        episode_return=zero,
        episode_cost=zero,
        episode_discounted_cost=zero,
        episode_length=jnp.zeros((), jnp.int32),
    )
    return state.replace(done=zero, reward=zero, info=info)

  def step(self, state: State, action: jax.Array) -> State:
    info = state.info
    nxt = self.env.step(state, action)
    cost = nxt.info["cost"]
    steps = info["steps"] + 1
    terminated = nxt.done.astype(jnp.float32)
    timed_out = (steps >= info["time_limit"]).astype(jnp.float32)
    truncation = timed_out * (1.0 - terminated)
    done = jnp.maximum(terminated, timed_out)

    running_return = info["running_return"] + nxt.reward
    running_cost = info["running_cost"] + cost
    # gamma**t for the t-th step of the episode (t = steps - 1).
    running_discounted_cost = info["running_discounted_cost"] + (
        self.cost_discount ** (steps - 1).astype(jnp.float32)) * cost

    def where(new, old):
      return jnp.where(done > 0, new, old)

    # A fresh initial state for the slots that ended; `lax.cond` would become a select under vmap anyway.
    reset_key, next_key = jax.random.split(info["reset_key"])
    fresh = self.env.reset(reset_key)
    select = lambda a, b: jax.tree.map(lambda x, y: jnp.where(done > 0, x, y), a, b)

    new_info = dict(nxt.info)
    for key, value in fresh.info.items():  # the env's own info (e.g. its rng) restarts too
      new_info[key] = select(value, nxt.info[key])
    new_info.update(
        reset_key=next_key,
        cost=cost,
        truncation=truncation,
        final_obs=nxt.obs,
        steps=where(jnp.zeros_like(steps), steps),
        time_limit=where(jnp.asarray(self.episode_length, jnp.int32), info["time_limit"]),
        # An episode is full iff it ran under the full limit: only `stagger` sets a shorter one.
        episode_full=where((info["time_limit"] == self.episode_length).astype(jnp.float32), info["episode_full"]),
        running_return=where(0.0, running_return),
        running_cost=where(0.0, running_cost),
        running_discounted_cost=where(0.0, running_discounted_cost),
        episode_return=where(running_return, info["episode_return"]),
        episode_cost=where(running_cost, info["episode_cost"]),
        episode_discounted_cost=where(running_discounted_cost, info["episode_discounted_cost"]),
        episode_length=where(steps, info["episode_length"]),
    )
    return nxt.replace(
        pipeline_state=select(fresh.pipeline_state, nxt.pipeline_state),
        obs=select(fresh.obs, nxt.obs),
        metrics=select(fresh.metrics, nxt.metrics),
        done=done,
        info=new_info,
    )

  def stagger(self, state: State, rng: jax.Array) -> State:
    """Shortens the running (first) episode's time limit by a uniform number of steps in
    [0, episode_length); a shortened episode ends with episode_full = 0. Per env: vmap it."""
    offset = jax.random.randint(rng, (), 0, self.episode_length)
    return state.replace(info=dict(state.info, time_limit=jnp.asarray(self.episode_length - offset, jnp.int32)))
