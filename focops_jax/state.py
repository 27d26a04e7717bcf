"""The pytrees a training run carries from iteration to iteration."""

from __future__ import annotations

from typing import Any

import chex
import jax
import numpy as np
import optax
from flax import struct

from focops_jax.normalization import RunningStats


class AgentState(struct.PyTreeNode):
  """What an update rule reads and writes: the three networks, their Adam states, nu, and CPO's J_C."""

  policy_params: chex.ArrayTree
  value_params: chex.ArrayTree
  cost_value_params: chex.ArrayTree
  policy_opt_state: optax.OptState
  value_opt_state: optax.OptState
  cost_value_opt_state: optax.OptState
  nu: jax.Array
  # CPO's J_C carried across batches that finish no episode: the last J_C-hat plus the linear model's
  # predicted change of each step since. Finite defaults (no NaN sentinel), so a non-finite check of the
  # state stays meaningful; `cost_estimate_known` is False until a batch has finished an episode.
  carried_cost_estimate: jax.Array = np.float32(0.0)
  cost_estimate_known: jax.Array = np.bool_(False)


class Guard(struct.PyTreeNode):
  """The non-finite guard's verdict (see `focops_jax.train.NONFINITE_QUANTITIES`)."""

  nonfinite: jax.Array         # int32 bit mask of the quantities that turned NaN/Inf; 0 while healthy
  failed_iteration: jax.Array  # int32: the (1-based) iteration whose results were non-finite; 0 while healthy


class TrainState(struct.PyTreeNode):
  agent: AgentState
  obs_stats: RunningStats
  env_state: Any      # batched env state, leaves [num_envs, ...]
  key: jax.Array
  iteration: jax.Array  # int32: iterations done so far (drives the lr schedule); stops at a failure
  guard: Guard        # once it flags a failure the run is frozen at its last finite state
  # jc_estimator "discounted_steps": the mean discounted length sum_{t<L} gamma_C^t of the latest batch's
  # finished episodes, carried over batches in which none finished (starts at a time-limit episode's).
  discounted_length: jax.Array = np.float32(0.0)
