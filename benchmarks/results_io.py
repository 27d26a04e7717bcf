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
# physics / actions: absent (None) in rows measured before the physics profiles (gym, fixed actions).
ROW_KEY = ("kind", "env", "num_envs", "num_runs", "unroll_length", "num_devices", "physics", "actions")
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
  """The commit of the code this process runs: read once, when this module is imported, and kept, so that a
  sweep whose checkout moves on while it runs still names the commit it started from in every file."""
  global _COMMIT
  if _COMMIT is None:
    _COMMIT = _read_git_commit()
  return _COMMIT


_COMMIT: str | None = None


def _read_git_commit() -> str:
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


git_commit()  # now, while the checkout is the one whose code this process has loaded


def join_tags(*parts: str | None) -> str:
  """One row tag from several labels (an A/B's own and the caller's --tag); empty parts are left out."""
  return "+".join(part for part in parts if part)


def without_persistent_cache() -> None:
  """Benchmarks time real compiles: no program may come from a persistent compilation cache, even where the
  user's JAX_COMPILATION_CACHE_DIR points at one. Call before the first compile."""
  jax.config.update("jax_enable_compilation_cache", False)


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


def row_key(row: dict[str, Any]) -> tuple:
  """Rows with equal keys measure the same thing; a task override or a tag makes a separate row."""
  return tuple(row.get(k) for k in ROW_KEY) + (json.dumps(row.get("env_overrides"), sort_keys=True),
                                                row.get("tag"))


def merge_rows(path: str, new_rows: Iterable[dict[str, Any]], *, device: str | None = None,
               commit: str | None = None, package_versions: dict[str, str] | None = None) -> dict[str, Any]:
  """Add rows to the device's results file, replacing earlier rows with the same key. Each row keeps the
  commit that measured it; the document's device, commit and versions are the latest writer's (this
  process's unless given, e.g. when importing another machine's file: see `import_results`)."""
  doc = {"rows": []}
  if os.path.exists(path):
    with open(path) as f:
      doc = json.load(f)
  device = device or device_name()
  if doc.get("device") not in (None, device):
    raise ValueError(f"{path} holds rows of {doc['device']!r}, not {device!r}")
  commit = commit or git_commit()
  new_rows = [{"commit": commit, **r} for r in new_rows]
  new_keys = {row_key(r) for r in new_rows}
  rows = [r for r in doc.get("rows", []) if row_key(r) not in new_keys]
  doc.update(device=device, commit=commit, versions=package_versions or versions(), rows=rows + new_rows)
  write_atomic(path, json.dumps(doc, indent=1) + "\n")
  return doc


def import_results(src: str, results_dir: str = RESULTS_DIR) -> str:
  """Merge a results file written on another machine into `results_dir/<its device's slug>.json`."""
  with open(src) as f:
    doc = json.load(f)
  if not doc.get("rows") or "device" not in doc:
    raise ValueError(f"{src} is not a results file (needs 'device' and non-empty 'rows')")
  path = os.path.join(results_dir, f"{device_slug(doc['device'])}.json")
  merge_rows(path, doc["rows"], device=doc["device"], commit=doc.get("commit", "unknown"),
             package_versions=doc.get("versions", {}))
  return path


def default_results_path() -> str:
  return os.path.join(RESULTS_DIR, f"{device_slug()}.json")


if __name__ == "__main__":  # python -m benchmarks.results_io FILE...: import other machines' results
  import sys

  for src in sys.argv[1:]:
    print(f"{src} -> {import_results(src)}")
