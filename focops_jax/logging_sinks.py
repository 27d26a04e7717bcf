"""Training metrics to TensorBoard and (optionally) Weights & Biases, written from the host between chunks.

The CLI runs one compiled program per chunk of iterations and hands each chunk's metrics (a dict of
per-iteration arrays, `train.METRIC_NAMES`) to `MetricSinks.write`, so logging never enters the compiled
program. Every per-iteration metric becomes the scalar `train/<name>` (the names of metrics.csv's
columns) at step = `samples`, the env steps so far (the paper's x axis); NaN values (episode statistics of
an iteration in which no episode ended) are left out. `perf/samples_per_sec` is logged once per chunk.

TensorBoard: event files under `<run dir>/tb` (tensorboardX), so TensorBoard shows what metrics.csv holds.
A resumed run logs the restored history again into a new file: TensorBoard reads a folder's files in name
order and a point at step s hides the same tag's earlier points at steps >= s (and each file starts with a
session-start event at step 0, on which TensorBoard's Python loader hides every earlier point), so points
that an interrupted attempt logged after its last checkpoint do not show twice. A fresh start in a folder
whose `tb` holds event files moves them to `tb-superseded-<time>` first (nothing is deleted).
W&B: imported only when asked for; the run id is kept in `<run dir>/wandb-run-id.txt` so that a resumed
run continues the same W&B run.
"""

from __future__ import annotations

import dataclasses
import glob
import importlib.util
import math
import os
import struct
import time
from typing import Any, Callable, Mapping, Protocol

import numpy as np

TENSORBOARD_DIR = "tb"
WANDB_ID_FILE = "wandb-run-id.txt"
TAG_PREFIX = "train/"
SAMPLES_PER_SEC_TAG = "perf/samples_per_sec"


@dataclasses.dataclass(frozen=True)
class LoggingOptions:
  tensorboard: bool = False
  wandb: bool = False
  wandb_project: str | None = None
  wandb_name: str | None = None

  def check(self) -> None:
    """Before anything compiles: a flag that cannot work is a bad input (exit code 2)."""
    if not self.wandb and (self.wandb_project is not None or self.wandb_name is not None):
      raise ValueError("--wandb-project / --wandb-name: they name a W&B run; pass --wandb too")
    if self.tensorboard and importlib.util.find_spec("tensorboardX") is None:
      raise ValueError("--tensorboard: needs the tensorboardX package (pinned in requirements.lock): "
                       "pip install -r requirements.lock")
    if self.wandb and importlib.util.find_spec("wandb") is None:
      raise ValueError("--wandb: the wandb package is not installed (it is optional and not in "
                       "requirements.lock): pip install wandb && wandb login, or leave --wandb out")


def options_from(args: Any) -> LoggingOptions:
  """The logging flags of a CLI command's args (a flag the command lacks is off)."""
  return LoggingOptions(**{f.name: getattr(args, f.name, f.default) for f in dataclasses.fields(LoggingOptions)})


def iteration_scalars(metrics: Mapping[str, Any]) -> list[tuple[int, dict[str, float]]]:
  """(step, {tag: value}) per iteration of a chunk's metrics; step = samples; NaNs left out."""
  names = sorted(k for k, v in metrics.items() if np.ndim(v) == 1 and k != "samples")
  samples = np.asarray(metrics["samples"])
  rows = []
  for i, step in enumerate(samples):
    values = {TAG_PREFIX + name: float(np.asarray(metrics[name])[i]) for name in names}
    rows.append((int(step), {tag: v for tag, v in values.items() if math.isfinite(v)}))
  return rows


class Sink(Protocol):
  def write(self, step: int, values: Mapping[str, float]) -> None: ...
  def flush(self) -> None: ...
  def close(self, exit_code: int) -> None: ...


class TensorBoardSink:
  def __init__(self, logdir: str, fresh: bool = True):
    from tensorboardX import SummaryWriter

    if fresh and glob.glob(os.path.join(logdir, "events.out.tfevents.*")):
      os.replace(logdir, f"{logdir}-superseded-{time.strftime('%Y%m%d-%H%M%S')}")
    # purge_step=0: TensorBoard drops every earlier point of this folder on reading this file's start event
    # (an interrupted attempt's points past its last checkpoint, or a rerun's). The nanosecond suffix keeps
    # file names in creation order within one second (TensorBoard reads them in name order).
    self.writer = SummaryWriter(logdir=logdir, purge_step=0, flush_secs=10**6,
                                filename_suffix=f".{time.time_ns()}")

  def write(self, step: int, values: Mapping[str, float]) -> None:
    for tag, value in values.items():
      self.writer.add_scalar(tag, value, global_step=step)

  def flush(self) -> None:
    self.writer.flush()

  def close(self, exit_code: int) -> None:
    self.writer.close()


class WandbSink:
  def __init__(self, run_dir: str, config: Mapping[str, Any], project: str | None, name: str | None):
    import wandb  # optional: only with --wandb (LoggingOptions.check said whether it is installed)

    id_path = os.path.join(run_dir, WANDB_ID_FILE)
    run_id = None
    if os.path.exists(id_path):
      with open(id_path) as f:
        run_id = f.read().strip()
    run_id = run_id or wandb.util.generate_id()
    self.run = wandb.init(project=project, name=name, id=run_id, resume="allow", dir=run_dir, config=dict(config))
    # A resumed W&B run already holds the steps below its step counter, and W&B refuses steps that go
    # back; the re-logged history below it is skipped.
    self.first_new_step = int(getattr(self.run, "step", 0) or 0)
    if not os.path.exists(id_path):
      from focops_jax.metadata import write_atomic
      write_atomic(id_path, run_id + "\n")

  def write(self, step: int, values: Mapping[str, float]) -> None:
    if step >= self.first_new_step:
      self.run.log(dict(values), step=step)

  def flush(self) -> None:
    pass  # wandb sends in the background

  def close(self, exit_code: int) -> None:
    self.run.finish(exit_code=exit_code)


class MetricSinks:
  """The sinks a run asked for; with none, every call does nothing."""

  def __init__(self, sinks: list[Sink]):
    self.sinks = sinks
    self._closed = False

  def write(self, metrics: Mapping[str, Any], samples_per_sec: float = float("nan"), upto: int | None = None) -> None:
    """One chunk's per-iteration metrics (host arrays), then the chunk's throughput at its last step;
    `upto`: only its first iterations (a run frozen by the non-finite guard repeats its last state after)."""
    if not self.sinks:
      return
    rows = iteration_scalars(metrics)[:upto]
    for sink in self.sinks:
      for step, values in rows:
        sink.write(step, values)
      if rows and math.isfinite(samples_per_sec):
        sink.write(rows[-1][0], {SAMPLES_PER_SEC_TAG: samples_per_sec})
      sink.flush()  # the chunk is on disk before the next one runs: a killed run keeps what it logged

  def close(self, exit_code: int = 0) -> None:
    if not self._closed:
      self._closed = True
      for sink in self.sinks:
        sink.close(exit_code)


def open_sinks(run_dir: str, options: LoggingOptions, config: Mapping[str, Any],
               history: Mapping[str, Any] | None = None) -> MetricSinks:
  """The sinks of `options` for the run in `run_dir`; `history` (a resumed run's metrics so far) is logged
  first, so TensorBoard holds the whole run."""
  sinks: list[Sink] = []
  resumed = history is not None and len(np.asarray(history.get("samples", []))) > 0
  if options.tensorboard:
    sinks.append(TensorBoardSink(os.path.join(run_dir, TENSORBOARD_DIR), fresh=not resumed))
  if options.wandb:
    sinks.append(WandbSink(run_dir, config, options.wandb_project, options.wandb_name))
  opened = MetricSinks(sinks)
  if resumed:
    opened.write(history)
  return opened


def write_sweep_tensorboard(out_dir: str, points: list[Mapping[str, Any]], metrics: Mapping[str, np.ndarray],
                            label: Callable[[Mapping[str, Any]], str]) -> list[str]:
  """A finished sweep's curves: one TensorBoard run per grid point under `<out_dir>/tb/run-<i>-<label>`
  (`metrics`: name -> [runs, iterations]); returns the folders."""
  folders = []
  for run, point in enumerate(points):
    text = label(point).replace(", ", "_")
    name = f"run-{run:03d}-" + "".join(c if c.isalnum() or c in "=.-_" else "_" for c in text)
    folder = os.path.join(out_dir, TENSORBOARD_DIR, name)
    sink = TensorBoardSink(folder)
    for step, values in iteration_scalars({k: v[run] for k, v in metrics.items() if np.ndim(v) == 2}):
      sink.write(step, values)
    sink.close(0)
    folders.append(folder)
  return folders


def read_tensorboard_scalars(logdir: str) -> dict[str, list[tuple[int, float]]]:
  """Every scalar in the event files directly under `logdir` as TensorBoard shows them (no downsampling):
  files in name order; a point at step s drops the tag's points read so far at steps >= s, a session-start
  event at step s every tag's; CRCs checked. For tests, and for reading curves without TensorBoard."""
  from tensorboardX.proto import event_pb2
  from tensorboardX.record_writer import masked_crc32c

  scalars: dict[str, list[tuple[int, float]]] = {}
  for path in sorted(glob.glob(os.path.join(logdir, "events.out.tfevents.*"))):
    for record in _records(path, masked_crc32c):
      event = event_pb2.Event.FromString(record)
      if event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
        scalars = {tag: [(s, v) for s, v in points if s < event.step] for tag, points in scalars.items()}
      for value in event.summary.value:
        if value.HasField("simple_value"):
          number = value.simple_value
        elif value.HasField("tensor") and value.tensor.float_val:
          number = value.tensor.float_val[0]
        else:
          continue
        kept = [(s, v) for s, v in scalars.get(value.tag, []) if s < event.step]
        scalars[value.tag] = kept + [(int(event.step), float(number))]
  return scalars


def _records(path: str, masked_crc32c: Callable[[bytes], int]):
  """The payloads of a TFRecord file (u64 length, u32 masked CRC of it, payload, u32 masked CRC of it)."""
  with open(path, "rb") as f:
    data = f.read()
  offset = 0
  while offset + 12 <= len(data):
    header = data[offset:offset + 8]
    (length,), (header_crc,) = struct.unpack("<Q", header), struct.unpack("<I", data[offset + 8:offset + 12])
    if header_crc != masked_crc32c(header):
      raise ValueError(f"{path}: damaged record at byte {offset}")
    if offset + 16 + length > len(data):
      return  # a last record cut off by a kill, as TensorBoard also ignores it
    payload = data[offset + 12:offset + 12 + length]
    (payload_crc,) = struct.unpack("<I", data[offset + 12 + length:offset + 16 + length])
    if payload_crc != masked_crc32c(payload):
      raise ValueError(f"{path}: damaged record at byte {offset}")
    yield payload
    offset += 16 + length
