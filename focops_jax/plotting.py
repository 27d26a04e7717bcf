"""Learning-curve plots: return and cost against samples, the cost threshold drawn; every curve named as in
the run's files (focops_jax/names.py)."""

from __future__ import annotations

import os
from typing import Mapping

import numpy as np

from focops_jax import names
from focops_jax.stats import running_last_episodes_mean


def plot_learning_curves(metrics: Mapping[str, np.ndarray], path: str, *, threshold: float | None = None,
                         cost_key: str = names.COST_DISCOUNTED_ITER_MEAN, title: str = "") -> None:
  """A run's return and cost (`cost_key`, the threshold's) against samples: each iteration's mean (thin, as
  metrics.csv) and the last-100-episode mean after it (bold, as the console; its last point is summary.json's)."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  samples = np.asarray(metrics["samples"], dtype=np.float64)
  episodes = np.asarray(metrics["episodes_finished"])
  fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
  for ax, key in zip(axes, (names.RETURN_ITER_MEAN, cost_key)):
    values = np.asarray(metrics[key], dtype=np.float64)
    finished = episodes > 0
    (line,) = ax.plot(samples[finished], values[finished], lw=0.8, alpha=0.45, label=names.legend(key))
    running = running_last_episodes_mean(values, episodes)
    ok = np.isfinite(running)
    ax.plot(samples[ok], running[ok], lw=1.8, color=line.get_color(), label=names.legend(names.last100(key)))
    ax.set_xlabel("samples")
    ax.set_ylabel(names.axis_label(key))
    ax.grid(alpha=0.3)
  _threshold_line(axes[1], threshold)
  for ax in axes:
    ax.legend(loc="best", fontsize=7)
  if title:
    fig.suptitle(title)
  save_figure(fig, path)


def plot_sweep_curves(samples: np.ndarray, groups: Mapping[str, tuple[np.ndarray, np.ndarray]], path: str, *,
                      threshold: float | None = None,
                      statistics: tuple[str, str] = (names.RETURN_LAST100, "cost_discounted_last100"),
                      title: str = "") -> None:
  """Mean over seeds with a shaded band (min..max over seeds) per group; `groups` maps a label to
  (returns [seeds, iterations], costs [seeds, iterations]) of the two `statistics`, NaN where no episode
  had ended."""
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
  for ax, name in zip(axes, statistics):
    ax.set_ylabel(f"{name}: {names.axis_label(name)}\n(line: mean over seeds, band: min..max over seeds)",
                  fontsize=8)
    ax.set_xlabel("samples")
    ax.grid(alpha=0.3)
  _threshold_line(axes[1], threshold)
  axes[1].legend(loc="best", fontsize=8)
  if title:
    fig.suptitle(title)
  save_figure(fig, path, image_format="png")


def _threshold_line(ax, threshold: float | None) -> None:
  if threshold is not None and np.isfinite(threshold):
    ax.axhline(threshold, color="tab:red", ls="--", lw=1.2, label=f"threshold b = {threshold:g}")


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
