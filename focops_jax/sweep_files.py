"""A sweep's files: results.csv.gz (one row per run x iteration, a gzip'd CSV), summary.csv (one per run),
curves.png; and `open_results`, which every reader of the per-iteration table goes through."""

from __future__ import annotations

import csv
import gzip
import io
import os
import struct
import zlib
from typing import IO, Any, Mapping, Sequence

import numpy as np

from focops_jax import metadata, names
from focops_jax.config import TRACED_FIELDS, TrainConfig
from focops_jax.outputs import csv_number
from focops_jax.stats import last_episodes_mean, running_last_episodes_mean

RESULTS = "results.csv.gz"
LEGACY_RESULTS = "results.csv"  # what versions before the gzip wrote, still read
# gzip's default level: level 9 compresses ~3x slower for files <1% smaller.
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


class ResultsTable:
  """A sweep's `RESULTS` as it grows: one row per run x iteration, every traced hyperparameter in its own
  column, gzip'd, the file replaced (atomically) after each `extend` with every row so far.

  Rows go group by group and, within a group, iteration by iteration (all its runs' iteration 1, then 2, ...),
  so each chunk's rows are appended: only they are formatted and compressed (a rewrite of the whole table
  after every chunk grew with the square of the iterations, the GPU idle meanwhile: 154 s over a 100-run
  paper grid's 61 chunks on 2 CPU cores against 4.8 s appended, benchmarks/results_table.py). The same rows
  give the same bytes however they came in (deflate's output does not depend on how its input is split), so
  a resumed sweep's file is byte-identical to an uninterrupted one's; no time or file name in the header.
  """

  def __init__(self, path: str, config: TrainConfig, points: Sequence[Mapping[str, Any]],
               hparams: Sequence[Mapping[str, Any]]):
    self.path, self.config, self.points, self.hparams = path, config, points, hparams
    self._compressor = zlib.compressobj(COMPRESS_LEVEL, zlib.DEFLATED, -zlib.MAX_WBITS)  # raw deflate
    self._body: list[bytes] = []
    self._crc, self._size = 0, 0
    self._written: list[int] = []     # per group block: iterations in the table
    self._metric_names: list[str] | None = None

  def extend(self, blocks: Sequence[Mapping[str, np.ndarray]]) -> None:
    """`blocks`: name -> [runs, iterations] per group of consecutive runs (the finished groups, then the
    current one so far); adds the iterations not yet in the table and writes the file. Runs past `points`
    (padding) are left out. Only the last block in the table may grow (an earlier group is finished)."""
    if self._metric_names is None:
      self._metric_names = ["samples"] + sorted(k for k in blocks[0] if k != "samples")
      self._add(self._row_text([["run", "env", "algo", *TRACED_FIELDS, "iteration", *self._metric_names]]))
    first_run = 0
    for index, block in enumerate(blocks):
      num_runs, num_iterations = block["samples"].shape
      runs = range(first_run, min(first_run + num_runs, len(self.points)))
      have = self._written[index] if index < len(self._written) else 0
      if num_iterations > have:
        if index < len(self._written) - 1:
          raise ValueError(f"group {index} grew after a later group's rows were written")
        self._add(self._rows(block, runs, have, num_iterations))
        self._written[index:] = [num_iterations]
      first_run += num_runs
    metadata.write_atomic(self.path, self._gzip())

  def _rows(self, block: Mapping[str, np.ndarray], runs: range, start: int, stop: int) -> bytes:
    heads = [[run, self.config.env, self.config.algo, *[csv_number(self.hparams[run][name]) for name in TRACED_FIELDS]]
             for run in runs]
    columns = [block[name] for name in self._metric_names]
    return self._row_text([heads[i] + [it + 1] + [csv_number(column[i, it]) for column in columns]
                           for it in range(start, stop) for i in range(len(runs))])

  @staticmethod
  def _row_text(rows: Sequence[Sequence[Any]]) -> bytes:
    buffer = io.StringIO()
    csv.writer(buffer).writerows(rows)
    return buffer.getvalue().encode("utf-8")

  def _add(self, data: bytes) -> None:
    self._body.append(self._compressor.compress(data))
    self._crc, self._size = zlib.crc32(data, self._crc), self._size + len(data)

  def _gzip(self) -> bytes:
    """The stream so far, ended on a copy of the compressor (the table goes on growing), framed as gzip
    (RFC 1952: magic, deflate, no flags, mtime 0, OS unknown; CRC-32 and size at the end)."""
    header = b"\x1f\x8b\x08\x00" + struct.pack("<I", 0) + b"\x00\xff"
    tail = self._compressor.copy().flush()
    return b"".join([header, *self._body, tail, struct.pack("<II", self._crc, self._size & 0xFFFFFFFF)])


def write_tidy_csv(path: str, config: TrainConfig, points, hparams,
                   metrics: Mapping[str, np.ndarray] | Sequence[Mapping[str, np.ndarray]]) -> None:
  """The `ResultsTable` of `metrics` written at once: name -> [runs, iterations], or a list of such blocks of
  consecutive runs (groups) whose iteration counts may differ."""
  ResultsTable(path, config, points, hparams).extend([metrics] if isinstance(metrics, Mapping) else list(metrics))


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

