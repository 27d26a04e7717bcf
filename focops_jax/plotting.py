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
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  tmp = os.path.join(folder, ".tmp-" + os.path.basename(path))
  fig.savefig(tmp, dpi=110, format=os.path.splitext(path)[1].lstrip(".") or "png")
  plt.close(fig)
  os.replace(tmp, path)
