"""How far a command has got: the time left, and where the lines go.

    display = open_display(total=102_400, done=0, description="focops on hopper-speed")   # bar or lines
    display.print("   5     10,240 ...")            # a progress line (above the bar on a terminal)
    display.update(10_240, rate=512.0, left=pace.left(10_240))   # samples/s, seconds left
    display.close()

On a terminal (stdout a TTY) `open_display` gives a live bar (rich): samples done of the total, samples/s,
the time left and the time spent, the progress lines printed above it. Anywhere else (a log file, a pipe,
CI) plain lines, flushed one by one, as before the bar existed. `Pace` estimates the time left from the
mean pace since its clock started: a command starts it once the compile is behind it (train: after its
first chunk, which compiles; sweep: once its program is compiled), so the compile never counts as pace.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import IO, Protocol


def seconds_left(total: float, done: float, since: tuple[float, float] | None, now: float) -> float | None:
  """Time to reach `total` from `done` at the mean pace since `since` = (done then, time then); None while
  nothing has been timed (no clock yet, or no progress since it started)."""
  if since is None:
    return None
  done_then, t_then = since
  if done <= done_then or now <= t_then:
    return None
  return max(total - done, 0) * (now - t_then) / (done - done_then)


def format_seconds(seconds: float | None) -> str:
  """42 s, 3 min 05 s, 1 h 02 min; "?" where unknown."""
  if seconds is None:
    return "?"
  seconds = round(seconds)
  if seconds < 60:
    return f"{seconds} s"
  minutes, seconds = divmod(seconds, 60)
  if minutes < 60:
    return f"{minutes} min {seconds:02d} s"
  hours, minutes = divmod(minutes, 60)
  return f"{hours} h {minutes:02d} min"


class Pace:
  """Time left to `total` (samples, iterations: any unit), from the progress timed since `start`."""

  def __init__(self, total: float):
    self.total, self.since = total, None

  def start(self, done: float, now: float | None = None) -> None:
    self.since = (done, time.perf_counter() if now is None else now)

  def left(self, done: float, now: float | None = None) -> float | None:
    return seconds_left(self.total, done, self.since, time.perf_counter() if now is None else now)


class Rate:
  """Progress per second between successive `tick`s (samples/s); NaN at the first tick, which has nothing
  timed before it (for train it is the chunk that compiled), and when no time has passed."""

  def __init__(self, done: float = 0.0):
    self.done, self.t = done, None

  def tick(self, done: float, now: float | None = None) -> float:
    now = time.perf_counter() if now is None else now
    rate = (done - self.done) / (now - self.t) if self.t is not None and now > self.t else math.nan
    self.done, self.t = done, now
    return rate


def is_terminal(stream: IO[str]) -> bool:
  """Whether `stream` is an interactive terminal a live bar can redraw (not a file, a pipe or TERM=dumb)."""
  isatty = getattr(stream, "isatty", None)
  return bool(isatty is not None and isatty()) and os.environ.get("TERM") != "dumb"


class Display(Protocol):
  def print(self, line: str) -> None: ...
  def update(self, done: float, rate: float, left: float | None) -> None: ...
  def close(self) -> None: ...


class Lines:
  """Plain lines on `stream`, flushed one by one (a log, a pipe, CI); the bar's updates are dropped."""

  def __init__(self, stream: IO[str] | None = None):
    self.stream = stream

  def print(self, line: str) -> None:
    print(line, file=self.stream or sys.stdout, flush=True)

  def update(self, done: float, rate: float, left: float | None) -> None:
    pass

  def close(self) -> None:
    pass


class Bar:
  """A live rich bar on a terminal; progress lines are printed above it, stderr is left alone."""

  def __init__(self, total: float, done: float, description: str, stream: IO[str] | None = None):
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    self.progress = Progress(
        TextColumn("{task.description}"), BarColumn(bar_width=24),
        TextColumn("{task.completed:,.0f}/{task.total:,.0f} samples"),
        TextColumn("{task.fields[rate]} samples/s"), TextColumn("{task.fields[left]} left"),
        TextColumn("[dim]elapsed"), TimeElapsedColumn(),
        console=Console(file=stream) if stream is not None else None, redirect_stderr=False)
    self.task = self.progress.add_task(description, total=total, completed=done, rate="?", left="?")
    self.progress.start()

  def print(self, line: str) -> None:
    self.progress.console.print(line, markup=False, highlight=False, soft_wrap=True)

  def update(self, done: float, rate: float, left: float | None) -> None:
    """`rate`: samples/s (NaN: not yet timed); `left`: seconds (None: not yet known)."""
    self.progress.update(self.task, completed=done, rate=f"{rate:,.0f}" if math.isfinite(rate) else "?",
                         left=format_seconds(left))

  def close(self) -> None:  # once or more (an error path closes it before the finally does)
    if self.progress.live.is_started:
      self.progress.stop()


def open_display(total: float, done: float = 0, description: str = "", stream: IO[str] | None = None,
                 live: bool | None = None) -> Display:
  """A `Bar` where `stream` (default stdout) is a terminal (or `live`), else `Lines`."""
  if live is None:
    live = is_terminal(stream or sys.stdout)
  return Bar(total, done, description, stream) if live else Lines(stream)
