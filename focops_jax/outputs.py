"""A run's files on disk: resolved config, metrics (CSV + JSON), params. Every write is atomic."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import platform
from typing import Any, Mapping

import jax
import numpy as np

from focops_jax.metadata import device_name, git_commit, versions, write_atomic


def jsonable(value: Any, *, mappings: bool = True) -> Any:
  """`value` as JSON that compares equal after a round trip: inf/nan as strings ("inf" reads back through
  float(); JSON has neither), tuples as lists, numpy scalars as Python numbers, dataclasses as dicts of their
  fields, mapping keys as strings (checkpoint identities and metadata, provenance.json).

  `mappings=False` leaves every mapping as it is, contents included: `write_json`'s documents and the config
  fields of `run_manifest`, whose nested numbers json.dumps writes as NaN / Infinity (metrics.json's NaN
  columns, summary.json's NaN statistics, sweep.json's axes), which Python's json reads back as floats.
  """
  if dataclasses.is_dataclass(value) and not isinstance(value, type):
    return {f.name: jsonable(getattr(value, f.name), mappings=mappings) for f in dataclasses.fields(value)}
  if isinstance(value, Mapping):
    return {str(k): jsonable(v, mappings=mappings) for k, v in value.items()} if mappings else value
  if isinstance(value, (tuple, list)):
    return [jsonable(v, mappings=mappings) for v in value]
  if isinstance(value, np.generic):
    return jsonable(value.item(), mappings=mappings)
  if isinstance(value, float) and not math.isfinite(value):
    return str(value)
  return value


def run_manifest(config: Any, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
  """What a run directory must say about itself: resolved config, versions, commit, device."""
  fields = dataclasses.asdict(config) if dataclasses.is_dataclass(config) else dict(config)
  manifest = {
      "config": {k: jsonable(v, mappings=False) for k, v in fields.items()},
      "versions": versions(),
      "python": platform.python_version(),
      "commit": git_commit(),
      "device": device_name(),
      "backend": jax.default_backend(),
  }
  profile = physics_profile(fields)
  if profile is not None:
    manifest["physics_profile"] = profile
  manifest.update(extra or {})
  return manifest


def physics_profile(fields: Mapping[str, Any]) -> dict[str, Any] | None:
  """What the run's `physics` meant for its task in this code (integrator, eulerdamp, contacts, Newton caps),
  so a run records the model it trained on, not only the profile's name; None for non-MJX envs."""
  import envs_mjx

  env = fields.get("env")
  if env not in envs_mjx.names():
    return None
  task = envs_mjx.make_config(env, physics=fields.get("physics", "gym"))
  return {"name": task.physics, **task.physics_profile.describe(), "solver_iterations": task.solver_iterations,
          "ls_iterations": task.ls_iterations}


def physics_model_identity(config: Any) -> dict[str, Any]:
  """{"physics_model": the model `config.physics` names for its task in this code}, for a run's identity where
  that is not `gym` (whose model never changed): `fast` names whichever candidate passed the gate, so a
  checkpoint written before a task's `fast` changed is refused, not resumed on another model. {} for gym."""
  if config.physics == "gym":
    return {}
  return {"physics_model": physics_profile({"env": config.env, "physics": config.physics})}


def write_json(path: str, doc: Any) -> None:
  write_atomic(path, json.dumps(jsonable(doc, mappings=False), indent=1) + "\n")


def metrics_table(metrics: Mapping[str, Any]) -> tuple[list[str], np.ndarray]:
  """Per-iteration metrics (dict of arrays with a leading iteration axis) as columns + rows."""
  columns = sorted(k for k, v in metrics.items() if np.ndim(v) == 1)
  if "samples" in columns:  # samples first: it is the x axis of every curve
    columns.remove("samples")
    columns.insert(0, "samples")
  rows = np.stack([np.asarray(metrics[c], dtype=np.float64) for c in columns], axis=1)
  return columns, rows


def csv_number(value: Any) -> str:
  """A number as CSV text: integers (and whole floats) as integers; a float32 (a traced hyperparameter, a
  metric of the compiled program) as the shortest decimal that reads back to it, so 3e-4 is 0.0003 and 0.99
  is 0.99, not 0.00030000001 and 0.99000001; any other float (a statistic computed from float32 data, a
  value as typed) to 8 significant digits."""
  value = np.asarray(value)[()]
  if np.issubdtype(value.dtype, np.integer):
    return str(int(value))
  number = float(value)
  if number.is_integer() and abs(number) < 2**53:
    return str(int(number))
  return str(value) if value.dtype == np.float32 else f"{number:.8g}"


def write_metrics(run_dir: str, metrics: Mapping[str, Any]) -> None:
  columns, rows = metrics_table(metrics)
  values = [np.asarray(metrics[c]) for c in columns]  # each column in its own dtype, for `csv_number`
  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["iteration"] + columns)
  for i in range(len(rows)):
    writer.writerow([i + 1] + [csv_number(column[i]) for column in values])
  write_atomic(os.path.join(run_dir, "metrics.csv"), buffer.getvalue())
  write_json(os.path.join(run_dir, "metrics.json"), {c: rows[:, j].tolist() for j, c in enumerate(columns)})


def concat_metrics(chunks: list[Mapping[str, Any]], axis: int = 0) -> dict[str, np.ndarray]:
  """Chunks of metrics joined along their iteration axis (1 for vmapped runs: [runs, iterations])."""
  return {k: np.concatenate([np.asarray(c[k]) for c in chunks], axis=axis) for k in chunks[0]}


def save_params(path: str, tree: Any) -> None:
  """Save a pytree of arrays as a flat .npz (keys are '/'-joined tree paths), atomically."""
  flat = {jax.tree_util.keystr(p, simple=True, separator="/"): np.asarray(x)
          for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]}
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  tmp = os.path.join(folder, f".tmp-{os.path.basename(path)}")
  with open(tmp, "wb") as f:
    np.savez(f, **flat)
  os.replace(tmp, path)
