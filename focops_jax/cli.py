"""`focops` command line: `focops train --env hopper-speed ...` (run `focops train --help`).

Training runs as one compiled program per chunk of iterations (the same program is reused for every
chunk), so the host only prints progress and writes files between chunks.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from typing import Any, Optional

import tyro

from focops_jax.config import TrainConfig, paper_config

# Every TrainConfig field except `env` becomes an optional flag; unset flags keep the task's paper preset.
_OVERRIDABLE = [f for f in dataclasses.fields(TrainConfig) if f.name != "env"]



def _field_type(field: dataclasses.Field) -> Any:
  # config.py uses postponed annotations: resolve the string in that module's namespace.
  kind = field.type
  return eval(kind, vars(sys.modules[TrainConfig.__module__])) if isinstance(kind, str) else kind


TrainOverrides = dataclasses.make_dataclass(
    "TrainOverrides", [(f.name, Optional[_field_type(f)], dataclasses.field(default=None)) for f in _OVERRIDABLE],
    frozen=True)
TrainOverrides.__doc__ = "Overrides of the task's paper preset (Table 3 / G.2.2); unset = preset value."


@dataclasses.dataclass(frozen=True)
class TrainArgs:
  """Train FOCOPS on an MJX task, show progress, write metrics, curves and final parameters."""

  env: str = "hopper-speed"
  """Task name (see `envs_mjx.names()`)."""
  out: Optional[str] = None
  """Run directory (default runs/<env>-<algo>-seed<seed>)."""
  progress_every: int = 5
  """Iterations per compiled chunk: progress is printed and metrics written after each chunk."""
  plot: bool = True
  """Write curves.png (return and cost vs samples, threshold drawn)."""
  overrides: tyro.conf.OmitArgPrefixes[TrainOverrides] = dataclasses.field(default_factory=TrainOverrides)


def _chunk_size(num_iterations: int, wanted: int) -> int:
  """The largest divisor of num_iterations that is <= wanted: every chunk reuses one compiled program."""
  wanted = max(1, min(wanted, num_iterations))
  return max(d for d in range(1, wanted + 1) if num_iterations % d == 0)


def _fmt(x: float) -> str:
  return "n/a" if not math.isfinite(x) else f"{x:,.1f}" if abs(x) >= 10 else f"{x:.3f}"


def config_from_args(args: TrainArgs) -> TrainConfig:
  overrides = {k: v for k, v in dataclasses.asdict(args.overrides).items() if v is not None}
  return paper_config(args.env, **overrides)


def train(args: TrainArgs) -> int:
  import jax
  import numpy as np

  from focops_jax import outputs, plotting
  from focops_jax.train import make_train

  config = config_from_args(args)
  run_dir = args.out or os.path.join("runs", f"{config.env}-{config.algo}-seed{config.seed}")
  os.makedirs(run_dir, exist_ok=True)
  trainer = make_train(config)
  hparams = trainer.hparams()
  env = trainer.env
  threshold = float(hparams.cost_threshold)
  outputs.write_json(os.path.join(run_dir, "config.json"), outputs.run_manifest(
      config, {"cost_threshold": threshold, "threshold_is_discounted": bool(env.threshold_is_discounted)}))

  chunk = _chunk_size(config.num_iterations, args.progress_every)
  print(f"{config.algo} on {config.env}: {config.num_iterations} iterations x {config.batch_size} samples "
        f"({config.num_envs} envs x {config.unroll_length} steps), device {outputs.device_name()}, "
        f"b = {threshold:g} -> {run_dir}", flush=True)
  t0 = time.perf_counter()
  state = trainer.init(None, hparams)  # key from hparams.seed
  chunks: list[dict[str, Any]] = []
  cost_key = "episode_discounted_cost" if env.threshold_is_discounted else "episode_cost"
  last_t, last_samples = None, 0
  print(f"{'iter':>6} {'samples':>10} {'return':>10} {'cost':>9} {'nu':>7} {'kl':>8} {'epochs':>6} {'samples/s':>10}",
        flush=True)
  for start in range(0, config.num_iterations, chunk):
    state, metrics = trainer.run(state, hparams, num_iterations=chunk)
    metrics = jax.device_get(metrics)
    chunks.append(metrics)
    now = time.perf_counter()
    samples = int(metrics["samples"][-1])
    if last_t is None:
      rate, compile_note = float("nan"), f"  (first chunk incl. compile: {now - t0:.1f} s)"
    else:
      rate, compile_note = (samples - last_samples) / (now - last_t), ""
    last_t, last_samples = now, samples
    finished = np.asarray(metrics["episodes_finished"]) > 0
    ret = float(np.asarray(metrics["episode_return"])[finished][-1]) if finished.any() else float("nan")
    cost = float(np.asarray(metrics[cost_key])[finished][-1]) if finished.any() else float("nan")
    print(f"{start + chunk:>6} {samples:>10,} {_fmt(ret):>10} {_fmt(cost):>9} {float(metrics['nu'][-1]):>7.3f} "
          f"{float(metrics['kl'][-1]):>8.4f} {float(metrics['epochs'][-1]):>6.1f} {_fmt(rate):>10}{compile_note}",
          flush=True)
    all_metrics = outputs.concat_metrics(chunks)
    outputs.write_metrics(run_dir, all_metrics)
  wall = time.perf_counter() - t0
  outputs.save_params(os.path.join(run_dir, "params.npz"), jax.device_get(trainer.policy_params(state)))
  if args.plot:
    plotting.plot_learning_curves(all_metrics, os.path.join(run_dir, "curves.png"), threshold=threshold,
                                  cost_key=cost_key, title=f"{config.algo} on {config.env}")
  outputs.write_json(os.path.join(run_dir, "summary.json"), {
      "wall_s": wall, "samples": last_samples, "final_return": ret, "final_cost": cost,
      "cost_threshold": threshold, "device": outputs.device_name()})
  print(f"done in {wall:.1f} s: {run_dir}/metrics.csv, curves.png, params.npz", flush=True)
  return 0


@dataclasses.dataclass(frozen=True)
class SweepArgs:
  """A grid of runs (Cartesian product of the lists x seeds), vmapped: one compile for the whole grid."""

  env: str = "hopper-speed"
  """Task name."""
  algo: str = "focops"
  lam: Optional[str] = None
  """Temperature values, e.g. 0.1,0.5,1,1.5 (each > 0)."""
  nu_max: Optional[str] = None
  """nu_max values, e.g. 1,2,3,5,10,inf (each >= 0)."""
  delta: Optional[str] = None
  """Trust-region bounds (each > 0)."""
  cost_threshold: Optional[str] = None
  """Cost bounds b (each > 0)."""
  axis: tuple[str, ...] = ()
  """Any other traced hyperparameter, as NAME=v1,v2 (e.g. eta=0.01,0.02)."""
  seeds: str = "1"
  """A count (10 = seeds 0..9) or a list (0,3,7)."""
  samples: str = "1e6"
  """Samples per run."""
  num_envs: Optional[int] = None
  unroll_length: Optional[int] = None
  minibatch_size: Optional[int] = None
  runs_per_group: Optional[int] = None
  """Runs vmapped at once (default: as many as the device memory holds)."""
  progress_every: int = 10
  """Iterations per compiled chunk (progress and CSV after each)."""
  out: Optional[str] = None
  """Output folder (default runs/sweep-<env>-<algo>)."""


def sweep_plan(args: SweepArgs) -> tuple[TrainConfig, dict[str, tuple[float, ...]], tuple[int, ...]]:
  """Validate every flag (messages name the flag) and build the config, the axes and the seeds."""
  from experiments import grid
  from experiments.sweep import SWEEPABLE

  axes: dict[str, tuple[float, ...]] = {}
  checks = {"lam": dict(positive=True), "nu_max": dict(nonnegative=True, allow_inf=True),
            "delta": dict(positive=True), "cost_threshold": dict(positive=True)}
  for name, rules in checks.items():
    text = getattr(args, name)
    if text is not None:
      axes[name] = grid.parse_number_list(f"--{name.replace('_', '-')}", text, **rules)
  for item in args.axis:
    name, sep, values = item.partition("=")
    if not sep or name not in SWEEPABLE:
      raise ValueError(f"--axis: expected NAME=v1,v2 with NAME one of {', '.join(SWEEPABLE)}, got {item!r}")
    if name in axes:
      raise ValueError(f"--axis: {name} is given twice")
    axes[name] = grid.parse_number_list(f"--axis {name}", values, allow_inf=True)
  seeds = grid.parse_seeds("--seeds", args.seeds)
  try:
    samples = float(args.samples)
  except ValueError:
    raise ValueError(f"--samples: expected a number like 1e6, got {args.samples!r}") from None
  if not (math.isfinite(samples) and samples > 0 and samples.is_integer()):
    raise ValueError(f"--samples: expected a positive whole number, got {args.samples!r}")
  overrides = {k: getattr(args, k) for k in ("num_envs", "unroll_length", "minibatch_size")
               if getattr(args, k) is not None}
  config = paper_config(args.env, algo=args.algo, total_samples=int(samples), **overrides)
  for name, values in axes.items():  # each grid point must itself be a valid config
    for value in values:
      config.replace(**{name: value})
  return config, axes, seeds


def sweep(args: SweepArgs) -> int:
  from experiments.sweep import run_sweep

  config, axes, seeds = sweep_plan(args)
  out = args.out or os.path.join("runs", f"sweep-{config.env}-{config.algo}")
  result = run_sweep(config, axes, seeds, out_dir=out, progress_every=args.progress_every,
                     runs_per_group=args.runs_per_group, log=lambda line: print(line, flush=True))
  print(f"done: {len(result.points)} runs in {result.wall_s:.1f} s (compile {result.compile_s:.1f} s) -> "
        f"{out}/results.csv, summary.csv", flush=True)
  return 0


COMMANDS = {"train": (TrainArgs, train, config_from_args), "sweep": (SweepArgs, sweep, sweep_plan)}


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else argv
  if not argv or argv[0] not in COMMANDS:
    print(f"usage: focops {{{','.join(COMMANDS)}}} [--help]", file=sys.stderr)
    return 2
  args_class, command, validate = COMMANDS[argv[0]]
  args = tyro.cli(args_class, args=argv[1:], prog=f"focops {argv[0]}")
  try:
    validate(args)  # before any compile: a clear message naming the field or flag, no traceback
  except ValueError as error:
    print(f"focops {argv[0]}: error: {error}", file=sys.stderr)
    return 2
  return command(args)


if __name__ == "__main__":
  sys.exit(main())
