"""XLA's persistent compilation cache for the command lines (`focops ...`, `python -m experiments.paper`).

A training program holds the MJX physics and takes 30-100 s to compile; the cache keeps the compiled
program on disk, keyed by the program, the device and the versions, so that the same program compiles once:
a resumed run or sweep (`--resume`, or a study run again after a kill) and any rerun of the same settings
load it in seconds instead. Different settings, shapes or versions are different keys: a stale entry
cannot be used by mistake.

    FOCOPS_COMPILE_CACHE=DIR     where it lives (default: jax's own JAX_COMPILATION_CACHE_DIR if set, else
                                 $XDG_CACHE_HOME/focops-jax/xla, i.e. ~/.cache/focops-jax/xla)
    FOCOPS_COMPILE_CACHE=off     no persistent cache (also: an empty value, 0, none)
    FOCOPS_COMPILE_CACHE_MIN_SECS=S   only programs that took at least S s to compile are kept (default 1)

Only the command lines turn it on; the library (`make_train`, ...) leaves jax's configuration alone.
"""

from __future__ import annotations

import os

ENV_VAR = "FOCOPS_COMPILE_CACHE"
MIN_SECS_VAR = "FOCOPS_COMPILE_CACHE_MIN_SECS"
OFF_VALUES = ("", "0", "off", "none", "false", "no")


def default_dir() -> str:
  base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
  return os.path.join(base, "focops-jax", "xla")


def chosen_dir() -> str | None:
  """The cache directory the environment asks for, or None when it is switched off."""
  value = os.environ.get(ENV_VAR)
  if value is None:
    return os.environ.get("JAX_COMPILATION_CACHE_DIR") or default_dir()
  return None if value.strip().lower() in OFF_VALUES else os.path.expanduser(value)


def enable() -> str | None:
  """Points jax's persistent compilation cache at `chosen_dir()`; returns the directory (None: off).

  Call before the first compile of the process: jax reads the setting when it first compiles. A directory
  that cannot be created switches the cache off with a warning rather than stopping the run.
  """
  path = chosen_dir()
  if path is None:
    return None
  try:
    os.makedirs(path, exist_ok=True)
  except OSError as error:
    import warnings
    warnings.warn(f"{ENV_VAR}: cannot create {path} ({error}); compiling without a persistent cache")
    return None
  min_secs = os.environ.get(MIN_SECS_VAR, "1")
  try:
    min_secs_value = float(min_secs)
  except ValueError:
    raise ValueError(f"{MIN_SECS_VAR}={min_secs!r} is not a number of seconds") from None
  import jax

  jax.config.update("jax_compilation_cache_dir", path)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", min_secs_value)
  return path
