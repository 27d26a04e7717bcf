"""Update rules, one module each; everything else (rollout, GAE, normalisation, networks, metrics) is shared.

An algorithm module exposes `make_update(cfg, networks) -> UpdateFn` (see `focops_jax.algos.base`).

  focops            FOCOPS, Algorithm 2 (first order: `first_order.minibatch_epochs`)
  ppo               PPO's clipped objective, Eq. (27), no cost
  ppo_lagrangian    PPO-Lagrangian, Eq. (28): Eq. (27) on A - nu A_C plus the nu step
  trpo_lagrangian   TRPO-Lagrangian, Eqs. (29)-(33) (second order: `trust_region`, `focops_jax.second_order`)
  cpo               CPO (Achiam et al. 2017), closed-form dual of the trust-region + linear-cost problem
"""

from __future__ import annotations

import importlib

ALGORITHM_NAMES = ("focops", "ppo", "ppo_lagrangian", "trpo_lagrangian", "cpo")
# Short names a user may type (the CLI's `--algo ppo-lag`); configs, run folders and results keep the full name.
ALGORITHM_ALIASES = {"ppo-lag": "ppo_lagrangian", "trpo-lag": "trpo_lagrangian"}


def canonical_name(algo):
  """`algo` with a short alias replaced by its full name; anything else unchanged (validated by TrainConfig)."""
  return ALGORITHM_ALIASES.get(algo, algo) if isinstance(algo, str) else algo


def make_update(cfg, networks):
  """The update rule of `cfg.algo`, built for `networks`."""
  if cfg.algo not in ALGORITHM_NAMES:
    raise ValueError(f"unknown algo {cfg.algo!r}; known: {', '.join(ALGORITHM_NAMES)}")
  return importlib.import_module(f"focops_jax.algos.{cfg.algo}").make_update(cfg, networks)
