"""Training speed side by side, one process, one device: env-only stepping, FOCOPS, brax PPO, scaling.

    python -m benchmarks.steps_per_sec                 # the suite for this device (CPU: tiny; GPU: full)
    python -m benchmarks.steps_per_sec --suite smoke   # seconds; CI runs it once

Rows (benchmarks/results/<device-slug>.json, see benchmarks/results_io.py):
  env_only  jit(vmap(step)) in a scan with a fresh random action every step and auto-reset (the upper bound)
  focops    FOCOPS training: batch samples x iterations / wall time, compile excluded (KL early stop off,
            so every epoch runs and the work equals brax PPO's)
  brax_ppo  brax.training.agents.ppo.train on the same MJX task and the same num_envs, unroll length,
            minibatch count and epochs (its own 'training/sps', eval and compile excluded)
  focops rows with num_runs > 1: a vmapped grid of runs at the paper's per-run settings; aggregate steps/s
  --layouts 32x64 128x16 256x8: those run rows at each rollout layout (envs x unroll steps), the minibatch
            size and epochs kept, so the batch's work is the same and only its shape changes (issue #46 item 4)
Every row carries the task's physics profile (`--physics`, envs_mjx/physics.py).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp

import envs_mjx
from envs_mjx.physics import PHYSICS
from benchmarks import envs as env_bench
from benchmarks import results_io
from benchmarks.common import exclusive
from focops_jax import grid, metadata, xla_flags


@dataclasses.dataclass(frozen=True)
class Setting:
  env: str
  num_envs: int
  unroll_length: int
  num_minibatches: int
  num_epochs: int
  physics: str = "gym"

  @property
  def batch_size(self) -> int:
    return self.num_envs * self.unroll_length


def _row(kind: str, s: Setting, steps_per_sec: float, compile_s: float, num_runs: int = 1, **extra) -> dict:
  return dict(kind=kind, env=s.env, num_envs=s.num_envs, num_runs=num_runs, unroll_length=s.unroll_length,
              batch_size=s.batch_size, num_minibatches=s.num_minibatches, num_epochs=s.num_epochs,
              steps_per_sec=steps_per_sec, compile_s=compile_s, num_devices=1, physics=s.physics, **extra)


def focops_config(s: Setting, iterations: int):
  from focops_jax.config import paper_config

  # delta = 1e9: no early stop, so FOCOPS does all num_epochs and its work matches brax PPO's.
  return paper_config(s.env, num_envs=s.num_envs, unroll_length=s.unroll_length,
                      minibatch_size=s.batch_size // s.num_minibatches, num_epochs=s.num_epochs,
                      total_samples=s.batch_size * iterations, delta=1e9, eta=1e9, physics=s.physics)


def measure_focops(s: Setting, iterations: int, num_runs: int = 1, lock_path: str | None = None) -> dict:
  from focops_jax.train import make_train

  trainer = make_train(focops_config(s, iterations))
  base = trainer.hparams()
  hp = grid.stack_hparams(base, [{"seed": i} for i in range(num_runs)])
  init = jax.jit(jax.vmap(lambda h: trainer.init(None, h)))
  run = jax.jit(jax.vmap(lambda st, h: trainer.run(st, h, num_iterations=iterations)), donate_argnums=0)
  state = init(hp)
  jax.block_until_ready(state)
  t0 = time.perf_counter()
  program = run.lower(state, hp).compile()
  compile_s = time.perf_counter() - t0
  with exclusive(lock_path):
    state, metrics = program(state, hp)  # warm-up
    jax.block_until_ready(metrics)
    t0 = time.perf_counter()
    state, metrics = program(state, hp)
    jax.block_until_ready(metrics)
    wall = time.perf_counter() - t0
  samples = num_runs * iterations * s.batch_size
  return _row("focops", s, samples / wall, compile_s, num_runs=num_runs, iterations=iterations, run_s=wall,
              epochs_mean=float(jnp.mean(metrics["epochs"])))


def measure_brax_ppo(s: Setting, iterations: int, lock_path: str | None = None) -> dict:
  if not hasattr(jax, "device_put_replicated"):  # removed from jax's namespace; brax 0.14.2 still calls it
    from jax._src import api as _api
    jax.device_put_replicated = _api.device_put_replicated
  from brax.training.agents.ppo import train as ppo

  env = envs_mjx.make(s.env, wrap=False, physics=s.physics)  # brax wraps the bare task with its own episode/auto-reset wrappers
  sps: list[float] = []

  def progress(step, metrics):
    if "training/sps" in metrics:
      sps.append(float(metrics["training/sps"]))
      if len(sps) == 2:  # both compiles are done: the steady epochs run holding the lock
        lock.enter_context(exclusive(lock_path))

  t0 = time.perf_counter()
  with contextlib.ExitStack() as lock:  # entered by `progress` once the compiles are done
    # 4 training epochs of `iterations` iterations each (num_evals - 1 = 4): brax compiles its training epoch
    # twice (the first call changes weak types / shardings), so only the epochs after the second are steady.
    ppo.train(environment=env, num_timesteps=4 * iterations * s.batch_size, num_evals=5, num_envs=s.num_envs,
              episode_length=1000, unroll_length=s.unroll_length, batch_size=s.num_envs // s.num_minibatches,
              num_minibatches=s.num_minibatches, num_updates_per_batch=s.num_epochs, learning_rate=3e-4,
              entropy_cost=0.0, discounting=0.99, normalize_observations=True, seed=0, progress_fn=progress,
              # No evaluator: its 1000-step episodes are sequential and launch-bound on a GPU (about 20 s per
              # eval at 16 envs on ant), outside the timed epochs but inside a call's time limit.
              run_evals=False)
  total = time.perf_counter() - t0
  # The last epoch is steady state (its first two include the compiles); every epoch's value is kept.
  return _row("brax_ppo", s, sps[-1], compile_s=float("nan"), iterations=iterations, total_s_incl_compile=total,
              sps_per_epoch=sps)


def layout_setting(paper: Setting, num_envs: int, unroll: int) -> Setting:
  """The paper's per-run setting collected as `num_envs` x `unroll`, with its minibatch size and epochs."""
  minibatch = paper.batch_size // paper.num_minibatches
  batch = num_envs * unroll
  if batch % minibatch:
    raise ValueError(f"layout {num_envs}x{unroll}: its batch of {batch} is not a multiple of the minibatch "
                     f"size {minibatch}")
  return dataclasses.replace(paper, num_envs=num_envs, unroll_length=unroll, num_minibatches=batch // minibatch)


def suite(name: str) -> dict[str, Any]:
  if name == "smoke":  # CI: a probe env (no MJX compile), every code path once
    return dict(env="probe-speed", widths=[4], unroll=8, minibatches=2, epochs=2, iterations=2,
                env_steps=20, runs=[2], brax=False, paper_runs_iterations=1,
                paper=Setting("probe-speed", 4, 16, 2, 2))
  if name == "cpu":
    return dict(env="hopper-speed", widths=[8, 32], unroll=16, minibatches=4, epochs=4, iterations=4,
                env_steps=100, runs=[1, 4], brax=True, paper_runs_iterations=2,
                paper=Setting("hopper-speed", 32, 64, 32, 10))
  return dict(env="ant-speed", widths=[256, 1024, 4096], unroll=10, minibatches=32, epochs=4, iterations=20,
              env_steps=1000, runs=[1, 8, 32, 128], brax=True, paper_runs_iterations=10,
              paper=Setting("ant-speed", 32, 64, 32, 10))


def main(argv=None) -> int:
  results_io.without_persistent_cache()  # compile_s is always a real compile
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--suite", choices=("smoke", "cpu", "gpu"), default=None,
                      help="default: gpu on an accelerator, else cpu")
  parser.add_argument("--env", default=None)
  parser.add_argument("--skip", nargs="*", default=(), choices=("env_only", "focops", "brax_ppo", "runs"))
  parser.add_argument("--out", default=None)
  parser.add_argument("--widths", type=int, nargs="*", default=None, help="num_envs values (default: the suite's)")
  parser.add_argument("--runs", type=int, nargs="*", default=None, help="vmapped run counts (default: the suite's)")
  parser.add_argument("--layouts", nargs="*", default=None,
                      help="rollout layouts ENVSxSTEPS for the run rows, minibatch size and epochs kept (default: "
                           "the suite's paper setting, e.g. 32x64)")
  parser.add_argument("--lock", default=None,
                      help="file lock serialising the timed sections of parallel benchmark processes")
  parser.add_argument("--env-steps", type=int, default=None, help="steps per env-only scan (default: the suite's)")
  parser.add_argument("--iterations", type=int, default=None,
                      help="timed training iterations of FOCOPS (the width rows and the vmapped-runs rows) and of each "
                           "brax PPO epoch (default: the suite's)")
  parser.add_argument("--newton-loop", choices=("while", "scan"), default=None,
                      help="every MJX task of this process solves with MJX's Newton while_loop or a fixed-length "
                           "scan (SafeMjxEnv.newton_loop; rows tagged newton_scan)")
  parser.add_argument("--critics", choices=("separate", "stacked"), default="separate",
                      help="V and V_C as two steps or stacked into one vmapped step (focops_jax/critics.py "
                           "STACK_CRITICS; rows tagged stacked_critics)")
  parser.add_argument("--tag", default=None,
                      help="a label kept in each row, which makes it a row of its own (e.g. the XLA flags of an A/B)")
  parser.add_argument("--physics", choices=PHYSICS, default="gym",
                      help="the MJX tasks' physics profile (envs_mjx/physics.py), kept in every row")
  args = parser.parse_args(argv)
  xla_flags.avoid_cpu_hang([args.env] if args.env else [])  # as a sweep runs the task (before JAX starts)
  cfg = suite(args.suite or ("cpu" if jax.devices()[0].platform == "cpu" else "gpu"))
  for name in ("env_steps", "iterations"):
    value = getattr(args, name)
    if value is not None:
      if value < 1:
        parser.error(f"--{name.replace('_', '-')} must be >= 1")
      cfg[name] = value
      if name == "iterations":
        cfg["paper_runs_iterations"] = value
  env = args.env or cfg["env"]
  paper = dataclasses.replace(cfg["paper"], env=env, physics=args.physics)
  try:
    layouts = [paper] if args.layouts is None else [layout_setting(paper, *grid.parse_layout(text))
                                                    for text in args.layouts]
  except ValueError as error:
    parser.error(f"--layouts: {error}")
  from focops_jax import probe_envs  # noqa: F401  (registers probe-* envs, used by the smoke suite)
  out = args.out or results_io.default_results_path()
  results_io.check_writable(out)  # before the compiles, not after them
  print(f"device: {metadata.device_name()} -> {out}", flush=True)

  if args.newton_loop is not None:
    from envs_mjx.base import SafeMjxEnv
    SafeMjxEnv.newton_loop = args.newton_loop  # process-wide: env-only, FOCOPS and brax PPO alike
  if args.critics == "stacked":
    from focops_jax import critics
    critics.STACK_CRITICS = True  # process-wide, read when each training program is traced
  tag = results_io.join_tags(env_bench.newton_tag(args.newton_loop),
                             "stacked_critics" if args.critics == "stacked" else None, args.tag)

  def record(row: dict) -> None:
    if tag:
      row["tag"] = results_io.join_tags(row.get("tag"), tag)
    with exclusive(args.lock):  # after each row (a killed run keeps what it measured); shared file
      results_io.merge_rows(out, [row])
    print(f"{row['kind']:<9} {row['env']:<14} envs {row['num_envs']:>6} runs {row['num_runs']:>4} "
          f"unroll {row['unroll_length']:>4}: {row['steps_per_sec']:>12,.0f} steps/s  compile {row['compile_s']:.1f} s",
          flush=True)

  for width in cfg["widths"] if args.widths is None else args.widths:
    s = Setting(env, width, cfg["unroll"], cfg["minibatches"], cfg["epochs"], physics=args.physics)
    if "env_only" not in args.skip:
      record(env_bench.measure(env, width, cfg["env_steps"], lock_path=args.lock, physics=args.physics))
    if "focops" not in args.skip:
      record(measure_focops(s, cfg["iterations"], lock_path=args.lock))
    if cfg["brax"] and "brax_ppo" not in args.skip:
      record(measure_brax_ppo(s, cfg["iterations"], lock_path=args.lock))
  if "runs" not in args.skip:
    for layout in layouts:
      for runs in cfg["runs"] if args.runs is None else args.runs:
        record(measure_focops(layout, cfg["paper_runs_iterations"], num_runs=runs, lock_path=args.lock))
  return 0


if __name__ == "__main__":
  sys.exit(main())
