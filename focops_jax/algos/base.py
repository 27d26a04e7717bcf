"""What an update rule is: a pure function the trainer calls once per iteration.

    update(agent, batch, constraint, hp, lr_scale, key) -> (agent, metrics)

`batch` is `focops_jax.batch.Batch` (standardised advantages, value targets, pi_theta_k's statistics),
`constraint` the iteration's J_C-hat, `lr_scale` the schedule's factor for this iteration. `metrics`
maps names to scalars; the trainer adds rollout and episode metrics. The shared pieces an update builds
from: `critics.critic_steps`, `optim.gradient_step`, `epochs.run_epochs`, `lagrange.update_multiplier`;
`lagrangian_update` wraps the policy step of the three Lagrangian rules (FOCOPS, PPO-L, TRPO-L) in the nu step.
"""

from __future__ import annotations

from typing import Protocol

import jax
from flax import struct

from focops_jax import lagrange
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


class LagrangianStepFn(Protocol):
  """The part of a Lagrangian rule after the nu step: the policy (and critic) step under this iteration's nu."""

  def __call__(self, agent: AgentState, batch: Batch, nu: jax.Array, hp: HParams, lr_scale: jax.Array,
               key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    ...


def step_multiplier(nu: jax.Array, constraint: ConstraintEstimate, hp: HParams) -> jax.Array:
  """This iteration's nu: one projected step from the batch's J_C-hat (`lagrange.update_multiplier`), left
  unchanged where the batch gave none."""
  return lagrange.update_multiplier(nu, constraint.cost_estimate, constraint.known, hp.cost_threshold, hp.nu_lr,
                                    hp.nu_max)


def lagrangian_update(step: LagrangianStepFn) -> UpdateFn:
  """The update rule shared by FOCOPS, PPO-L and TRPO-L: nu stepped once per iteration, before the policy
  step (Algorithm 2's order), the step run under the new nu, the new nu stored and reported as `nu` (the first
  metric, then the step's)."""

  def update(agent: AgentState, batch: Batch, constraint: ConstraintEstimate, hp: HParams, lr_scale: jax.Array,
             key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    nu = step_multiplier(agent.nu, constraint, hp)
    agent, metrics = step(agent, batch, nu, hp, lr_scale, key)
    return agent.replace(nu=nu), {"nu": nu, **metrics}

  return update
