"""PPO-Lagrangian's update rule (supplement D.1, Eq. (28)): the nu step, then PPO's clipped epochs on the
Lagrangian advantage A - nu A_C.

Eq. (28) adds nu (J_C(pi_theta) - b) to the clipped objective (the sign for a cost to be kept low is
-nu); the policy's maximisation step uses the same sample estimate as FOCOPS's (12), the advantage
A - nu A_C inside the clipped surrogate. OmniSafe's PPOLag and safety-starter-agents' objective penalty
divide that objective by (1 + nu); the paper does not, and FOCOPS's own objective does not, so neither do
we (with Adam the scale mostly cancels; the clip ratio and the grad-norm clip see the unscaled values).
The minimisation step is gradient descent on the same objective in nu, once per iteration before the
epochs as FOCOPS's: nu <- clip(nu + nu_lr (J_C-hat - b), 0, nu_max) (Table 3: 0.01, nu_max 1).
"""

from __future__ import annotations

import jax

from focops_jax.algos import ppo
from focops_jax.algos.base import UpdateFn, lagrangian_update
from focops_jax.batch import Batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks
from focops_jax.state import AgentState


def make_update(cfg: TrainConfig, networks: Networks) -> UpdateFn:
  def policy_step(agent: AgentState, batch: Batch, nu: jax.Array, hp: HParams, lr_scale: jax.Array,
                  key: jax.Array) -> tuple[AgentState, dict[str, jax.Array]]:
    return ppo.clipped_update(agent, batch, key, nu, cfg=cfg, networks=networks, hp=hp, lr_scale=lr_scale)

  return lagrangian_update(policy_step)
