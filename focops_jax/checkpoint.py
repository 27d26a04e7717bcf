"""Checkpoints of a whole training run (orbax-checkpoint), restored bit for bit, refused when they do not fit.

    checkpoints = Checkpointer(os.path.join(run_dir, "checkpoints"))
    checkpoints.save(step, state, history, meta)        # state: any pytree of arrays (typed PRNG keys too)
    restored = checkpoints.restore(template, expected)  # template: jax.eval_shape of the state
    restored.state, restored.history, restored.meta

Layout of one checkpoint, `<directory>/<step>/` (orbax writes `<step>.orbax-checkpoint-tmp` and renames it
when complete, so a process killed mid-save leaves no half checkpoint that could be taken for a whole one):

    state/    the state's leaves, flattened and named leaf_00000, leaf_00001, ... (typed PRNG keys as their
              raw key data); the tree paths, shapes and dtypes are in meta["state_layout"]
    history/  the metrics so far (a dict of arrays, nested one level for sweeps)
    meta/     JSON: format version, kind ("train" or "sweep"), the config and whatever else identifies the run,
              the iteration, package versions

A checkpoint is restored only into a run of the same kind, config and identity (`expected`), the same format
version and the same state layout; otherwise `CheckpointMismatch` says which fields differ.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import shutil
import tempfile
import time
from typing import Any, Callable, Mapping

import jax
import numpy as np

from focops_jax import names
from focops_jax.metadata import versions
from focops_jax.outputs import jsonable

# Bump when what a checkpoint holds or how it is laid out changes; older checkpoints are then refused.
FORMAT_VERSION = 1
ITEMS = ("state", "history", "meta")  # orbax reserves the item name "metrics"
_EMPTY_HISTORY = "_empty"


@contextlib.contextmanager
def _quiet_absl():
  logger = logging.getLogger("absl")
  level = logger.level
  logger.setLevel(logging.ERROR)
  try:
    yield
  finally:
    logger.setLevel(level)


class CheckpointMismatch(ValueError):
  """A checkpoint that exists but belongs to another run, config, kind, format or state layout."""


class NoCheckpoint(ValueError):
  """No complete checkpoint where one was asked for."""


@dataclasses.dataclass(frozen=True)
class Restored:
  step: int
  state: Any                    # the template's pytree type, leaves on the default device
  history: dict[str, Any]       # numpy arrays
  meta: dict[str, Any]


def chunk_size(num_iterations: int, wanted: int, done: int = 0) -> int:
  """Iterations per compiled chunk: the largest divisor of num_iterations (and of `done`, where a resumed
  run starts) that is <= wanted, so every chunk reuses one program and a resumed run keeps the chunk
  boundaries of the uninterrupted one."""
  wanted = max(1, min(wanted, num_iterations))
  return max(d for d in range(1, wanted + 1) if num_iterations % d == 0 and done % d == 0)


def checkpoint_due(done: int, last_saved: int, chunk: int, every: int, total: int) -> bool:
  """At a chunk boundary: save now if waiting for the next boundary would put more than `every` iterations
  since the last checkpoint (so at most `every` iterations are ever lost), and always at the end."""
  return every > 0 and (done == total or done - last_saved + chunk > every)


def elapsed_s(earlier_s: float | None, seconds: float) -> float | None:
  """A run's wall time over all its processes: `earlier_s` (the restored checkpoint's meta["elapsed_s"], 0 for
  a fresh run, None where the checkpoint predates that field, which leaves the total unknown) plus this
  process's `seconds`."""
  return None if earlier_s is None else earlier_s + seconds


def _is_key(leaf: Any) -> bool:
  return jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def state_layout(tree: Any) -> list[dict[str, Any]]:
  """Path, shape and dtype of every leaf (arrays or ShapeDtypeStructs): what must match to restore."""
  return [{"path": jax.tree_util.keystr(path, simple=True, separator="/"), "shape": list(leaf.shape),
           "dtype": str(leaf.dtype)} for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]]


def _leaf_name(index: int) -> str:
  return f"leaf_{index:05d}"


def _to_host(tree: Any) -> tuple[dict[str, np.ndarray], list[str | None]]:
  """Flat {leaf_i: numpy array}; typed keys become their key data, with the impl name returned beside."""
  flat, impls = {}, []
  for index, leaf in enumerate(jax.tree.leaves(tree)):
    if _is_key(leaf):
      impls.append(str(jax.random.key_impl(leaf)))
      leaf = jax.random.key_data(leaf)
    else:
      impls.append(None)
    array = np.asarray(jax.device_get(leaf))
    if array.size:  # orbax refuses zero-size arrays (e.g. MJX's empty act/contact fields); the layout rebuilds them
      flat[_leaf_name(index)] = array
  return flat, impls


def _saved_array(state_items: Any, index: int, entry: Mapping[str, Any]) -> np.ndarray:
  """Leaf `index` as saved, or the empty array its layout describes (zero-size leaves are not saved)."""
  shape = tuple(entry["shape"])
  if int(np.prod(shape)) == 0:
    dtype = "uint32" if entry.get("key_impl") else entry["dtype"]
    return np.zeros(shape + ((2,) if entry.get("key_impl") else ()), dtype=dtype)
  return np.asarray(state_items[_leaf_name(index)])


def _describe_differences(kind: str, found: Mapping[str, Any], wanted: Mapping[str, Any],
                          may_grow: tuple[str, ...] = ()) -> list[str]:
  lines = []
  for name in sorted(set(found) | set(wanted)):
    if name in may_grow and name in found and name in wanted and found[name] <= wanted[name]:
      continue
    if name not in found:
      lines.append(f"{kind}.{name}: not in the checkpoint (written by another version?); this run has "
                   f"{wanted[name]!r}")
    elif name not in wanted:
      lines.append(f"{kind}.{name}: the checkpoint has {found[name]!r}; this run has no such field")
    elif found[name] != wanted[name]:
      lines.append(f"{kind}.{name}: checkpoint {found[name]!r}, this run {wanted[name]!r}")
  return lines


# Identity entries added after checkpoints were first written: a checkpoint without one is not refused for it.
OPTIONAL_IDENTITY = ("physics_model",)


def same_identity(stored: Mapping[str, Any], expected: Mapping[str, Any]) -> bool:
  """`stored` (a finished run's recorded identity) is `expected`, but for `OPTIONAL_IDENTITY` entries it lacks."""
  return {k: v for k, v in expected.items() if k in stored or k not in OPTIONAL_IDENTITY} == dict(stored)


def check_compatible(meta: Mapping[str, Any], expected: Mapping[str, Any], where: str,
                     may_grow: tuple[str, ...] = ()) -> None:
  """Refuse a checkpoint whose format version, kind or identity (config, grid, ...) differs from `expected`
  (a dict with "kind" and any JSON-able fields, compared after `jsonable`). The config fields in `may_grow`
  may be smaller in the checkpoint than in `expected` (a run extended: `--total-samples` raised)."""
  version = meta.get("format_version")
  if version != FORMAT_VERSION:
    raise CheckpointMismatch(f"{where}: checkpoint format version {version!r}, this code reads version "
                             f"{FORMAT_VERSION}; resume it with the version that wrote it or start a new run")
  if meta.get("kind") != expected["kind"]:
    raise CheckpointMismatch(f"{where}: this is a {meta.get('kind')!r} checkpoint, not a {expected['kind']!r} "
                             "one")
  lines = []
  for field, wanted in expected.items():
    if field == "kind" or (field in OPTIONAL_IDENTITY and field not in meta.get("identity", {})):
      continue
    wanted, found = jsonable(wanted), meta.get("identity", {}).get(field)
    if isinstance(wanted, dict) and isinstance(found, dict):
      lines += _describe_differences(field, found, wanted, may_grow if field == "config" else ())
    elif found != wanted:
      lines.append(f"{field}: checkpoint {found!r}, this run {wanted!r}")
  if lines:
    raise CheckpointMismatch(f"{where} was written by a different run; differing fields:\n  " + "\n  ".join(lines)
                             + "\nresume with the same settings, or start the new run in another folder")


class Checkpointer:
  """A run's checkpoint folder. Saves are synchronous: when `save` returns, the step is complete on disk."""

  def __init__(self, directory: str, *, max_to_keep: int = 2, read_only: bool = False):
    import orbax.checkpoint as ocp  # lazily: orbax is slow to import and only needed here

    self._ocp = ocp
    self.directory = os.path.abspath(directory)
    if read_only and not os.path.isdir(self.directory):
      raise NoCheckpoint(f"{self.directory}: no such folder, so no checkpoint to resume from")
    # cleanup_tmp_directories: a save killed half-way leaves `<step>.orbax-checkpoint-tmp`; drop it (it is
    # never taken for a checkpoint, and a later save of that step would trip over it).
    # In a job of several processes (focops_jax/multihost.py) only process 0 has a Checkpointer, of plain
    # host arrays: orbax is told so (no barriers with the others), and cannot then create the folder itself.
    local = {}
    if jax.distributed.is_initialized() and jax.process_count() > 1:
      me = jax.process_index()
      local["multiprocessing_options"] = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
      if not read_only:
        os.makedirs(self.directory, exist_ok=True)
    with _quiet_absl():  # read-only mode logs a warning per option it overrides
      options = ocp.CheckpointManagerOptions(
          max_to_keep=max_to_keep, create=not read_only and not local, read_only=read_only,
          cleanup_tmp_directories=not read_only, enable_async_checkpointing=False, **local)
      self._manager = ocp.CheckpointManager(self.directory, options=options, item_names=ITEMS)

  def steps(self) -> list[int]:
    """Complete checkpoints, oldest first."""
    self._manager.reload()
    return sorted(self._manager.all_steps())

  def latest_step(self) -> int | None:
    steps = self.steps()
    return steps[-1] if steps else None

  def save(self, step: int, state: Any, history: Mapping[str, Any], meta: Mapping[str, Any]) -> None:
    flat, impls = _to_host(state)
    layout = state_layout(state)
    for entry, impl in zip(layout, impls):
      entry["key_impl"] = impl
    doc = {"format_version": FORMAT_VERSION, **jsonable(dict(meta)), "step": int(step), "state_layout": layout,
           "versions": versions(), "backend": jax.default_backend(), "saved_at": time.time()}
    history = jax.tree.map(lambda x: np.asarray(jax.device_get(x)), dict(history))
    if not jax.tree.leaves(history):
      history = {_EMPTY_HISTORY: np.zeros((), np.int8)}  # orbax refuses an item without leaves
    ocp = self._ocp
    self._manager.save(int(step), args=ocp.args.Composite(
        state=ocp.args.StandardSave(flat), history=ocp.args.StandardSave(history), meta=ocp.args.JsonSave(doc)),
        force=True)
    self._manager.wait_until_finished()

  def read_meta(self, step: int | None = None) -> dict[str, Any]:
    step = self._require_step(step)
    return self._manager.restore(step, args=self._ocp.args.Composite(meta=self._ocp.args.JsonRestore())).meta

  def restore(self, template: Any, expected: Mapping[str, Any], step: int | None = None,
              may_grow: tuple[str, ...] = ()) -> Restored:
    """The newest complete checkpoint (or `step`) as `template`'s pytree (e.g. `jax.eval_shape(init, ...)`).

    Raises CheckpointMismatch where the checkpoint's format, kind, identity or state layout differ (bar
    growth of the `may_grow` config fields, as `check_compatible`)."""
    step = self._require_step(step)
    where = f"checkpoint {os.path.join(self.directory, str(step))}"
    meta = self.read_meta(step)
    check_compatible(meta, expected, where, may_grow)
    saved_layout = meta["state_layout"]
    wanted_layout = state_layout(template)
    strip = lambda layout: [(e["path"], e["shape"], e["dtype"]) for e in layout]
    if strip(saved_layout) != strip(wanted_layout):
      saved, wanted = strip(saved_layout), strip(wanted_layout)
      differences = [f"{a} vs {b}" for a, b in zip(saved, wanted) if a != b][:5]
      if len(saved) != len(wanted):
        differences.append(f"{len(saved)} leaves in the checkpoint, {len(wanted)} in this run's state")
      raise CheckpointMismatch(f"{where}: its training state has another layout (checkpoint vs this run: "
                               + "; ".join(differences) + "); it was written by other code")
    items = self._read_items(step)
    treedef = jax.tree.structure(template)
    leaves = []
    for index, (entry, wanted) in enumerate(zip(saved_layout, jax.tree.leaves(template))):
      array = _saved_array(items.state, index, entry)
      if entry.get("key_impl"):
        leaf = jax.random.wrap_key_data(array, impl=entry["key_impl"])
      else:
        leaf = jax.device_put(array)
      if leaf.dtype != wanted.dtype or tuple(leaf.shape) != tuple(wanted.shape):
        raise CheckpointMismatch(f"{where}: leaf {entry['path']} restored as {leaf.dtype}{list(leaf.shape)}, "
                                 f"this run needs {wanted.dtype}{list(wanted.shape)}")
      leaves.append(leaf)
    return Restored(step=step, state=jax.tree.unflatten(treedef, leaves), history=_history(items), meta=meta)

  def read(self, step: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any], dict[str, Any]]:
    """A checkpoint's raw contents, no template needed: {leaf path: numpy array (typed keys as key data)},
    the history and the meta."""
    items = self._read_items(self._require_step(step))
    arrays = {entry["path"]: _saved_array(items.state, index, entry)
              for index, entry in enumerate(items.meta["state_layout"])}
    return arrays, _history(items), items.meta

  def _read_items(self, step: int) -> Any:
    ocp = self._ocp
    return self._manager.restore(step, args=ocp.args.Composite(
        state=ocp.args.StandardRestore(), history=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()))

  def restore_newest(self, template: Any, expected: Mapping[str, Any], log=print,
                     may_grow: tuple[str, ...] = ()) -> Restored:
    """`restore` of the newest checkpoint that can be read. One that fails to read (a damaged disk, a
    truncated copy) is set aside with a warning and the one before it is tried; a checkpoint that reads
    but belongs to another run raises CheckpointMismatch at once."""
    steps = self.steps()
    if not steps:
      raise NoCheckpoint(f"{self.directory}: no complete checkpoint to resume from")
    for step in reversed(steps):
      try:
        return self.restore(template, expected, step, may_grow)
      except (CheckpointMismatch, NoCheckpoint):
        raise
      except Exception as error:  # noqa: BLE001 - any read failure: fall back to the previous checkpoint
        moved = self.set_aside(step)
        log(f"warning: checkpoint at step {step} cannot be read ({type(error).__name__}: {error}); moved to "
            f"{moved}, trying the one before")
    raise NoCheckpoint(f"{self.directory}: none of the checkpoints {steps} can be read")

  def set_aside(self, step: int) -> str:
    """Move a checkpoint that cannot be restored out of the way (kept for inspection, never deleted)."""
    source = os.path.join(self.directory, str(step))
    target = os.path.join(os.path.dirname(self.directory), f"unreadable-checkpoint-{step}-{int(time.time())}")
    shutil.move(source, target)
    self._manager.reload()
    return target

  def close(self) -> None:
    self._manager.close()

  def _require_step(self, step: int | None) -> int:
    steps = self.steps()
    if step is None:
      if not steps:
        raise NoCheckpoint(f"{self.directory}: no complete checkpoint to resume from")
      return steps[-1]
    if step not in steps:
      raise NoCheckpoint(f"{self.directory}: no complete checkpoint at step {step} (have {steps})")
    return step


def _history(items: Any) -> dict[str, Any]:
  """The saved metrics (a sweep's nested per group), those saved under older names under today's."""
  history = {k: v for k, v in jax.tree.map(np.asarray, dict(items.history)).items() if k != _EMPTY_HISTORY}
  return {k: names.current(v) if isinstance(v, Mapping) else v for k, v in names.current(history).items()}


def newest_step(directory: str) -> int | None:
  """The newest complete checkpoint in `directory` without creating anything; None if there is none."""
  if not os.path.isdir(directory):
    return None
  checkpoints = Checkpointer(directory, read_only=True)
  try:
    return checkpoints.latest_step()
  finally:
    checkpoints.close()


def newest_meta(directory: str, out_flag: str = "--out") -> dict[str, Any]:
  """The meta of the newest complete checkpoint in `directory`, for --resume; NoCheckpoint if there is none."""
  step = newest_step(directory)
  if step is None:
    raise NoCheckpoint(f"--resume: {directory} holds no complete checkpoint to resume from (is {out_flag} the "
                       "run's folder? was it run with --checkpoint-every 0, or killed before the first one?)")
  checkpoints = Checkpointer(directory, read_only=True)
  try:
    return checkpoints.read_meta(step)
  finally:
    checkpoints.close()


def check_run_folder(directory: str, *, resume: bool, expected: Mapping[str, Any], out_flag: str = "--out",
                     may_grow: tuple[str, ...] = ()) -> dict[str, Any] | None:
  """Before anything is computed: with `resume`, the newest checkpoint's meta, checked against `expected`
  (`may_grow` as for `check_compatible`); without, refuse a folder that already holds checkpoints (they would
  be mixed with a new run's)."""
  if resume:
    meta = newest_meta(directory, out_flag)
    check_compatible(meta, expected, f"--resume: checkpoint {os.path.join(directory, str(meta['step']))}",
                     may_grow)
    return meta
  step = newest_step(directory)
  if step is not None:
    raise ValueError(f"{out_flag}: {os.path.dirname(directory)} already holds a run with checkpoints (newest: "
                     f"step {step}); pass --resume to continue it, or choose another {out_flag} (or delete "
                     f"{directory} to start over)")
  return None


# What `focops train` and `focops sweep` write in their folder (and `focops eval` by default): a folder that
# holds any of them holds a run, which a new run writes over only with --force. results.csv: an older
# version's sweep (now results.csv.gz), set aside as well.
RUN_FILES = ("config.json", "config.toml", "provenance.json", "metrics.csv", "metrics.json", "params.npz",
             "summary.json", "curves.png", "failure.json", "failure-superseded.json", "eval.json", "results.csv.gz",
             "results.csv", "summary.csv", "sweep.json", "checkpoints", "policies", "tb")


def run_files(folder: str) -> list[str]:
  """The `RUN_FILES` that `folder` holds."""
  return [name for name in RUN_FILES if os.path.lexists(os.path.join(folder, name))]


def check_new_run(folder: str, force: bool, flag: str = "--out") -> None:
  """Refuse to start a new run in a folder that holds one, unless `force`."""
  found = run_files(folder)
  if found and not force:
    raise ValueError(f"{flag}: {folder} already holds a run ({', '.join(found)}); pass --resume to continue it, "
                     f"--force to start anew (its files are moved to superseded-<time>/ there), or choose another "
                     f"{flag}")


def set_aside_run(folder: str, log: Callable[[str], None]) -> str | None:
  """Move the earlier run's `RUN_FILES` in `folder` to `folder/superseded-<time>/` (--force): a new run's
  files are never mixed with an old run's (its checkpoints taken for the new run's, its params.npz read with
  the new config), and nothing is deleted. Other files stay. Returns the folder they went to (None: none)."""
  found = run_files(folder)
  if not found:
    return None
  target = os.path.join(folder, time.strftime("superseded-%Y%m%d-%H%M%S"))
  while os.path.exists(target):  # two in one second
    target += "-1"
  os.makedirs(target)
  for name in found:
    shutil.move(os.path.join(folder, name), os.path.join(target, name))
  log(f"--force: the earlier run's files in {folder} are moved to {target}")
  return target


def check_writable_dir(path: str, flag: str) -> str:
  """`path` as an absolute path, refused (a message naming `flag`) unless it is a folder, or can be made one,
  where files can be written. Nothing is created: the command makes the folder when it writes."""
  path = os.path.abspath(path)
  if os.path.exists(path) and not os.path.isdir(path):
    raise ValueError(f"{flag}: {path} exists and is not a folder")
  existing = path
  while not os.path.exists(existing):  # the nearest folder that exists: the one the command writes into
    existing = os.path.dirname(existing)
  if not os.path.isdir(existing):
    raise ValueError(f"{flag}: cannot write to {path}: {existing} is a file")
  try:  # a probe file, removed at once: permissions, a read-only mount
    fd, probe = tempfile.mkstemp(dir=existing, prefix=".write-test-")
    os.close(fd)
    os.unlink(probe)
  except OSError as error:
    raise ValueError(f"{flag}: cannot write to {path}: {error.strerror or error}") from None
  return path
