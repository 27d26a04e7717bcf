"""A sweep's files: results.csv.gz (one row per run x iteration, a gzip'd CSV), summary.csv (one per run),
curves.png; and `open_results`, which every reader of the per-iteration table goes through."""

from __future__ import annotations

import csv
import gzip
import io
import os
from typing import IO, Any, Mapping, Sequence

import numpy as np

from focops_jax import metadata, names
from focops_jax.config import TRACED_FIELDS, TrainConfig
from focops_jax.outputs import csv_number
from focops_jax.stats import last_episodes_mean, running_last_episodes_mean

RESULTS = "results.csv.gz"
LEGACY_RESULTS = "results.csv"  # what versions before the gzip wrote, still read
# gzip's default level: rewritten after every chunk, and level 9 takes ~3x as long for <1% smaller files.
COMPRESS_LEVEL = 6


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
  """One row per run x iteration; every traced hyperparameter in its own column; gzip'd (`path`: a sweep's
  `RESULTS`), the same rows giving the same bytes. `metrics`: name -> [runs, iterations], or a list of such
  blocks of consecutive runs whose iteration counts may differ (a sweep in progress: the finished groups,
  then the current one so far); runs past `points` (padding) are left out."""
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
  metadata.write_atomic(path, gzip_bytes(buffer.getvalue()))


def gzip_bytes(text: str) -> bytes:
  """`text` as gzip'd UTF-8 with no time or file name in the header, so equal texts give equal bytes (a
  resumed sweep's files byte-identical to an uninterrupted one's)."""
  buffer = io.BytesIO()  # no name: the header's name field stays empty
  with gzip.GzipFile(fileobj=buffer, mode="wb", compresslevel=COMPRESS_LEVEL, mtime=0) as f:
    f.write(text.encode("utf-8"))
  return buffer.getvalue()


def open_results(folder: str) -> IO[str]:
  """A sweep folder's per-iteration table as a text file for `csv.DictReader`: its `RESULTS`, or, in a folder
  that holds only the plain `LEGACY_RESULTS` (written by a version before the gzip), that. Where both are
  there (an older sweep resumed by this version), `RESULTS`: the resume rewrote every row into it."""
  path = os.path.join(folder, RESULTS)
  if os.path.exists(path):
    return gzip.open(path, "rt", encoding="utf-8", newline="")
  legacy = os.path.join(folder, LEGACY_RESULTS)
  if os.path.exists(legacy):
    return open(legacy, newline="")
  raise FileNotFoundError(f"{folder} holds no {RESULTS} (nor an older version's {LEGACY_RESULTS}): not a "
                          "sweep's folder, or one whose sweep has not finished a chunk yet")


def write_summary(path: str, config: TrainConfig, hparams: Sequence[Mapping[str, float]],
                  metrics: Mapping[str, np.ndarray], failures: Sequence[Mapping[str, Any]],
                  swept: Sequence[str]) -> None:
  """One row per run: the last-100-episode return and both costs, the final nu, and whether it stayed finite.
  The `swept` columns (the grid's axes and the seed) come first, beside the results; the other
  hyperparameters, the same in every row, after them."""
  rest = [name for name in TRACED_FIELDS if name not in swept]
  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["run", *swept, *[names.last100(n) for n in names.SUMMARIZED], "final_nu", "samples", "status",
                   "env", "algo", *rest])
  m = metrics
  status = {f["run"]: f"nonfinite at iteration {f['iteration']}: {'+'.join(f['quantities'])}"
            for f in failures}
  for run in range(m["samples"].shape[0]):
    episodes = m["episodes_finished"][run]
    writer.writerow([run, *[csv_number(hparams[run][n]) for n in swept],
                     *[csv_number(last_episodes_mean(m[n][run], episodes)) for n in names.SUMMARIZED],
                     csv_number(m["nu"][run, -1]), int(m["samples"][run, -1]), status.get(run, "ok"),
                     config.env, config.algo, *[csv_number(hparams[run][n]) for n in rest]])
  metadata.write_atomic(path, buffer.getvalue())


def plot_sweep(path: str, config: TrainConfig, points: Sequence[Mapping[str, Any]], metrics: Mapping[str, np.ndarray],
               threshold: float, threshold_is_discounted: bool) -> None:
  """Learning curves of summary.csv's statistics (return_last100 and the threshold's cost_*_last100 after
  each iteration): one line per grid point (mean over its seeds, band = min..max over them), b drawn."""
  from focops_jax.plotting import plot_sweep_curves

  cost_key = names.threshold_cost(threshold_is_discounted)
  groups: dict[str, list[int]] = {}
  for run, point in enumerate(points):
    label = ", ".join(f"{k}={v:g}" for k, v in point.items() if k not in ("seed", "eta")) or config.algo
    groups.setdefault(label, []).append(run)
  m = metrics
  running = {key: np.stack([running_last_episodes_mean(v, e) for v, e in zip(m[key], m["episodes_finished"])])
             for key in (names.RETURN_ITER_MEAN, cost_key)}
  series = {f"{label} ({len(runs)} seeds)": (running[names.RETURN_ITER_MEAN][runs], running[cost_key][runs])
            for label, runs in groups.items()}
  plot_sweep_curves(m["samples"][0], series, path, threshold=threshold,
                    statistics=(names.RETURN_LAST100, names.last100(cost_key)), title=f"{config.algo} on {config.env}")

