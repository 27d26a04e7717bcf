"""Where a run or a result was produced (package versions, git commit, device) and the atomic write every
record goes through: shared by the package's run folders and the benchmarks' results files."""

from __future__ import annotations

import os
import subprocess
import tempfile
from importlib import metadata

import jax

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


def versions() -> dict[str, str]:
  found = {}
  for name in PACKAGES:
    try:
      found[name] = metadata.version(name)
    except metadata.PackageNotFoundError:
      pass
  return found


def _read_umask() -> int:
  umask = os.umask(0o022)  # the only way to read it is to set it: put it straight back
  os.umask(umask)
  return umask


# Read once, at import, while the process is still single-threaded (os.umask is process-wide).
_UMASK = _read_umask()


def write_atomic(path: str, text: str | bytes) -> None:
  """Write `text` (or bytes, as they are) via a temp file in the same folder and rename, so a crash never
  leaves half a file. The file gets the mode an ordinary `open` would give it (0666 less the umask), not
  mkstemp's private 0600."""
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
  try:
    os.fchmod(fd, 0o666 & ~_UMASK)
    with os.fdopen(fd, "wb" if isinstance(text, bytes) else "w") as f:
      f.write(text)
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise
