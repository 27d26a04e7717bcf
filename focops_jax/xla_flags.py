"""A workaround for an XLA CPU runtime hang of the humanoid tasks' multi-run programs.

On the CPU backend (jax/jaxlib 0.10.2, 2 cores) humanoid-speed's `gym` FOCOPS sweep of 3 vmapped runs never
finishes its first chunk: every XLA worker pool parked waiting for work (gdb: the Eigen intra-op pool,
"tf_foreach", the client's pool) and the main thread waiting on the chunk's result, 5 processes of 5 (with
`--xla_cpu_multi_thread_eigen=false` or `--xla_cpu_use_xnnpack=false` too), while 1 run finishes. With
`XLA_FLAGS=--xla_cpu_enable_concurrency_optimized_scheduler=false` it finishes (4 processes of 4, the last with
the flag set by `focops sweep` itself), with the 1-run programs' numbers: scheduling orders independent
operations, it changes no math. Passed as a per-program compiler option instead (`jax.jit(...,
compiler_options=...)`, on the init and chunk programs) it hung (3 of 3): XLA must read the flag from
XLA_FLAGS, which it reads once, when its backend starts.

For every task it would cost the others: hopper-speed's 4-run program ran 0.81x as fast on 2 CPU cores
without that scheduler (benchmarks/results, rows tagged "cpu_scheduler_*"), and no other task's program has
hung. So the commands that run several runs or episodes in one program (`focops sweep`, `focops paper` /
`python -m experiments.paper`, `python -m experiments.fidelity`, `python -m benchmarks.steps_per_sec`) call
`avoid_cpu_hang` with their tasks before JAX starts: the flag is set for the whole process when a humanoid
task is among them, unless the user's XLA_FLAGS names it (their choice wins). GPU compiles ignore `xla_cpu_*`
flags.
"""

from __future__ import annotations

import os
import sys
from typing import Iterable, Mapping, MutableMapping

CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"
# Tasks whose multi-run programs hung on the CPU with XLA's default (the humanoid model: 128 contact pairs,
# RK4; its Euler two-pair candidate ran); a prefix of the registered names.
HANG_PRONE_TASKS = ("humanoid-",)


def user_named(flag: str, environ: Mapping[str, str] | None = None) -> bool:
  """Whether XLA_FLAGS sets `flag` (`--flag=...` or `--flag`)."""
  flags = (os.environ if environ is None else environ).get("XLA_FLAGS", "")
  return any(part.split("=", 1)[0] == flag for part in flags.split())


def avoid_cpu_hang(envs: Iterable[str], environ: MutableMapping[str, str] | None = None) -> bool:
  """Adds `CPU_SCHEDULER_FLAG=false` to XLA_FLAGS when one of `envs` is hang-prone and XLA_FLAGS does not
  name the flag already; returns whether it did. Call it before JAX's backend starts (XLA reads XLA_FLAGS
  then, once): afterwards it only warns that the flag cannot apply."""
  environ = os.environ if environ is None else environ
  if not any(env.startswith(HANG_PRONE_TASKS) for env in envs) or user_named(CPU_SCHEDULER_FLAG, environ):
    return False
  from jax._src import xla_bridge  # no public "has the backend started" query

  if environ is os.environ and xla_bridge.backends_are_initialized():
    print(f"warning: JAX's backend started before the humanoid tasks' XLA CPU workaround could be set; on the "
          f"CPU their multi-run programs may hang: run with XLA_FLAGS={CPU_SCHEDULER_FLAG}=false "
          "(focops_jax/xla_flags.py)", file=sys.stderr, flush=True)
    return False
  environ["XLA_FLAGS"] = f"{environ.get('XLA_FLAGS', '')} {CPU_SCHEDULER_FLAG}=false".strip()
  return True
