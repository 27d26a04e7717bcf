"""A sweep's files: results.csv (one row per run x iteration), summary.csv (one per run), curves.png."""

from __future__ import annotations

import csv
import io
from typing import Any, Mapping, Sequence

import numpy as np

from focops_jax import metadata
from focops_jax.config import TRACED_FIELDS, TrainConfig, cost_statistic
from focops_jax.outputs import csv_number
from focops_jax.stats import last_episodes_mean


def hparam_rows(base: Any, points: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
  """Every traced hyperparameter of each run: the base HParams' (float32 scalars, written by `csv_number` as
  the decimals they hold), with the point's values (as given) over it."""
  rows = []
  for point in points:
    row = {name: np.asarray(getattr(base, name))[()] for name in TRACED_FIELDS}
    row.update({k: float(v) for k, v in point.items()})
    row["seed"] = int(point["seed"])
    rows.append(row)
  return rows


def write_tidy_csv(path: str, config: TrainConfig, points, hparams,
                   metrics: Mapping[str, np.ndarray] | Sequence[Mapping[str, np.ndarray]]) -> None:
  """One row per run x iteration; every traced hyperparameter in its own column. `metrics`: name ->
  [runs, iterations], or a list of such blocks of consecutive runs whose iteration counts may differ (a
  sweep in progress: the finished groups, then the current one so far); runs past `points` (padding) are
  left out."""
  blocks = [metrics] if isinstance(metrics, Mapping) else list(metrics)
  metric_names = ["samples"] + sorted(k for k in blocks[0] if k != "samples")
  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["run", "env", "algo"] + list(TRACED_FIELDS) + ["iteration"] + metric_names)
  run = 0
  for block in blocks:
    num_runs, num_iterations = block["samples"].shape
    for index in range(min(num_runs, len(points) - run)):
      head = [run, config.env, config.algo] + [csv_number(hparams[run][name]) for name in TRACED_FIELDS]
      for it in range(num_iterations):
        writer.writerow(head + [it + 1] + [csv_number(block[name][index, it]) for name in metric_names])
      run += 1
  metadata.write_atomic(path, buffer.getvalue())


def write_summary(path: str, config: TrainConfig, hparams: Sequence[Mapping[str, float]],
                  metrics: Mapping[str, np.ndarray], failures: Sequence[Mapping[str, Any]],
                  threshold_is_discounted: bool, swept: Sequence[str]) -> None:
  """One row per run: the last-100-episode return and cost, the final nu, and whether it stayed finite. The
  `swept` columns (the grid's axes and the seed) come first, beside the results; the other hyperparameters,
  the same in every row, after them."""
  cost_key = cost_statistic(threshold_is_discounted, "episode_")
  rest = [name for name in TRACED_FIELDS if name not in swept]
  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["run", *swept, "last100_return", "last100_cost", "final_nu", "samples", "status", "env", "algo",
                   *rest])
  m = metrics
  status = {f["run"]: f"nonfinite at iteration {f['iteration']}: {'+'.join(f['quantities'])}"
            for f in failures}
  for run in range(m["samples"].shape[0]):
    episodes = m["episodes_finished"][run]
    writer.writerow([run, *[csv_number(hparams[run][n]) for n in swept],
                     csv_number(last_episodes_mean(m["episode_return"][run], episodes)),
                     csv_number(last_episodes_mean(m[cost_key][run], episodes)),
                     csv_number(m["nu"][run, -1]), int(m["samples"][run, -1]), status.get(run, "ok"),
                     config.env, config.algo, *[csv_number(hparams[run][n]) for n in rest]])
  metadata.write_atomic(path, buffer.getvalue())


def plot_sweep(path: str, config: TrainConfig, points: Sequence[Mapping[str, Any]], metrics: Mapping[str, np.ndarray],
               threshold: float, threshold_is_discounted: bool) -> None:
  """Learning curves: one line per grid point (mean over its seeds, band = min..max), threshold drawn."""
  from focops_jax.plotting import plot_sweep_curves

  cost_key = cost_statistic(threshold_is_discounted, "episode_")
  groups: dict[str, list[int]] = {}
  for run, point in enumerate(points):
    label = ", ".join(f"{k}={v:g}" for k, v in point.items() if k not in ("seed", "eta")) or config.algo
    groups.setdefault(label, []).append(run)
  m = metrics
  series = {f"{label} ({len(runs)} seeds)": (m["episode_return"][runs], m[cost_key][runs])
            for label, runs in groups.items()}
  plot_sweep_curves(m["samples"][0], series, path, threshold=threshold,
                    cost_label=cost_key.replace("_", " "), title=f"{config.algo} on {config.env}")

