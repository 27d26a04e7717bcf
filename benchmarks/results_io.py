"""The benchmark results file: one JSON per device, rows merged across scripts, written atomically.

Schema (other tools read it; keep the names): {"device", "commit", "versions", "rows": [
  {"kind", "env", "num_envs", "num_runs", "unroll_length", "batch_size", "steps_per_sec", "compile_s", ...}]}
"""

from __future__ import annotations

import json
import os
import re
from typing import Any, Iterable

import jax

from focops_jax.metadata import device_name, git_commit, versions, write_atomic

RESULTS_DIR = os.path.join(os.path.dirname(__file__), "results")
# physics / actions: absent (None) in rows measured before the physics profiles (gym, fixed actions).
ROW_KEY = ("kind", "env", "num_envs", "num_runs", "unroll_length", "num_devices", "physics", "actions")


def device_slug(name: str | None = None) -> str:
  """A card's short name (nvidia-h100), or a CPU's core count (cpu-2core): the results file's name."""
  name = name or device_name()
  if name.startswith("CPU"):
    return f"cpu-{_cpu_cores(name)}core"
  slug = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")
  return slug.replace("-80gb-hbm3", "").replace("-hbm3", "")


def _cpu_cores(name: str) -> int:
  """The cores a CPU device name states ("CPU AMD EPYC (2 cores)"), so a file from another machine is named
  by its own count; this machine's where the name has none."""
  found = re.search(r"\((\d+) cores?\)", name)
  return int(found.group(1)) if found else (os.cpu_count() or 1)


def results_path(name: str | None = None, results_dir: str = RESULTS_DIR) -> str:
  """The device's results file: `<device_slug>.json`, unless that is a CPU file holding another CPU model's rows
  (two 2-core machines): then the slug with the model, e.g. cpu-amd-epyc-2core.json beside an Intel Xeon's
  cpu-2core.json, so rows of different processors never share a file."""
  name = name or device_name()
  path = os.path.join(results_dir, f"{device_slug(name)}.json")
  if name.startswith("CPU") and os.path.exists(path):
    with open(path) as f:
      held = json.load(f).get("device")
    if held not in (None, name):
      model = re.sub(r"\((R|TM)\)|\bprocessor\b|\(\d+ cores?\)", " ", name[len("CPU"):], flags=re.IGNORECASE)
      model = re.sub(r"[^a-z0-9]+", "-", model.lower()).strip("-")
      path = os.path.join(results_dir, f"cpu-{model}-{_cpu_cores(name)}core.json")
  return path


def join_tags(*parts: str | None) -> str:
  """One row tag from several labels (an A/B's own and the caller's --tag); empty parts are left out."""
  return "+".join(part for part in parts if part)


def without_persistent_cache() -> None:
  """Benchmarks time real compiles: no program may come from a persistent compilation cache, even where the
  user's JAX_COMPILATION_CACHE_DIR points at one. Call before the first compile."""
  jax.config.update("jax_enable_compilation_cache", False)


def row_key(row: dict[str, Any]) -> tuple:
  """Rows with equal keys measure the same thing; a task override or a tag makes a separate row."""
  return tuple(row.get(k) for k in ROW_KEY) + (json.dumps(row.get("env_overrides"), sort_keys=True),
                                                row.get("tag"))


def _read(path: str) -> dict[str, Any]:
  if not os.path.exists(path):
    return {"rows": []}
  with open(path) as f:
    return json.load(f)


def read_rows(path: str) -> list[dict[str, Any]]:
  """The rows of a results file (none if it does not exist yet)."""
  return _read(path).get("rows", [])


def _refuse_other_device(path: str, doc: dict[str, Any], device: str) -> None:
  if doc.get("device") not in (None, device):
    raise ValueError(f"{path} holds rows of {doc['device']!r}, not {device!r}")


def check_writable(path: str, device: str | None = None) -> None:
  """Refuses, before anything is measured, a results file that `merge_rows` would refuse after the
  measurement: one that holds another device's rows (e.g. an H100's file named with --out on an H200)."""
  _refuse_other_device(path, _read(path), device or device_name())


def with_physics_model(row: dict[str, Any]) -> dict[str, Any]:
  """The row with `physics_model`: what its `physics` names for its task in this code (outputs.physics_profile),
  so the row still says which model it timed after a task's `fast` changes (a candidate failing its gate).
  Rows of brax's anchors and of non-MJX envs have none."""
  from focops_jax.outputs import physics_profile

  if "physics" not in row or row["physics"] == "brax" or "physics_model" in row:
    return row
  model = physics_profile({"env": row.get("env"), "physics": row["physics"]})
  return row if model is None else {**row, "physics_model": model}


def merge_rows(path: str, new_rows: Iterable[dict[str, Any]], *, device: str | None = None,
               commit: str | None = None, package_versions: dict[str, str] | None = None,
               describe_physics: bool = True) -> dict[str, Any]:
  """Add rows to the device's results file, replacing earlier rows with the same key. Each row keeps the
  commit that measured it and (`describe_physics`: rows measured by this process) the model its physics
  profile named then; the document's device, commit and versions are the latest writer's (this process's
  unless given, e.g. when importing another machine's file: see `import_results`)."""
  doc = _read(path)
  device = device or device_name()
  _refuse_other_device(path, doc, device)
  commit = commit or git_commit()
  new_rows = [{"commit": commit, **(with_physics_model(r) if describe_physics else r)} for r in new_rows]
  new_keys = {row_key(r) for r in new_rows}
  rows = [r for r in doc.get("rows", []) if row_key(r) not in new_keys]
  doc.update(device=device, commit=commit, versions=package_versions or versions(), rows=rows + new_rows)
  write_atomic(path, json.dumps(doc, indent=1) + "\n")
  return doc


def import_results(src: str, results_dir: str = RESULTS_DIR) -> str:
  """Merge a results file written on another machine into its device's file under `results_dir` (`results_path`)."""
  with open(src) as f:
    doc = json.load(f)
  if not doc.get("rows") or "device" not in doc:
    raise ValueError(f"{src} is not a results file (needs 'device' and non-empty 'rows')")
  path = results_path(doc["device"], results_dir)
  merge_rows(path, doc["rows"], device=doc["device"], commit=doc.get("commit", "unknown"),
             package_versions=doc.get("versions", {}), describe_physics=False)  # as measured there
  return path


def default_results_path() -> str:
  return results_path()


if __name__ == "__main__":  # python -m benchmarks.results_io FILE...: import other machines' results
  import sys

  for src in sys.argv[1:]:
    print(f"{src} -> {import_results(src)}")
