"""The benchmark results file: one JSON per device, rows merged across scripts, written atomically.

Schema (other tools read it; keep the names): {"device", "commit", "versions", "rows": [
  {"kind", "env", "num_envs", "num_runs", "unroll_length", "batch_size", "steps_per_sec", "compile_s", ...}]}
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import tempfile
from importlib import metadata
from typing import Any, Iterable

import jax

RESULTS_DIR = os.path.join(os.path.dirname(__file__), "results")
ROW_KEY = ("kind", "env", "num_envs", "num_runs", "unroll_length", "num_devices")
PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "chex", "numpy")


def device_name() -> str:
  device = jax.devices()[0]
  return getattr(device, "device_kind", str(device)) if device.platform != "cpu" else _cpu_name()


def _cpu_name() -> str:
  try:
    with open("/proc/cpuinfo") as f:
      for line in f:
        if line.startswith("model name"):
          return f"CPU {line.split(':', 1)[1].strip()} ({os.cpu_count()} cores)"
  except OSError:
    pass
  return f"CPU ({os.cpu_count()} cores)"


def device_slug(name: str | None = None) -> str:
  name = name or device_name()
  if name.startswith("CPU"):
    return f"cpu-{os.cpu_count()}core"
  slug = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")
  return slug.replace("-80gb-hbm3", "").replace("-hbm3", "")


def git_commit() -> str:
  if os.environ.get("FOCOPS_GIT_COMMIT"):  # set by whoever runs an exported tree (its .git may be another's)
    return os.environ["FOCOPS_GIT_COMMIT"]
  try:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                         cwd=os.path.dirname(__file__), check=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True, cwd=os.path.dirname(__file__)).stdout.strip()
    return out + ("-dirty" if dirty else "")
  except (OSError, subprocess.CalledProcessError):
    return os.environ.get("FOCOPS_GIT_COMMIT", "unknown")


def versions() -> dict[str, str]:
  found = {}
  for name in PACKAGES:
    try:
      found[name] = metadata.version(name)
    except metadata.PackageNotFoundError:
      pass
  return found


def write_atomic(path: str, text: str) -> None:
  """Write via a temp file in the same folder and rename, so a crash never leaves half a file."""
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
  try:
    with os.fdopen(fd, "w") as f:
      f.write(text)
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise


def merge_rows(path: str, new_rows: Iterable[dict[str, Any]]) -> dict[str, Any]:
  """Add rows to the device's results file, replacing earlier rows with the same key."""
  doc = {"rows": []}
  if os.path.exists(path):
    with open(path) as f:
      doc = json.load(f)
  new_rows = list(new_rows)
  new_keys = {tuple(r.get(k) for k in ROW_KEY) for r in new_rows}
  rows = [r for r in doc.get("rows", []) if tuple(r.get(k) for k in ROW_KEY) not in new_keys]
  doc.update(device=device_name(), commit=git_commit(), versions=versions(), rows=rows + new_rows)
  write_atomic(path, json.dumps(doc, indent=1) + "\n")
  return doc


def default_results_path() -> str:
  return os.path.join(RESULTS_DIR, f"{device_slug()}.json")
