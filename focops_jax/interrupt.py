"""Stopping a run cleanly on SIGTERM or SIGINT: finish the compiled chunk in flight, checkpoint, exit.

A batch scheduler (SLURM, Kubernetes) or `timeout` sends SIGTERM before it kills; Ctrl-C sends SIGINT. With
`graceful()` around a command, the first such signal only sets a flag: the training loop sees it after the
chunk that is running (a compiled chunk cannot be interrupted part-way anyway), writes a checkpoint there
and stops with `EXIT_STOPPED`, so `--resume` loses nothing. The handler then restores the signal's default
action, so a second signal ends the process at once (losing only what came after the last checkpoint).

Handlers can only be installed from the main thread; elsewhere `graceful()` leaves them alone, and whoever
runs training loops in threads calls `request()` from its own handler.

A time limit known in advance (a batch job's, a machine lent for ten minutes) is `FOCOPS_STOP_AFTER=SECONDS`:
the job's engine (focops_jax/runner.py) requests the same stop after the chunk whose successor would end past
that many seconds from the process's start (`process_seconds`: a study's later sweeps count its earlier ones;
the last chunk's time is the estimate), so the stop lands before the limit instead of losing the chunk a late
signal would have waited for.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator

EXIT_STOPPED = 4  # stopped by a signal after checkpointing: `--resume` continues from where it stopped
SIGNALS = (signal.SIGTERM, signal.SIGINT)
DEADLINE_VAR = "FOCOPS_STOP_AFTER"

_requested = threading.Event()
_START = time.perf_counter()  # this module is imported as a command starts
_reason = ["on a signal"]


class Stopped(Exception):
  """Raised by a library loop (e.g. `focops_jax.sweep.run_sweep`) that stopped on request after `where`."""

  def __init__(self, where: str):
    super().__init__(where)
    self.where = where


def requested() -> bool:
  """Whether a stop was asked for; training loops read this between compiled chunks."""
  return _requested.is_set()


def request(reason: str = "on a signal") -> None:
  if not _requested.is_set():
    _reason[0] = reason
  _requested.set()


def clear() -> None:
  _requested.clear()  # the reason stays readable (a command words its stop after `graceful()` has cleared)


def reason() -> str:
  """Why the stop was requested, as the commands word it ("stopped on a signal at ..."): "on a signal", or
  the deadline's "at the FOCOPS_STOP_AFTER time limit"."""
  return _reason[0]


def process_seconds() -> float:
  """Seconds since the process started (since this module was imported, at a command's start)."""
  return time.perf_counter() - _START


def deadline_s() -> float | None:
  """FOCOPS_STOP_AFTER: the seconds from the process's start by which it should have stopped; None if unset."""
  text = os.environ.get(DEADLINE_VAR, "").strip()
  if not text:
    return None
  try:
    value = float(text)
  except ValueError:
    raise ValueError(f"{DEADLINE_VAR}={text!r}: not a number of seconds") from None
  if not (value > 0 and math.isfinite(value)):
    raise ValueError(f"{DEADLINE_VAR}={text!r}: must be a positive number of seconds")
  return value


def _handler(signum: int, frame) -> None:  # noqa: ARG001  (signal handler signature)
  signal.signal(signum, signal.SIG_DFL)  # a second signal: the default action, i.e. stop at once
  name = signal.Signals(signum).name
  print(f"{name}: stopping after the compiled chunk in flight, with a checkpoint; send {name} again to stop "
        "at once", file=sys.stderr, flush=True)
  request()


@contextlib.contextmanager
def graceful() -> Iterator[None]:
  """Within the block, SIGTERM / SIGINT request a stop instead of ending the process (main thread only)."""
  if threading.current_thread() is not threading.main_thread():
    yield
    return
  clear()
  previous = {s: signal.signal(s, _handler) for s in SIGNALS}
  try:
    yield
  finally:
    for s, handler in previous.items():
      signal.signal(s, handler)
    clear()
