"""Small statistics helpers for evaluation tables (pure NumPy, no JAX).

    mean, low, high = bootstrap_mean_ci(returns)   # 1000 resamples, normal 95% interval

Reused by `focops eval` and by the paper's Table 4 study (mean over seeds with an interval), and by the
`train` and `sweep` commands for the last-100-episode mean of per-iteration metrics.
"""

from __future__ import annotations

import math
import statistics
from typing import Callable, Mapping, Sequence

import numpy as np


def bootstrap_mean_ci(values: Sequence[float] | np.ndarray, num_bootstrap: int = 1000, seed: int = 0,
                      confidence: float = 0.95) -> tuple[float, float, float]:
  """(mean, low, high): the sample mean and a normal-approximation bootstrap interval around it,
  mean -/+ z * std(means of `num_bootstrap` resamples with replacement), z the normal quantile of
  `confidence` (1.96 for 0.95).

  Deterministic for a given `seed`. One value gives a zero-width interval. Any NaN/inf among the values
  gives (nan, nan, nan), as NumPy's mean would: the caller decides whether that is an error.
  """
  array = np.asarray(values, dtype=np.float64).reshape(-1)
  if array.size == 0:
    raise ValueError("bootstrap_mean_ci: needs at least one value")
  if not (isinstance(num_bootstrap, (int, np.integer)) and num_bootstrap >= 2):
    raise ValueError(f"bootstrap_mean_ci: num_bootstrap must be an integer >= 2, got {num_bootstrap!r}")
  if not 0.0 < confidence < 1.0:
    raise ValueError(f"bootstrap_mean_ci: confidence must be in (0, 1), got {confidence!r}")
  if not np.all(np.isfinite(array)):
    return float("nan"), float("nan"), float("nan")
  mean = float(np.mean(array))
  rng = np.random.default_rng(seed)
  indices = rng.integers(0, array.size, size=(int(num_bootstrap), array.size))
  return (mean, *normal_interval(mean, np.mean(array[indices], axis=1), confidence))


def normal_interval(point: float, draws: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
  """(low, high): point -/+ z * std(`draws`), the bootstrap draws of the statistic, z the normal quantile of
  `confidence` (1.96 for 0.95)."""
  spread = float(np.std(draws, ddof=1))
  z = statistics.NormalDist().inv_cdf(0.5 + confidence / 2.0)
  return point - z * spread, point + z * spread


def last_episodes_mean(values: np.ndarray, episodes: np.ndarray, count: int = 100) -> float:
  """Mean over (about) the last `count` finished episodes, from per-iteration means weighted by the
  number of episodes each iteration finished (the paper's "average of the last 100 episodes")."""
  values, episodes = np.asarray(values, np.float64), np.asarray(episodes, np.float64)
  total, weight = 0.0, 0.0
  for value, n in zip(values[::-1], episodes[::-1]):
    if n > 0 and math.isfinite(value):
      total += value * n
      weight += n
      if weight >= count:
        break
  return total / weight if weight > 0 else float("nan")


def running_last_episodes_mean(values: np.ndarray, episodes: np.ndarray, count: int = 100) -> np.ndarray:
  """For every iteration i, `last_episodes_mean` of iterations 0..i (the mean over the last (about)
  `count` episodes finished up to i), from prefix sums instead of a pass per iteration: the window is the
  shortest run of whole iterations ending at i whose episodes reach `count` (all of them if fewer)."""
  values, episodes = np.asarray(values, np.float64), np.asarray(episodes, np.float64)
  counted = (episodes > 0) & np.isfinite(values)
  weights = np.where(counted, episodes, 0.0)
  weight_sums = np.concatenate([[0.0], np.cumsum(weights)])
  value_sums = np.concatenate([[0.0], np.cumsum(np.where(counted, values * weights, 0.0))])
  ends = np.arange(1, len(values) + 1)
  # Window start: the last prefix whose weight leaves >= count episodes after it (0 when none does).
  starts = np.maximum(np.searchsorted(weight_sums, weight_sums[ends] - count, side="right") - 1, 0)
  window = weight_sums[ends] - weight_sums[starts]
  with np.errstate(invalid="ignore", divide="ignore"):
    return np.where(window > 0, (value_sums[ends] - value_sums[starts]) / window, np.nan)


def format_interval(stat: Mapping[str, float], fmt: str | Callable[[float], str] = ".1f",
                    missing: str | None = "—") -> str:
  """ "mean [low, high]" of a {"mean", "ci_low", "ci_high"} mapping, each number formatted by `fmt` (a format
  spec or a function); `missing` where the mean is not finite (None: format it all the same)."""
  if missing is not None and not math.isfinite(stat["mean"]):
    return missing
  show = fmt if callable(fmt) else (lambda x: format(x, fmt))
  return f"{show(stat['mean'])} [{show(stat['ci_low'])}, {show(stat['ci_high'])}]"
