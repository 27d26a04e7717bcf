"""Shared helpers of the planar speed-task tests: one XLA compile per task and setting for the session.

Compiling is most of these tests' time: per task ~35 s of CPU for the wrapped step (RK4: the step runs
four MJX `forward`s per substep; the auto-reset inside it only kinematics, see
`SafeMjxEnv.pipeline_init`) and ~12 s for the wrapped reset. So both test
files share `compiled(...)` (keyed by task and overrides, one batch size for everything), and
`CompiledEnv.reset` gets the wrapper's reset state out of the compiled *step* instead of compiling the
reset too: a step from a template state whose episode is at its last step ends it by truncation and
returns `env.reset(key)`'s state, which is exactly what `SafeEpisodeWrapper.reset` returns apart from
the step's own outputs (done, reward, cost, episode statistics), set here to reset's values.
`test_envs_planar.py::test_reset_through_the_step_equals_reset` checks that against the real
`jit(vmap(env.reset))`, for swimmer by default and every task under `-m slow`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import envs_mjx
from envs_mjx.wrappers import EPISODE_STAT_KEYS

PLANAR_TASKS = ("hopper-speed", "halfcheetah-speed", "walker2d-speed", "swimmer-speed")
GYM_IDS = {"hopper-speed": "Hopper-v5", "halfcheetah-speed": "HalfCheetah-v5", "walker2d-speed": "Walker2d-v5",
           "swimmer-speed": "Swimmer-v5"}
BATCH = 8  # every compiled call uses this leading dimension, so nothing recompiles for a new shape
KEY_SPEC = jax.ShapeDtypeStruct((BATCH, 2), jnp.uint32)


@dataclasses.dataclass(frozen=True)
class CompiledEnv:
  env: Any  # the wrapped env (envs_mjx.make)
  step: Any  # compiled vmap(env.step): (State, float32 actions (BATCH, nu)) -> State
  template: Any  # a State of reset's structure, zeros but for the fields that make the next step a reset

  @property
  def raw(self):
    return self.env.unwrapped

  def reset(self, keys: jax.Array):
    """vmap(env.reset)(keys), through the compiled step (see the module docstring)."""
    zero = jnp.zeros((BATCH,), jnp.float32)
    state = self.template.replace(info=dict(self.template.info, reset_key=keys))
    fresh = self.step(state, jnp.zeros((BATCH, self.env.action_size), jnp.float32))
    info = dict(fresh.info, cost=zero, truncation=zero, final_obs=fresh.obs)
    info.update({key: jnp.zeros_like(info[key]) for key in EPISODE_STAT_KEYS})
    return fresh.replace(reward=zero, done=zero, info=info)


@functools.cache
def compiled(name: str, **overrides) -> CompiledEnv:
  env = envs_mjx.make(name, **overrides)
  step = jax.jit(jax.vmap(env.step))
  shapes = jax.eval_shape(jax.vmap(env.reset), KEY_SPEC)  # traces, does not compile
  template = jax.tree.map(lambda leaf: jnp.zeros(leaf.shape, leaf.dtype), shapes)
  last_step = jnp.full((BATCH,), env.episode_length - 1, jnp.int32)
  template = template.replace(info=dict(template.info, steps=last_step,
                                        time_limit=jnp.full((BATCH,), env.episode_length, jnp.int32)))
  actions = jax.ShapeDtypeStruct((BATCH, env.action_size), jnp.float32)
  return CompiledEnv(env=env, step=step.lower(template, actions).compile(), template=template)


def keys(seed: int, n: int = BATCH) -> jax.Array:
  return jax.random.split(jax.random.PRNGKey(seed), n)


def random_actions(seed: int, action_size: int, n: int = BATCH, scale: float = 1.0) -> np.ndarray:
  return (scale * np.random.default_rng(seed).uniform(-1.0, 1.0, (n, action_size))).astype(np.float32)


def place(state, qpos, qvel):
  """`state` with the robots at (qpos, qvel), each (BATCH, n); `step` recomputes everything else from them.

  Avoids compiling `init_state` separately: MJX's step starts with a full `forward` from (qpos, qvel, ctrl),
  so derived fields left over from reset do not leak into the step. `obs` is left stale on purpose.
  """
  pipeline_state = state.pipeline_state.replace(qpos=jnp.asarray(qpos, jnp.float32),
                                                qvel=jnp.asarray(qvel, jnp.float32))
  return state.replace(pipeline_state=pipeline_state)


def to_numpy(tree):
  return jax.tree.map(np.asarray, tree)
