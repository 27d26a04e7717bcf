"""Update rules, one module each; everything else (rollout, GAE, normalisation, networks, metrics) is shared.

An algorithm module exposes `make_update(cfg, networks) -> UpdateFn` (see `focops_jax.algos.base`).
"""

from __future__ import annotations

ALGORITHM_NAMES = ("focops",)


def make_update(cfg, networks):
  """The update rule of `cfg.algo`, built for `networks`."""
  if cfg.algo == "focops":
    from focops_jax.algos import focops
    return focops.make_update(cfg, networks)
  raise ValueError(f"unknown algo {cfg.algo!r}; known: {', '.join(ALGORITHM_NAMES)}")
