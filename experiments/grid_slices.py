"""A study's one-setting sweep read out of a finished grid that already ran it, instead of trained again.

Figure 1 (and Table 4, which plays its policies) runs each algorithm at Table 3's settings over 10 seeds;
Tables 5-8's grids hold those very runs (FOCOPS at Table 5's lambda = 1.5 and Table 6's nu_max = 2, PPO-L at
Table 7's nu_max = 1, TRPO-L at Table 8's nu_max = 2). Where such a grid finished in the same root with the
same identity at that point (every config field, the physics model, the samples, the seeds) and kept its
final policies, `find_grid` finds it and `write_slice` writes the sweep from the grid's files: its
per-iteration rows (the values as the grid wrote them, runs renumbered), summary.csv, curves.png and
policies, and a sweep.json that names the grid, the point and the grid's runs (`derived_from`) and counts
no wall time of its own (the grid's sweep.json counts it). The runs came from a wider vmapped program: the
same seeds and settings, not bit-identical to a 10-run program's (XLA reduces over another batch shape),
the same in distribution.
"""

from __future__ import annotations

import csv
import dataclasses
import gzip
import io
import os
from typing import Any, Sequence

import numpy as np

from experiments.sweep_results import read_json, same_value
from focops_jax import metadata, outputs, sweep_files


@dataclasses.dataclass(frozen=True)
class GridSlice:
  folder: str                  # the grid's sweep folder
  point: dict[str, float]      # the grid point: the sweep's value on each of the grid's axes
  runs: tuple[int, ...]        # the grid's runs of that point, in the sweep's seed order

  def label(self) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in self.point.items())


def find_grid(root: str, config: Any, seeds: Sequence[int], identity: dict[str, Any]) -> GridSlice | None:
  """The first finished grid under `root`/sweeps (by folder name) whose runs at `config`'s values of its axes
  are the sweep of `identity` (`sweep_identity(config, {}, seeds)`, as JSON) and whose policies of those runs
  are kept; None if there is none. A grid whose own recorded identity no longer matches the code's (another
  physics model since, say) does not count."""
  from focops_jax import checkpoint, grid, saved_policy
  from focops_jax.sweep import recorded_sweep_identity

  sweeps = os.path.join(root, "sweeps")
  if not os.path.isdir(sweeps):
    return None
  for name in sorted(os.listdir(sweeps)):
    folder = os.path.join(sweeps, name)
    path = os.path.join(folder, "sweep.json")
    if not os.path.exists(path):
      continue
    manifest = read_json(path)
    axes = {k: [float(v) for v in values] for k, values in (manifest.get("axes") or {}).items()}
    fields = manifest.get("config") or {}
    if not axes or "identity" not in manifest or (fields.get("env"), fields.get("algo")) != (config.env, config.algo):
      continue
    if any(getattr(config, k, None) is None for k in axes):
      continue  # the config leaves an axis unset (Figure 3's cost_threshold under Figure 1's own b): not a point
    point = {k: float(getattr(config, k)) for k in axes}
    grid_seeds = [int(s) for s in manifest["seeds"]]
    if not all(any(same_value(point[k], v) for v in values) for k, values in axes.items()) or \
        not set(seeds) <= set(grid_seeds):
      continue
    try:
      base = saved_policy.config_from_json(fields, path)
      at_point = base.replace(**point)
    except (TypeError, ValueError):
      continue
    if not checkpoint.same_identity(manifest["identity"], recorded_sweep_identity(base, axes, grid_seeds)):
      continue  # the grid is of another model or identity than today's code gives its config
    if not checkpoint.same_identity(recorded_sweep_identity(at_point, {}, seeds), identity):
      continue
    points = grid.cartesian(axes, grid_seeds)  # the grid's run order, as its policies files stack them
    by_seed = {int(p["seed"]): run for run, p in enumerate(points)
               if all(same_value(float(p[k]), point[k]) for k in axes)}
    runs = tuple(by_seed[int(s)] for s in seeds)
    per_group = int(manifest["runs_per_group"])
    if all(os.path.exists(saved_policy.group_file(folder, run, per_group)) for run in runs):
      return GridSlice(folder, point, runs)
  return None


def write_slice(source: GridSlice, folder: str, config: Any, seeds: Sequence[int], identity: dict[str, Any]) -> None:
  """Write the sweep of `config` over `seeds` into `folder` from `source`'s runs; sweep.json last (a
  finished sweep's mark), so a crash part way leaves a folder the next attempt writes again."""
  from focops_jax import envs, saved_policy
  from focops_jax.config import TRACED_FIELDS

  grid_manifest = read_json(os.path.join(source.folder, "sweep.json"))
  renumber = {run: i for i, run in enumerate(source.runs)}
  with sweep_files.open_results(source.folder) as f:
    reader = csv.reader(f)
    header = next(reader)
    rows = [[str(renumber[int(row[0])]), *row[1:]] for row in reader if int(row[0]) in renumber]
  buffer = io.StringIO()
  csv.writer(buffer).writerows([header, *rows])
  metadata.write_atomic(os.path.join(folder, sweep_files.RESULTS),
                        gzip.compress(buffer.getvalue().encode("utf-8"), sweep_files.COMPRESS_LEVEL, mtime=0))

  # The per-run arrays the sweep's own writers take, from those rows: run, env, algo, the hyperparameters,
  # iteration, the metrics (a name may be both: policy_lr is a hyperparameter and its annealed value).
  at = header.index("iteration")
  hparam_columns = {name: i for i, name in enumerate(header[:at]) if name in TRACED_FIELDS}
  metric_columns = {name: at + 1 + i for i, name in enumerate(header[at + 1:])}
  iterations = max(int(row[at]) for row in rows)
  metrics = {name: np.full((len(source.runs), iterations), np.nan) for name in metric_columns}
  hparams: list[dict[str, float]] = [{} for _ in source.runs]
  for row in rows:
    run, iteration = int(row[0]), int(row[at]) - 1
    for name, i in metric_columns.items():
      metrics[name][run, iteration] = float(row[i])
    hparams[run] = {name: float(row[i]) for name, i in hparam_columns.items()}
    hparams[run]["seed"] = int(row[hparam_columns["seed"]])
  # float32, as the sweep's arrays were: the summary's statistics then come out as the grid's own.
  metrics = {name: values.astype(np.int64 if name == "samples" else np.float32) for name, values in metrics.items()}
  failures = [{**f, "run": renumber[f["run"]]} for f in grid_manifest.get("failures", []) if f["run"] in renumber]
  sweep_files.write_summary(os.path.join(folder, "summary.csv"), config, hparams, metrics, failures, swept=["seed"])
  discounted = bool(envs.make_env(config.env, cost_mode=config.cost_mode).threshold_is_discounted)
  sweep_files.plot_sweep(os.path.join(folder, "curves.png"), config, [{"seed": int(s)} for s in seeds], metrics,
                         hparams[0]["cost_threshold"], discounted)

  per_group = int(grid_manifest["runs_per_group"])
  stacked: dict[str, list[np.ndarray]] = {}
  for run in source.runs:
    with np.load(saved_policy.group_file(source.folder, run, per_group)) as npz:
      for name in npz.files:
        stacked.setdefault(name, []).append(np.asarray(npz[name][run % per_group]))
  policies = io.BytesIO()
  np.savez(policies, **{name: np.stack(values) for name, values in stacked.items()})
  metadata.write_atomic(saved_policy.group_file(folder, 0, len(source.runs)), policies.getvalue())

  grid_runs = int(grid_manifest["num_runs"])
  outputs.write_json(os.path.join(folder, "sweep.json"), {
      **grid_manifest, "config": {**grid_manifest["config"], **source.point}, "axes": {},
      "seeds": [int(s) for s in seeds], "num_runs": len(source.runs), "runs_per_group": len(source.runs),
      "wall_s": 0.0, "compile_s": 0.0, "wall_s_all_segments": 0.0,
      "total_samples_all_runs": int(grid_manifest["total_samples_all_runs"]) // grid_runs * len(source.runs),
      "resumed_from_step": None, "failures": failures, "identity": identity,
      "derived_from": {"sweep": os.path.basename(os.path.normpath(source.folder)), "point": source.point,
                       "runs": list(source.runs)}})
