"""One sweep as N processes of one job (several hosts), through JAX's own distributed runtime.

    launch = launch_from("env", "10.0.0.1:1234", num_processes=2, process_id=0)  # or "auto": SLURM, Open MPI
    initialize(launch)            # jax.distributed.initialize, before JAX touches a device; None: one process

After `initialize`, `jax.devices()` lists every process's devices and `focops_jax.sweep.run_sweep` spreads
the runs axis over all of them (a global mesh); each process steps its own runs. What crosses processes,
all of it through these helpers (collectives every process calls at the same point):

- `gather`: global arrays to full host arrays on every process (the metrics after each chunk, the state at
  a checkpoint). The gather after each chunk is also how a process that died is noticed: it fails, and the
  survivors raise `PeerLost` there, at their next chunk.
- `put`: host arrays (identical on every process) onto a global sharding; each process fills its shards.
- `agreed`: process 0 alone runs something (reads the out folder, restores a checkpoint) and every process
  gets its result, or the same error.
- `any_process`: a stop asked on one process (SIGTERM) stops them all at the same chunk.

Process 0 (`is_writer`) alone touches the sweep folder: its checkpoints hold plain full arrays, so the folder
is exactly a one-process sweep's and resumes on any process count. The other processes need no shared
filesystem. With one process (no `initialize`) every helper is the identity and nothing is contacted.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import sys
from typing import Any, Callable, Mapping

import jax
import numpy as np

# The launch, read when the flags leave it out. FOCOPS_* first, then torchrun's names.
ENV_MODE = "FOCOPS_DISTRIBUTED"                # "env" or "auto"; unset or "off": one process
ENV_COORDINATOR = "FOCOPS_COORDINATOR"         # host:port of process 0's coordinator
ENV_NUM_PROCESSES = "FOCOPS_NUM_PROCESSES"
ENV_PROCESS_ID = "FOCOPS_PROCESS_ID"
ENV_HEARTBEAT = "FOCOPS_HEARTBEAT_TIMEOUT"     # seconds without a heartbeat before a process counts as dead
ENV_INIT_TIMEOUT = "FOCOPS_INIT_TIMEOUT"       # seconds to wait for every process to join
TORCHRUN = {"coordinator": ("MASTER_ADDR", "MASTER_PORT"), "num_processes": "WORLD_SIZE", "process_id": "RANK"}
MODES = ("off", "env", "auto")

# Exit code of a process whose job lost another process (a host died, a task was killed): the newest
# complete checkpoint is intact and `--resume` (on any process count) continues from it.
EXIT_PEER_LOST = 5


class PeerLost(RuntimeError):
  """A collective failed: another process of the job died or cannot be reached."""


@dataclasses.dataclass(frozen=True)
class Launch:
  """How this process joins its job: explicit (`coordinator`, `num_processes`, `process_id`) or, with
  `auto`, whatever JAX's cluster detection finds (SLURM's srun, Open MPI's mpirun, Kubernetes, TPU pods)."""

  auto: bool = False
  coordinator: str | None = None
  num_processes: int | None = None
  process_id: int | None = None
  heartbeat_timeout_s: int = 100   # JAX's defaults
  init_timeout_s: int = 300

  def describe(self) -> str:
    if self.auto:
      return "cluster auto-detection"
    return f"process {self.process_id} of {self.num_processes}, coordinator {self.coordinator}"


def launch_from(mode: str | None = None, coordinator: str | None = None, num_processes: int | None = None,
                process_id: int | None = None, environ: Mapping[str, str] | None = None) -> Launch | None:
  """The launch from the flags, then the environment; None: one process (the default: nothing is contacted).
  A mode left out is FOCOPS_DISTRIBUTED's, else "env" when any of the three flags is given, else "off"."""
  environ = os.environ if environ is None else environ
  if mode is None:
    mode = environ.get(ENV_MODE) or ("env" if (coordinator, num_processes, process_id) != (None,) * 3 else "off")
  if mode not in MODES:
    raise ValueError(f"--distributed: expected one of {', '.join(MODES)}, got {mode!r}")
  timeouts = {"heartbeat_timeout_s": _env_int(environ, ENV_HEARTBEAT, 100, 1),
              "init_timeout_s": _env_int(environ, ENV_INIT_TIMEOUT, 300, 1)}
  if mode == "off":
    if (coordinator, num_processes, process_id) != (None,) * 3:
      raise ValueError("--coordinator, --num-processes and --process-id need --distributed env (or leave "
                       "--distributed out)")
    return None
  if mode == "auto":
    return Launch(auto=True, coordinator=coordinator, num_processes=num_processes, process_id=process_id,
                  **timeouts)
  if coordinator is None:
    coordinator = environ.get(ENV_COORDINATOR)
  if coordinator is None and all(name in environ for name in TORCHRUN["coordinator"]):
    coordinator = ":".join(environ[name] for name in TORCHRUN["coordinator"])
  if num_processes is None:
    num_processes = _env_int(environ, ENV_NUM_PROCESSES, None, 1) or _env_int(environ, TORCHRUN["num_processes"], None, 1)
  if process_id is None:
    process_id = _env_int(environ, ENV_PROCESS_ID, None, 0)
    if process_id is None:
      process_id = _env_int(environ, TORCHRUN["process_id"], None, 0)
  missing = [f"{flag} (or {env})" for flag, env, value in (
      ("--coordinator", f"{ENV_COORDINATOR}, or MASTER_ADDR and MASTER_PORT", coordinator),
      ("--num-processes", f"{ENV_NUM_PROCESSES} or WORLD_SIZE", num_processes),
      ("--process-id", f"{ENV_PROCESS_ID} or RANK", process_id)) if value is None]
  if missing:
    raise ValueError("--distributed env: missing " + "; ".join(missing))
  host, sep, port = coordinator.rpartition(":")
  if not sep or not host or not port.isdigit():
    raise ValueError(f"--coordinator: expected HOST:PORT (process 0's address), got {coordinator!r}")
  if num_processes < 1 or not 0 <= process_id < num_processes:
    raise ValueError(f"--process-id: expected 0 <= id < --num-processes ({num_processes}), got {process_id}")
  return Launch(coordinator=coordinator, num_processes=num_processes, process_id=process_id, **timeouts)


def _env_int(environ: Mapping[str, str], name: str, default: int | None, minimum: int) -> int | None:
  text = environ.get(name)
  if text is None or text == "":
    return default
  try:
    value = int(text)
  except ValueError:
    raise ValueError(f"{name}: expected a whole number, got {text!r}") from None
  if value < minimum:
    raise ValueError(f"{name}: expected a number >= {minimum}, got {value}")
  return value


def initialize(launch: Launch | None) -> None:
  """Join the job (`jax.distributed.initialize`), once; must come before JAX uses a device. None: nothing."""
  if launch is None or jax.distributed.is_initialized():
    return
  kwargs: dict[str, Any] = dict(initialization_timeout=launch.init_timeout_s,
                                heartbeat_timeout_seconds=launch.heartbeat_timeout_s)
  if not launch.auto:
    kwargs.update(coordinator_address=launch.coordinator, num_processes=launch.num_processes,
                  process_id=launch.process_id)
  else:
    kwargs.update({k: v for k, v in (("coordinator_address", launch.coordinator),
                                     ("num_processes", launch.num_processes),
                                     ("process_id", launch.process_id)) if v is not None})
  try:
    jax.distributed.initialize(**kwargs)
  except (RuntimeError, ValueError) as error:  # a backend already started, nothing detected, a timeout
    raise ValueError(f"--distributed: cannot join the job ({launch.describe()}): {error}") from None


def active() -> bool:
  """Whether this process is one of several (after `initialize`)."""
  return jax.distributed.is_initialized() and jax.process_count() > 1


def is_writer() -> bool:
  """Whether this process writes the job's files: process 0 (and a process on its own)."""
  return not active() or jax.process_index() == 0


def where() -> str:
  return f"process {jax.process_index()} of {jax.process_count()}" if active() else "process 0 of 1"


def _collective(what: str, fn: Callable[[], Any]) -> Any:
  try:
    return fn()
  except Exception as error:  # noqa: BLE001 - a gloo/NCCL/gRPC error of a collective whose peer is gone
    raise PeerLost(f"{where()}: {what} failed, so another process of the job has died or cannot be reached "
                   f"({type(error).__name__}: {str(error).splitlines()[0][:300]})") from error


def _is_key(leaf: Any) -> bool:
  return hasattr(leaf, "dtype") and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)


def gather(tree: Any, what: str = "the gather of the runs' results") -> Any:
  """Global arrays as full arrays on every process: numpy, typed PRNG keys as keys on the local device."""
  if not active():
    return tree
  from jax.experimental import multihost_utils

  def one(leaf):
    if _is_key(leaf):
      data = np.asarray(multihost_utils.process_allgather(jax.random.key_data(leaf), tiled=True))
      return jax.random.wrap_key_data(data, impl=jax.random.key_impl(leaf))
    if isinstance(leaf, jax.Array) and not leaf.is_fully_addressable:
      return np.asarray(multihost_utils.process_allgather(leaf, tiled=True))
    return np.asarray(jax.device_get(leaf))

  return _collective(what, lambda: jax.tree.map(one, tree))


def put(tree: Any, sharding: jax.sharding.Sharding) -> Any:
  """Host arrays (the same on every process) as global arrays of `sharding`, each process filling its own
  shards; one process: `jax.device_put`."""
  if not active():
    return jax.device_put(tree, sharding)

  def one(leaf):
    if _is_key(leaf):
      return jax.random.wrap_key_data(one(jax.random.key_data(leaf)), impl=jax.random.key_impl(leaf))
    host = np.asarray(jax.device_get(leaf))
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])

  return jax.tree.map(one, tree)


def any_process(flag: bool) -> bool:
  """Whether `flag` holds on any process (all of them call this at the same point)."""
  if not active():
    return flag
  from jax.experimental import multihost_utils

  flags = _collective("the stop check", lambda: multihost_utils.process_allgather(np.array([bool(flag)], np.int32)))
  return bool(np.any(flags))


_KNOWN_ERRORS: dict[str, type[Exception]] = {}


def agreed(fn: Callable[[], Any], what: str = "sharing process 0's reading of the sweep folder") -> Any:
  """`fn()` run by process 0 alone, its result (anything picklable) or its ValueError given to every process,
  so that they all go on, or all fail with process 0's message. One process: `fn()`."""
  if not active():
    return fn()
  from jax.experimental import multihost_utils

  payload = b""
  if is_writer():
    try:
      outcome = ("ok", fn())
    except ValueError as error:
      outcome = ("error", (type(error).__module__, type(error).__qualname__, str(error)))
    payload = pickle.dumps(outcome)
  size = int(_collective(what, lambda: multihost_utils.broadcast_one_to_all(np.array(len(payload), np.int32))))
  data = np.frombuffer(payload, np.uint8) if is_writer() else np.zeros(size, np.uint8)
  data = _collective(what, lambda: np.asarray(multihost_utils.broadcast_one_to_all(data)))
  kind, value = pickle.loads(np.asarray(data, np.uint8).tobytes())
  if kind == "ok":
    return value
  module, name, message = value
  error_type = getattr(sys.modules.get(module), name, ValueError)
  raise (error_type if isinstance(error_type, type) and issubclass(error_type, ValueError) else ValueError)(message)


def portable(tree: Any) -> tuple[list[np.ndarray], list[str | None]]:
  """A pytree's leaves as picklable host arrays (typed keys as key data, their impl names beside)."""
  leaves = jax.tree.leaves(tree)
  impls = [str(jax.random.key_impl(leaf)) if _is_key(leaf) else None for leaf in leaves]
  data = [np.asarray(jax.device_get(jax.random.key_data(leaf) if _is_key(leaf) else leaf)) for leaf in leaves]
  return data, impls


def from_portable(leaves: tuple[list[np.ndarray], list[str | None]], template: Any) -> Any:
  """`portable`'s leaves back in `template`'s pytree (e.g. `jax.eval_shape` of the state)."""
  data, impls = leaves
  return jax.tree.unflatten(jax.tree.structure(template),
                            [jax.random.wrap_key_data(d, impl=i) if i else d for d, i in zip(data, impls)])


def exit_now(message: str, code: int = EXIT_PEER_LOST) -> None:
  """Print `message` and end this process at once: JAX's own shutdown would wait for the lost process
  (up to its heartbeat timeout) and then abort with a C++ trace that buries the message."""
  print(message, file=sys.stderr, flush=True)
  sys.stdout.flush()
  os._exit(code)
