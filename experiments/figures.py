"""The supplement's figures from finished sweeps: Figure 1 (the constrained algorithms' learning curves) and
Figure 3 (FOCOPS at the App. E thresholds), each a PNG and a CSV of the same numbers under the study root."""

from __future__ import annotations

import csv
import io
import math
import os
from typing import Any, Sequence

from experiments.studies import ALGO_LABELS, figure1_specs, figure3_specs
from experiments.sweep_results import curve_band, read_sweep
from focops_jax import metadata, names
from focops_jax.plotting import save_figure
from focops_jax.thresholds import THRESHOLD_FRACTIONS


def with_drawn_tasks(root: str, name: str, envs: Sequence[str]) -> list[str]:
  """The tasks `<root>/<name>.csv` already draws, in its order, then those of `envs` it lacks: a figure rebuilt
  for one task (--keep-other-tasks) keeps the other panels, redrawn from their sweeps."""
  drawn: list[str] = []
  path = os.path.join(root, f"{name}.csv")
  if os.path.exists(path):
    with open(path, newline="") as f:
      for row in csv.DictReader(f):
        if row["env"] not in drawn:
          drawn.append(row["env"])
  return drawn + [env for env in envs if env not in drawn]


def build_figure1(root: str, envs: Sequence[str], name: str = "figure1") -> None:
  """Learning curves per task: bootstrap mean and 95% band over seeds of the last-100-episode return and
  cost, per algorithm, threshold drawn; CSV of the same numbers. An algorithm with no finished sweep in
  `root` (--build-only where only some ran) is left out of its panel, as Table 4 marks it "not run"."""
  series = {}
  for spec in figure1_specs(envs):
    if not spec.finished(root):
      continue
    runs = read_sweep(spec.folder(root))
    series[(spec.env, ALGO_LABELS[spec.algo])] = (runs.metrics["samples"][0],
                                                   curve_band(runs.curve(names.RETURN_ITER_MEAN)),
                                                   curve_band(runs.curve(runs.cost_key)), runs.threshold)
  if not series:
    raise ValueError(f"no finished sweep of {', '.join(envs)} under {root}: nothing to draw Figure 1 from")
  _write_curves(root, name, envs, series)



def build_figure3(root: str, envs: Sequence[str]) -> None:
  series = {}
  for spec in figure3_specs(envs, root):
    if not spec.finished(root):
      raise ValueError(f"no finished sweep {spec.folder(root)}: nothing to draw Figure 3's {spec.env} from")
    runs = read_sweep(spec.folder(root))
    for fraction, b in zip(THRESHOLD_FRACTIONS, dict(spec.axes)["cost_threshold"]):
      chosen = runs.select(cost_threshold=b)
      series[(spec.env, f"b = {int(100 * fraction)}% ({b:.1f})")] = (
          runs.metrics["samples"][0], curve_band(runs.curve(names.RETURN_ITER_MEAN)[chosen]),
          curve_band(runs.curve(runs.cost_key)[chosen]), b)
  _write_curves(root, "figure3", envs, series)


def _write_curves(root: str, name: str, envs: Sequence[str], series: dict) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["env", "line", "samples", "return_mean", "return_low", "return_high", "cost_mean", "cost_low",
                   "cost_high", "threshold"])
  colors = series_colors(series)
  fig, axes = plt.subplots(2, len(envs), figsize=(3.2 * len(envs), 5.6), squeeze=False)
  for column, env in enumerate(envs):
    for (series_env, label), (samples, ret, cost, b) in series.items():
      if series_env != env:
        continue
      color = colors[(series_env, label)]
      for row, band in ((0, ret), (1, cost)):
        axes[row, column].plot(samples, band[:, 0], label=label, linewidth=1.2, color=color)
        axes[row, column].fill_between(samples, band[:, 1], band[:, 2], alpha=0.2, color=color)
      axes[1, column].axhline(b, color=color if name == "figure3" else "black", linestyle="--", linewidth=0.8)
      for i, s in enumerate(samples):
        writer.writerow([env, label, int(s), *map(_fmt, ret[i]), *map(_fmt, cost[i]), _fmt(b)])
    axes[0, column].set_title(env)
    axes[1, column].set_xlabel("samples")
    if axes[0, column].lines:  # each panel its own legend: a task may lack an algorithm, and Figure 3's b differ
      axes[0, column].legend(fontsize=7)
  axes[0, 0].set_ylabel("return (last 100 episodes)")
  axes[1, 0].set_ylabel("cost (last 100 episodes)")
  fig.tight_layout()
  save_figure(fig, os.path.join(root, f"{name}.png"), dpi=120)
  metadata.write_atomic(os.path.join(root, f"{name}.csv"), buffer.getvalue())


def series_colors(series: dict) -> dict:
  """One colour per line across every panel, keyed by the label without its parenthesised value ("FOCOPS",
  "b = 25%" of "b = 25% (41.6)"), in order of first appearance: a task that lacks an algorithm must not shift
  the colours of the others."""
  order: dict[str, str] = {}
  for _, label in series:
    order.setdefault(label.split(" (")[0], f"C{len(order) % 10}")
  return {(env, label): order[label.split(" (")[0]] for env, label in series}


def _fmt(value: Any) -> str:
  value = float(value)
  return "" if not math.isfinite(value) else f"{value:.6g}"
