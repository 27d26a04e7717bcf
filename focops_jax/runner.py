"""The host side of every training job (`focops train`, `focops sweep`, `run_sweep`): one engine.

A job steps a compiled program chunk by chunk (the same program for every chunk), so the host only acts
between chunks. What every job does there lives here: the wall clock over all of its processes, resuming
from the newest compatible checkpoint, checkpoints at least every N iterations, and a clean stop on a
signal (SIGTERM, Ctrl-C under `interrupt.graceful()`) with a checkpoint. What a chunk's metrics mean to a
job (its progress lines, output files, what to do about a non-finite run) is the job's own, in `on_chunk`.

    run = Run(checkpoints, identity, checkpoint_every)      # checkpoints: a Checkpointer, or None
    restored = run.restore(template, log)                   # resuming: the newest readable checkpoint
    segment = run.drive(step, state, total=n, chunk=chunk_size(n, progress_every, checkpoint_every),
                        on_chunk=report, snapshot=lambda done, history: (done, history, {"iteration": done}))
    segment.end                                             # "finished", "halted" or "stopped"

A sweep drives one segment per group of runs (`axis=1`: metrics are [runs, iterations]); a train run one.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import Any, Callable, Literal, Mapping, Sequence

import jax
import numpy as np

from focops_jax import checkpoint, interrupt, outputs
# Exit code of a job whose run became non-finite (frozen there; the last good checkpoint is kept), beside the
# commands' other codes; a stop on a signal exits with interrupt.EXIT_STOPPED.
from focops_jax.flags import EXIT_NONFINITE  # noqa: F401


@dataclasses.dataclass(frozen=True)
class Chunk:
  """What `on_chunk` is given after each chunk: everything on the host but `state`."""

  state: Any                       # the training state after the chunk (on device)
  metrics: dict[str, np.ndarray]   # this chunk's metrics
  history: dict[str, np.ndarray]   # the segment's metrics so far, this chunk's included
  start: int                       # iterations done before the chunk
  done: int                        # and after it
  saved: int                       # iteration of the segment's last checkpoint so far (its first if none)


@dataclasses.dataclass(frozen=True)
class Segment:
  """How `Run.drive` ended: "finished" (every iteration), "halted" (`on_chunk` returned False; nothing
  saved for that chunk) or "stopped" (a stop was requested; checkpointed there if checkpoints are on)."""

  state: Any
  history: dict[str, np.ndarray]
  done: int
  end: Literal["finished", "halted", "stopped"]
  saved: int                       # iteration of the segment's last checkpoint (its first iteration if none)


def chunk_size(total: int, progress_every: int, checkpoint_every: int, done: int = 0) -> int:
  """Iterations per chunk: at most `progress_every` (and `checkpoint_every`, if > 0), dividing `total` and
  `done`, so that one program serves every chunk and a resumed run keeps the chunk boundaries."""
  wanted = min(progress_every, checkpoint_every) if checkpoint_every > 0 else progress_every
  return checkpoint.chunk_size(total, wanted, done)


# (done, history so far) -> (checkpoint step, history to save, meta fields beyond kind/identity/elapsed_s)
Snapshot = Callable[[int, dict[str, np.ndarray]], tuple[int, Mapping[str, Any], Mapping[str, Any]]]


class Run:
  """One job: its checkpoints (None: never saved), its identity (what a checkpoint must match to be
  resumed), how often it saves, and its clock, started at construction."""

  def __init__(self, checkpoints: checkpoint.Checkpointer | None, identity: Mapping[str, Any],
               checkpoint_every: int, *, to_host: Callable[[Any], Any] | None = None,
               stop_requested: Callable[[], bool] = interrupt.requested, writer: bool = True,
               deadline_s: float | None = None):
    """Several processes (focops_jax/multihost.py): every one drives the same chunks and comes to every
    save, where `to_host` (a collective) makes the state whole; the `writer` (process 0) alone has
    `checkpoints` and writes. `stop_requested` is asked after each chunk (by all of them at once).
    `deadline_s` (default: FOCOPS_STOP_AFTER, interrupt.deadline_s): request the stop after the chunk whose
    successor would end past that many seconds of the process (`interrupt.process_seconds`)."""
    self.checkpoints = checkpoints if checkpoint_every > 0 else None
    self.identity = dict(identity)
    self.checkpoint_every = checkpoint_every
    self.to_host, self.stop_requested = to_host, stop_requested
    self.saving = checkpoint_every > 0 and (self.checkpoints is not None or not writer)
    self.last_saved_step: int | None = None
    self.deadline_s = interrupt.deadline_s() if deadline_s is None else deadline_s
    self.t0 = time.perf_counter()
    # Seconds of the earlier processes up to the checkpoint resumed from (time a killed process spent past
    # its last checkpoint is redone here, so not counted); None: a checkpoint from before it was recorded.
    self.earlier_s: float | None = 0.0

  def seconds(self) -> float:
    """This process's seconds since the run started."""
    return time.perf_counter() - self.t0

  def elapsed_s(self, seconds: float | None = None) -> float | None:
    """Seconds over all the job's processes (None where an earlier one's are unknown)."""
    return checkpoint.elapsed_s(self.earlier_s, self.seconds() if seconds is None else seconds)

  def restore(self, template: Any, log: Callable[[str], None], may_grow: tuple[str, ...] = ()) -> checkpoint.Restored:
    """The newest readable checkpoint matching this job's identity, as `template`'s pytree; the config fields
    in `may_grow` may be smaller in it (a run extended, `checkpoint.check_compatible`)."""
    restored = self.checkpoints.restore_newest(template, self.identity, log=log, may_grow=may_grow)
    self.earlier_s = restored.meta.get("elapsed_s")
    return restored

  def drive(self, step: Callable[[Any], tuple[Any, Any]], state: Any, *, total: int, chunk: int,
            on_chunk: Callable[[Chunk], bool | None], snapshot: Snapshot, first: int = 0,
            history: Sequence[Mapping[str, np.ndarray]] = (), axis: int = 0, final: bool = True) -> Segment:
    """Step `state` from iteration `first` to `total`, `chunk` iterations per call of `step`, with
    `history` (e.g. restored from a checkpoint) before the first chunk's metrics (iterations on `axis`).
    After each chunk: `on_chunk` (False halts the segment there), then a checkpoint if one is due or a stop
    was requested; a stop ends the segment, unless it is the job's `final` one and already complete."""
    chunks, saved, done = list(history), first, first
    for start in range(first, total, chunk):
      began = time.perf_counter()
      state, metrics = step(state)
      metrics = jax.device_get(metrics)
      chunks.append(metrics)
      done = start + chunk
      self._check_deadline(time.perf_counter() - began, done < total)
      current = outputs.concat_metrics(chunks, axis)
      if on_chunk(Chunk(state=state, metrics=metrics, history=current, start=start, done=done, saved=saved)) is False:
        return Segment(state=state, history=current, done=done, end="halted", saved=saved)
      stopping = self.stop_requested() and not (final and done >= total)
      due = checkpoint.checkpoint_due(done, saved, chunk, self.checkpoint_every, total)
      if self.saving and (due or stopping):
        self.save(state, *snapshot(done, current))
        saved = done
      if stopping:
        return Segment(state=state, history=current, done=done, end="stopped", saved=saved)
    current = outputs.concat_metrics(chunks, axis) if chunks else {}
    return Segment(state=state, history=current, done=done, end="finished", saved=saved)

  def _check_deadline(self, chunk_s: float, more: bool) -> None:
    """A stop request (as a signal's: every process of a job agrees on it) when the next chunk, taking as
    long as this one, would end past the deadline."""
    if self.deadline_s is None or not more or interrupt.requested():
      return
    now = interrupt.process_seconds()
    if now + chunk_s > self.deadline_s:
      print(f"{interrupt.DEADLINE_VAR}={self.deadline_s:g}: after {now:.0f} s the next chunk (about "
            f"{chunk_s:.0f} s) would end past it: stopping here with a checkpoint", file=sys.stderr, flush=True)
      interrupt.request(f"at the {interrupt.DEADLINE_VAR} time limit")

  def save(self, state: Any, step: int, history: Mapping[str, Any], meta: Mapping[str, Any]) -> None:
    if self.to_host is not None:
      state = self.to_host(state)
    if self.checkpoints is not None:
      self.checkpoints.save(step, state, history, {"kind": self.identity["kind"], "identity": self.identity,
                                                   **meta, "elapsed_s": self.elapsed_s()})
    self.last_saved_step = step

  def close(self) -> None:
    if self.checkpoints is not None:
      self.checkpoints.close()
