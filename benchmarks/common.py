"""What the benchmark scripts share, so that none imports another: the lock that keeps timed sections of
parallel processes apart, and NAME=VALUE overrides from the command line."""

from __future__ import annotations

import contextlib
import fcntl


@contextlib.contextmanager
def exclusive(lock_path: str | None):
  """Hold an exclusive file lock (if a path is given): several benchmark processes can then compile in
  parallel on the host while their timed sections never share the accelerator."""
  if lock_path is None:
    yield
    return
  with open(lock_path, "w") as handle:
    fcntl.flock(handle, fcntl.LOCK_EX)
    try:
      yield
    finally:
      fcntl.flock(handle, fcntl.LOCK_UN)


def parse_overrides(items: list[str]) -> dict:
  """['solver_iterations=2', 'lam=0.5', 'name=x'] -> {'solver_iterations': 2, 'lam': 0.5, 'name': 'x'}."""
  out = {}
  for item in items:
    key, _, value = item.partition("=")
    for cast in (int, float):
      try:
        value = cast(value)
        break
      except ValueError:
        pass
    out[key] = value
  return out
