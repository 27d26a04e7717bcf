"""One name per number (the table in docs/outputs.md): what each episode statistic of a run's files is.

Two statistics of the same episodes, never under one name:

- `*_iter_mean`: per iteration, the mean over the episodes that finished in that iteration's batch (NaN where
  none did): metrics.csv / metrics.json, a sweep's results.csv.gz, TensorBoard's `train/<name>` and W&B.
- `*_last100`: the mean over the last (about) 100 finished episodes so far, each iteration weighted by the
  episodes it finished (the paper's statistic): the console, summary.json, a sweep's progress and
  summary.csv.

A cost is `cost_discounted` (sum_t gamma_C^t c_t, the paper's speed tasks' bound) or `cost_undiscounted`
(sum_t c_t); `threshold_cost` names the one the env's threshold b is in (`env.threshold_is_discounted`).
"""

from __future__ import annotations

from typing import Mapping, TypeVar

RETURN_ITER_MEAN = "return_iter_mean"
COST_DISCOUNTED_ITER_MEAN = "cost_discounted_iter_mean"
COST_UNDISCOUNTED_ITER_MEAN = "cost_undiscounted_iter_mean"
LENGTH_ITER_MEAN = "length_iter_mean"
ITER_MEANS = (RETURN_ITER_MEAN, COST_DISCOUNTED_ITER_MEAN, COST_UNDISCOUNTED_ITER_MEAN, LENGTH_ITER_MEAN)
SUMMARIZED = ITER_MEANS[:3]  # summary.json's and summary.csv's *_last100: the return and both costs

ITER_SUFFIX, LAST100_SUFFIX = "_iter_mean", "_last100"
RETURN_LAST100 = "return_last100"
LAST100_MEANING = "mean over the last 100 finished episodes (docs/outputs.md)"
ITER_MEAN_MEANING = "mean over the episodes that finished in the iteration (docs/outputs.md)"
SPREAD_MEANING = "mean [min, max] over runs"   # a sweep's progress; eval's intervals are "[95% CI]"


def threshold_cost(threshold_is_discounted: bool) -> str:
  """The per-iteration cost in the unit of the env's threshold b."""
  return COST_DISCOUNTED_ITER_MEAN if threshold_is_discounted else COST_UNDISCOUNTED_ITER_MEAN


def last100(iter_mean: str) -> str:
  """`return_iter_mean` -> `return_last100`: the last-100-episode statistic of a per-iteration mean."""
  if not iter_mean.endswith(ITER_SUFFIX):
    raise ValueError(f"{iter_mean!r} is not a per-iteration mean (*{ITER_SUFFIX})")
  return iter_mean[:-len(ITER_SUFFIX)] + LAST100_SUFFIX


def legend(name: str) -> str:
  """`return_last100` -> "return_last100 (last 100 episodes)": a curve's name in a plot's legend."""
  meaning = "last 100 episodes" if name.endswith(LAST100_SUFFIX) else "episodes ended in the iteration"
  return f"{name} ({meaning})"


def axis_label(name: str) -> str:
  """What a statistic measures, for a plot's y axis: "episode cost, discounted" for `cost_discounted_*`."""
  quantity = name.split("_")[0]
  if quantity == "cost":
    return "episode cost, " + ("discounted" if name.startswith("cost_discounted") else "undiscounted")
  return f"episode {quantity}"


# The names of results written before these (committed sweeps under results/, old checkpoints' metrics):
# read back under the new ones. summary.csv's `last100_cost` was in the threshold's unit.
LEGACY = {"episode_return": RETURN_ITER_MEAN, "episode_discounted_cost": COST_DISCOUNTED_ITER_MEAN,
          "episode_cost": COST_UNDISCOUNTED_ITER_MEAN, "episode_length": LENGTH_ITER_MEAN,
          "last100_return": RETURN_LAST100}

V = TypeVar("V")


def current(columns: Mapping[str, V], threshold_is_discounted: bool | None = None) -> dict[str, V]:
  """`columns` under today's names (legacy ones renamed, the others kept); `threshold_is_discounted` says
  what an old summary.csv's `last100_cost` was."""
  legacy = dict(LEGACY)
  if threshold_is_discounted is not None:
    legacy["last100_cost"] = last100(threshold_cost(threshold_is_discounted))
  return {legacy.get(name, name): value for name, value in columns.items()}
