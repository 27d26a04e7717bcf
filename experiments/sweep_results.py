"""A finished sweep read back (`read_sweep` -> `SweepRuns`: per run its grid point and per-iteration metrics)
and the statistics the studies' builders share.

"Average of the last 100 episodes" (the paper's curves and tables): per run, the episode-weighted mean of
the last >= 100 finished episodes (`sweep.last_episodes_mean`); across seeds the bootstrap mean with a
normal 95% interval from 1000 resamples (`focops_jax.stats.bootstrap_mean_ci`).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from typing import Any

import numpy as np

from focops_jax import names, sweep_files
from focops_jax.stats import bootstrap_mean_ci, running_last_episodes_mean


def read_json(path: str) -> dict[str, Any]:
  with open(path) as f:
    return json.load(f)


@dataclasses.dataclass
class SweepRuns:
  """A finished sweep read back: per run its grid point and per-iteration metrics ([runs, iterations])."""

  folder: str
  points: list[dict[str, float]]
  metrics: dict[str, np.ndarray]
  threshold: float
  cost_key: str

  def last100(self, name: str) -> np.ndarray:
    """Per run: the last-100-episode mean of `name` at the end of training."""
    from focops_jax.sweep import last_episodes_mean

    return np.array([last_episodes_mean(v, e) for v, e in zip(self.metrics[name], self.metrics["episodes_finished"])])

  def curve(self, name: str) -> np.ndarray:
    """[runs, iterations]: the last-100-episode mean of `name` after each iteration (NaN before any)."""
    return np.stack([running_last_episodes_mean(v, e) for v, e in
                     zip(self.metrics[name], self.metrics["episodes_finished"])])

  def select(self, **point) -> np.ndarray:
    """Indices of the runs whose grid point has these values."""
    return np.array([i for i, p in enumerate(self.points)
                     if all(same_value(p.get(k), v) for k, v in point.items())], dtype=int)


def same_value(a: Any, b: Any) -> bool:
  """Whether two values of a hyperparameter are the same point. A run traces its hyperparameters as float32, so
  results.csv records float32(b) for an axis value b (a threshold of thresholds.json, say): equal to float32
  precision, not exactly."""
  if a is None:
    return False
  if math.isinf(a) or math.isinf(b):
    return a == b
  return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)


def read_sweep(folder: str) -> SweepRuns:
  from focops_jax import envs

  manifest = read_json(os.path.join(folder, "sweep.json"))
  config = manifest["config"]
  with sweep_files.open_results(folder) as f:
    rows = [names.current(row) for row in csv.DictReader(f)]  # committed sweeps keep their older names
  axes = list(manifest["axes"])
  runs = sorted({int(r["run"]) for r in rows})
  columns = [k for k in rows[0] if k not in ("run", "env", "algo", "iteration")]
  iterations = max(int(r["iteration"]) for r in rows)
  metrics = {k: np.full((len(runs), iterations), np.nan) for k in columns}
  points: list[dict[str, float]] = [{} for _ in runs]
  for r in rows:
    run, it = int(r["run"]), int(r["iteration"]) - 1
    for k in columns:
      metrics[k][run, it] = float(r[k])
    points[run] = {k: float(r[k]) for k in axes + ["seed"]}
  discounted = bool(envs.make_env(config["env"], cost_mode=config.get("cost_mode", "paper"))
                   .threshold_is_discounted)  # J_C-hat's unit, as training's
  threshold = float(rows[0]["cost_threshold"])
  return SweepRuns(folder=folder, points=points, metrics=metrics, threshold=threshold,
                   cost_key=names.threshold_cost(discounted))


# ---- statistics shared by the builders ----

def seed_statistic(values: np.ndarray) -> tuple[float, float, float]:
  """Bootstrap mean and normal 95% interval over seeds, ignoring seeds without a finished episode."""
  finite = _finite(values)
  return bootstrap_mean_ci(finite) if finite.size else (math.nan, math.nan, math.nan)


def _finite(values: np.ndarray) -> np.ndarray:
  """The seeds' values without those of seeds that finished no episode (NaN)."""
  array = np.asarray(values, np.float64)
  return array[np.isfinite(array)]


def curve_band(curves: np.ndarray) -> np.ndarray:
  """[iterations, 3]: bootstrap mean, low, high over seeds (rows of `curves`) at every iteration."""
  return np.array([seed_statistic(curves[:, i]) for i in range(curves.shape[1])])


def ratio_draws(numerator: np.ndarray, denominator: np.ndarray, num_bootstrap: int = 1000,
                seed: int = 0) -> tuple[float, np.ndarray]:
  """mean(numerator) / mean(denominator) over seeds (those with a finished episode), and `num_bootstrap`
  draws of it, each seed set resampled with replacement on its own (the two are independent runs)."""
  rng = np.random.default_rng(seed)
  parts = [_finite(numerator), _finite(denominator)]
  if not all(part.size for part in parts):
    return math.nan, np.full(num_bootstrap, math.nan)
  draws = [np.mean(v[rng.integers(0, v.size, size=(num_bootstrap, v.size))], axis=1) for v in parts]
  return float(np.mean(parts[0]) / np.mean(parts[1])), draws[0] / draws[1]
