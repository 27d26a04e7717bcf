"""Learning-curve plots: return and cost against samples, the cost threshold drawn."""

from __future__ import annotations

import os
from typing import Mapping

import numpy as np


def plot_learning_curves(metrics: Mapping[str, np.ndarray], path: str, *, threshold: float | None = None,
                         cost_key: str = "episode_discounted_cost", title: str = "") -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  samples = np.asarray(metrics["samples"], dtype=np.float64)
  fig, (ax_return, ax_cost) = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
  for ax, key, label in ((ax_return, "episode_return", "episode return"), (ax_cost, cost_key, cost_key.replace("_", " "))):
    values = np.asarray(metrics[key], dtype=np.float64)
    finished = np.asarray(metrics.get("episodes_finished", np.ones_like(values))) > 0
    ax.plot(samples[finished], values[finished], lw=1.5)
    ax.set_xlabel("samples")
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
  if threshold is not None and np.isfinite(threshold):
    ax_cost.axhline(threshold, color="tab:red", ls="--", lw=1.2, label=f"threshold b = {threshold:g}")
    ax_cost.legend(loc="best")
  if title:
    fig.suptitle(title)
  save_figure(fig, path)


def plot_sweep_curves(samples: np.ndarray, groups: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str, *,
                      threshold: float | None = None, cost_label: str = "episode discounted cost",
                      title: str = "") -> None:
  """Mean over seeds with a shaded band (min..max over seeds) per group; `groups` maps a label to
  (returns [seeds, iterations], costs [seeds, iterations]), NaN where no episode ended."""
  import warnings

  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
  for label, series in groups.items():
    for ax, values in zip(axes, series):
      with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: no episode ended there
        mean, low, high = np.nanmean(values, 0), np.nanmin(values, 0), np.nanmax(values, 0)
      ok = np.isfinite(mean)
      (line,) = ax.plot(samples[ok], mean[ok], lw=1.5, label=label)
      ax.fill_between(samples[ok], low[ok], high[ok], color=line.get_color(), alpha=0.2, lw=0)
  axes[0].set_ylabel("episode return")
  axes[1].set_ylabel(cost_label)
  for ax in axes:
    ax.set_xlabel("samples")
    ax.grid(alpha=0.3)
  if threshold is not None and np.isfinite(threshold):
    axes[1].axhline(threshold, color="tab:red", ls="--", lw=1.2, label=f"threshold b = {threshold:g}")
  axes[1].legend(loc="best", fontsize=8)
  if title:
    fig.suptitle(title)
  save_figure(fig, path, image_format="png")


def save_figure(fig, path: str, *, dpi: int = 110, image_format: str | None = None) -> None:
  """Write `fig` atomically (a temp file in the same folder, then a rename) and close it; the format from
  the path's extension unless given."""
  import matplotlib.pyplot as plt

  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  tmp = os.path.join(folder, ".tmp-" + os.path.basename(path))
  fig.savefig(tmp, dpi=dpi, format=image_format or os.path.splitext(path)[1].lstrip(".") or "png")
  plt.close(fig)
  os.replace(tmp, path)
