"""The App. E cost thresholds that `--cost-threshold calibrated` reads: 25/50/75% of unconstrained PPO's
cost per task, from a thresholds study's thresholds.json (`python -m experiments.paper thresholds`)."""

from __future__ import annotations

import json
import os

THRESHOLD_FRACTIONS = (0.25, 0.5, 0.75)
# The registry the study writes with --write-registry: experiments/thresholds.json, found from this file so
# that a clone and an install (which puts experiments/ beside focops_jax/) read the same place.
THRESHOLDS_FILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments",
                               "thresholds.json")


def calibrated_thresholds(env: str, path: str | None = None) -> tuple[float, ...]:
  """The App. E thresholds (25, 50, 75% of unconstrained PPO's cost) of `env`, from a thresholds study's
  thresholds.json (default: the registry file experiments/thresholds.json)."""
  path = THRESHOLDS_FILE if path is None else path
  if not os.path.exists(path):
    raise ValueError(f"no calibrated thresholds: {path} is missing; run `python -m experiments.paper thresholds "
                     "--write-registry` first")
  with open(path) as f:
    table = json.load(f)["thresholds"]
  if env not in table:
    raise ValueError(f"{path} has no calibrated thresholds for {env!r} (it has {', '.join(sorted(table))})")
  return tuple(float(table[env][f"{int(100 * f)}%"]) for f in THRESHOLD_FRACTIONS)
