"""Env-only stepping speed of every task: `jit(vmap(step))` in a `lax.scan`, auto-reset on.

    python -m benchmarks.envs                       # CPU: widths 1, 8, 64
    python -m benchmarks.envs --widths 1 64 1024 4096 16384 --steps 1000   # GPU

Actions are fixed random vectors per env (the upper bound of training speed: no policy, no learning).
Compile time (lower + compile) is reported apart from run time. Rows go to
benchmarks/results/<device-slug>.json with kind "env_only".
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import os
import sys
import time

import jax
import jax.numpy as jnp

import envs_mjx
from benchmarks import results_io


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


def prepare(name: str, num_envs: int, num_steps: int, overrides: dict | None = None,
            full_forward_reset: bool = False, newton_loop: str | None = None) -> dict:
  """Builds and compiles one (task, width) program: the timed part is `time_prepared`'s."""
  from focops_jax.envs import make_env  # the MJX tasks plus any registered extra env (probe envs)

  env = make_env(name, **(overrides or {}))
  if full_forward_reset:  # A/B: the auto-reset runs brax's full mjx.forward (see SafeMjxEnv.pipeline_init)
    env.unwrapped.full_forward_on_reset = True
  if newton_loop is not None:  # A/B: MJX's Newton while_loop as a fixed-length scan (SafeMjxEnv.newton_loop)
    env.unwrapped.newton_loop = newton_loop
  keys = jax.random.split(jax.random.key(0), num_envs)
  actions = jax.random.uniform(jax.random.key(1), (num_envs, env.action_size), minval=-1.0, maxval=1.0)
  step = jax.vmap(env.step)

  def rollout(state):
    def body(state, _):
      state = step(state, actions)
      return state, state.done.sum()
    state, dones = jax.lax.scan(body, state, None, length=num_steps)
    return state, dones.sum()

  state = jax.jit(jax.vmap(env.reset))(keys)
  jax.block_until_ready(state)
  t0 = time.perf_counter()
  compiled = jax.jit(rollout).lower(state).compile()
  compile_s = time.perf_counter() - t0
  tag = results_io.join_tags("full_forward_reset" if full_forward_reset else None, newton_tag(newton_loop))
  row = dict(kind="env_only", env=name, num_envs=num_envs, num_runs=1, unroll_length=num_steps,
             batch_size=num_envs * num_steps, compile_s=compile_s,
             **({"env_overrides": overrides} if overrides else {}),
             **({"tag": tag} if tag else {}))
  return dict(compiled=compiled, state=state, row=row)


def time_prepared(prepared: dict, repeats: int = 2, lock_path: str | None = None) -> dict:
  compiled, state, row = prepared["compiled"], prepared["state"], dict(prepared["row"])
  with exclusive(lock_path):
    state, _ = compiled(state)  # warm-up
    jax.block_until_ready(state)
    best = float("inf")
    for _ in range(repeats):
      t0 = time.perf_counter()
      state, episodes = compiled(state)
      jax.block_until_ready(state)
      best = min(best, time.perf_counter() - t0)
  return dict(row, steps_per_sec=row["batch_size"] / best, run_s=best, episodes_ended=int(episodes))


def newton_tag(newton_loop: str | None) -> str | None:
  """The row label of a Newton-loop A/B arm; MJX's own while loop (the default) needs none."""
  return None if newton_loop in (None, "while") else f"newton_{newton_loop}"


def measure(name: str, num_envs: int, num_steps: int, repeats: int = 2, lock_path: str | None = None,
            overrides: dict | None = None, full_forward_reset: bool = False, newton_loop: str | None = None) -> dict:
  return time_prepared(prepare(name, num_envs, num_steps, overrides, full_forward_reset, newton_loop), repeats,
                       lock_path)


def wait_at_barrier(spec: str, timeout_s: float) -> bool:
  """`DIR:N`: mark this process ready in DIR and wait until N processes are (True), or until timeout_s."""
  folder, _, count = spec.rpartition(":")
  if not folder or not count.isdigit() or int(count) < 1:
    raise ValueError(f"--barrier takes DIR:N with N >= 1, got {spec!r}")
  os.makedirs(folder, exist_ok=True)
  with open(os.path.join(folder, f"{os.getpid()}.ready"), "w"):
    pass
  deadline = time.monotonic() + timeout_s
  while time.monotonic() < deadline:
    if sum(f.endswith(".ready") for f in os.listdir(folder)) >= int(count):
      return True
    time.sleep(0.5)
  return False


def main(argv=None) -> int:
  results_io.without_persistent_cache()  # compile_s is always a real compile
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--envs", nargs="*", default=None, help="task names (default: all)")
  parser.add_argument("--widths", nargs="*", type=int, default=None,
                      help="num_envs values (default: 1 8 64 on CPU, 1 64 1024 4096 16384 on GPU)")
  parser.add_argument("--steps", type=int, default=None, help="steps per scan (default 100 CPU / 1000 GPU)")
  parser.add_argument("--out", default=None, help="results JSON (default benchmarks/results/<device>.json)")
  parser.add_argument("--repeats", type=int, default=2, help="timed runs after the warm-up (best is kept)")
  parser.add_argument("--lock", default=None,
                      help="file lock serialising the timed sections of parallel benchmark processes")
  parser.add_argument("--tag", default=None, help="a label kept in each row (e.g. the XLA flags of an A/B)")
  parser.add_argument("--full-forward-reset", action="store_true",
                      help="auto-resets run the full mjx.forward (the A/B of the light reset; rows tagged)")
  parser.add_argument("--newton-loop", choices=("while", "scan"), default=None,
                      help="MJX's Newton solve as its while_loop or as a fixed-length scan (rows tagged newton_scan)")
  parser.add_argument("--barrier", default=None, metavar="DIR:N",
                      help="compile every program first, then wait until N processes have done so (files in DIR)"
                           " before timing: the timed sections then share the host with no compile")
  parser.add_argument("--barrier-timeout", type=float, default=900.0, help="seconds to wait at the barrier")
  parser.add_argument("--override", nargs="*", default=[], help="task config overrides, NAME=VALUE (in the row)")
  args = parser.parse_args(argv)
  from benchmarks.profile_iteration import _parse_overrides
  overrides = _parse_overrides(args.override)
  on_cpu = jax.devices()[0].platform == "cpu"
  names = args.envs or list(envs_mjx.names())
  widths = args.widths or ([1, 8, 64] if on_cpu else [1, 64, 1024, 4096, 16384])
  num_steps = args.steps or (100 if on_cpu else 1000)
  out = args.out or results_io.default_results_path()
  print(f"device: {results_io.device_name()}  steps/scan: {num_steps}  -> {out}", flush=True)
  print(f"{'task':<18}{'num_envs':>9}{'steps/s':>14}{'compile s':>11}", flush=True)
  settings = [(name, width) for name in names for width in widths]
  build = lambda name, width: prepare(name, width, num_steps, overrides, args.full_forward_reset, args.newton_loop)
  quiet = None
  if args.barrier:  # compile everything first; time only once every sibling process has compiled too
    prepared = [build(name, width) for name, width in settings]
    quiet = wait_at_barrier(args.barrier, args.barrier_timeout)
  for i, (name, width) in enumerate(settings):
    row = time_prepared(prepared[i] if args.barrier else build(name, width), args.repeats, args.lock)
    if args.tag:  # beside prepare's own tag, so a full-forward A/B under other flags stays its own row
      row["tag"] = results_io.join_tags(row.get("tag"), args.tag)
    if quiet is not None:
      row["quiet"] = quiet  # False: the barrier timed out, so other processes may still have been compiling
    print(f"{name:<18}{width:>9}{row['steps_per_sec']:>14,.0f}{row['compile_s']:>11.1f}", flush=True)
    with exclusive(args.lock):  # parallel processes share one results file
      results_io.merge_rows(out, [row])  # after each row: a killed run keeps what it measured
  return 0


if __name__ == "__main__":
  sys.exit(main())
