"""What an update rule is: a pure function the trainer calls once per iteration.

    update(agent, batch, constraint, hp, lr_scale, key) -> (agent, metrics)

`batch` is `focops_jax.batch.Batch` (standardised advantages, value targets, pi_theta_k's statistics),
`constraint` the iteration's J_C-hat, `lr_scale` the schedule's factor for this iteration. `metrics`
maps names to scalars; the trainer adds rollout and episode metrics. The shared pieces an update builds
from: `critics.critic_steps`, `optim.gradient_step`, `epochs.run_epochs`, `lagrange.update_multiplier`.
"""

from __future__ import annotations

from typing import Protocol

import jax
from flax import struct

from focops_jax.batch import Batch
from focops_jax.config import HParams
from focops_jax.state import AgentState


class ConstraintEstimate(struct.PyTreeNode):
  cost_estimate: jax.Array      # J_C-hat (`TrainConfig.jc_estimator`); NaN where not known
  known: jax.Array              # bool: the batch gave an estimate (finished_episodes: an episode ended in it)


class UpdateFn(Protocol):

  def __call__(self, agent: AgentState, batch: Batch, constraint: ConstraintEstimate, hp: HParams,
               lr_scale: jax.Array, key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    ...
