"""`focops sweep`: a grid of runs, its flags and its checks before any compile (registered in cli.COMMANDS).

The grid itself runs in focops_jax/sweep.py (`run_sweep`), on focops_jax/runner.py's host loop.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from typing import Any, Optional

from focops_jax import flags, interrupt, presets, xla_flags
from focops_jax.config import TrainConfig
from focops_jax.flags import EXIT_NONFINITE, check_count


@dataclasses.dataclass(frozen=True)
class SweepArgs:
  """A grid of runs (Cartesian product of the lists x seeds), vmapped: one compile for the whole grid."""

  env: Optional[str] = None
  """Task name (default hopper-speed, or the --config file's env)."""
  algo: Optional[str] = None
  """Algorithm: focops, ppo, ppo_lagrangian (or ppo-lag), trpo_lagrangian (or trpo-lag), cpo; default focops,
  or the --config file's algo."""
  preset: Optional[presets.PresetName] = None
  """Base settings under the config file and the flags: paper (the default) or fast (docs/quickstart.md)."""
  physics: Optional[str] = None
  """The tasks' physics profile: gym (Gymnasium's model, the default), fast, candidate or candidate2 (docs/envs.md)."""
  config: Optional[str] = None
  """TOML file of TrainConfig fields (and `preset`) for the grid's base config; flags override it."""
  lam: Optional[str] = None
  """Temperature values, e.g. 0.1,0.5,1,1.5 (each > 0)."""
  nu_max: Optional[str] = None
  """nu_max values, e.g. 1,2,3,5,10,inf (each >= 0)."""
  delta: Optional[str] = None
  """Trust-region bounds (each > 0)."""
  cost_threshold: Optional[str] = None
  """Cost bounds b (each > 0), or `calibrated`: the App. E thresholds (25/50/75% of unconstrained PPO's
  cost) from experiments/thresholds.json (`python -m experiments.paper thresholds --write-registry`)."""
  axis: tuple[str, ...] = ()
  """Any other traced hyperparameter, as NAME=v1,v2 (e.g. eta=0.01,0.02)."""
  seeds: Optional[str] = None
  """A count (10 = seeds 0..9) or a list (0,3,7); default 1 (seed 0), or with --resume the sweep's own."""
  total_samples: Optional[flags.Samples] = None
  """Samples per run, 1000000 or 1e6 (default 1e6, or the --config file's total_samples); as focops train's."""
  samples: Optional[flags.Samples] = None
  """Deprecated: the old name of --total-samples (still read, with a warning)."""
  num_envs: Optional[int] = None
  """Parallel envs per run (default: the preset's or the --config file's)."""
  unroll_length: Optional[int] = None
  """Steps each env takes per iteration (default: the preset's or the --config file's)."""
  minibatch_size: Optional[int] = None
  """Samples per minibatch; must divide num_envs * unroll_length (default: the preset's or the file's)."""
  stagger_episodes: Optional[bool] = None
  """Shorten each env's first episode by a random number of steps (default True, or the --config file's);
  False: the envs reset together (docs/focops.md)."""
  jc_estimator: Optional[str] = None
  """How J_C-hat is estimated: discounted_steps (every step of the batch, the default) or finished_episodes
  (the original's; docs/focops.md)."""
  reset_each_iteration: Optional[bool] = None
  """Reset every env at the start of each iteration (the original's collection; docs/focops.md)."""
  cost_mode: Optional[str] = None
  """What a step costs: paper (speed, b on the discounted episode cost; the default) or safety_gymnasium
  (1 per step over the velocity limit, b = 25 on the undiscounted sum; speed tasks only)."""
  runs_per_group: Optional[int] = None
  """Runs vmapped at once (default: as many as the device memory holds)."""
  num_devices: Optional[int] = None
  """Devices the runs are spread over (default: every device JAX sees; each run stays on one device)."""
  progress_every: int = 10
  """Iterations per compiled chunk (progress and CSV after each)."""
  checkpoint_every: int = 50
  """Save a checkpoint (the group's state + every metric so far) at least every N iterations and after each
  group, under <out>/checkpoints; 0 = never."""
  resume: bool = False
  """Continue the sweep in --out from its newest complete checkpoint, with its own settings (its config.toml
  and its checkpoint's grid); settings given must be the sweep's."""
  force: bool = False
  """Start a new sweep in --out even where a run or sweep is already there: its files are moved to
  <out>/superseded-<time>/ first."""
  out: Optional[str] = None
  """Output folder (default runs/sweep-<env>-<algo>)."""
  tensorboard: bool = False
  """At the end, write each run's curves as a TensorBoard run under <out>/tb/run-<i>-<point>."""
  distributed: Optional[str] = None
  """Run as one of several processes of a job (docs/multihost.md): env (the next three flags, else
  FOCOPS_COORDINATOR / FOCOPS_NUM_PROCESSES / FOCOPS_PROCESS_ID, else torchrun's MASTER_ADDR:MASTER_PORT /
  WORLD_SIZE / RANK) or auto (JAX's detection: SLURM srun, Open MPI); default off (one process), or
  FOCOPS_DISTRIBUTED's."""
  coordinator: Optional[str] = None
  """HOST:PORT of process 0, where the job's processes meet (implies --distributed env)."""
  num_processes: Optional[int] = None
  """Processes in the job (implies --distributed env)."""
  process_id: Optional[int] = None
  """This process's index, 0 .. --num-processes - 1; process 0 writes the folder (implies --distributed env)."""


def sweep_plan(args: SweepArgs) -> tuple[TrainConfig, dict[str, tuple[float, ...]], tuple[int, ...]]:
  """Validate every flag (messages name the flag) and build the config, the axes and the seeds."""
  axes = _given_axes(args, presets.chosen_env(args.env, args.config))  # first: parsed before JAX is imported
  given = _config_flags(args)
  config = presets.resolve(env=args.env, preset=args.preset, config_file=args.config, flags=given).config
  _check_grid(args, config, axes)
  for line in presets.warnings_for(config, [*axes, *(k for k, v in given.items() if v is not None)]):
    flags.warn("focops sweep", line)
  return config, axes, _given_seeds(args) or (0,)


def _config_flags(args: SweepArgs) -> dict[str, Any]:
  """The TrainConfig fields given as flags (None: not given), --total-samples (or --samples) as total_samples."""
  given = {k: getattr(args, k) for k in ("algo", "physics", "num_envs", "unroll_length", "minibatch_size",
                                         "stagger_episodes", "jc_estimator", "reset_each_iteration", "cost_mode")}
  given["total_samples"] = _total_samples(args)
  return given


def _given_axes(args: SweepArgs, env: str) -> dict[str, tuple[float, ...]]:
  """The axes given as flags (--lam, ..., --axis NAME=...); `env` is the task of `calibrated` thresholds."""
  from focops_jax import grid
  from focops_jax.grid import SWEEPABLE

  axes: dict[str, tuple[float, ...]] = {}
  checks = {"lam": dict(positive=True), "nu_max": dict(nonnegative=True, allow_inf=True),
            "delta": dict(positive=True), "cost_threshold": dict(positive=True)}
  for name, rules in checks.items():
    text = getattr(args, name)
    if name == "cost_threshold" and text == "calibrated":  # App. E: 25/50/75% of unconstrained PPO's cost
      from focops_jax.thresholds import calibrated_thresholds

      axes[name] = calibrated_thresholds(env)
    elif text is not None:
      axes[name] = grid.parse_number_list(f"--{name.replace('_', '-')}", text, **rules)
  for item in args.axis:
    name, sep, values = item.partition("=")
    if not sep or name not in SWEEPABLE:
      raise ValueError(f"--axis: expected NAME=v1,v2 with NAME one of {', '.join(SWEEPABLE)}, got {item!r}")
    if name in axes:
      raise ValueError(f"--axis: {name} is given twice")
    axes[name] = grid.parse_number_list(f"--axis {name}", values, allow_inf=True)
  return axes


def _given_seeds(args: SweepArgs) -> tuple[int, ...] | None:
  from focops_jax import grid

  return None if args.seeds is None else grid.parse_seeds("--seeds", args.seeds)


def _check_grid(args: SweepArgs, config: TrainConfig, axes: dict[str, tuple[float, ...]]) -> None:
  for name, values in axes.items():  # each grid point must itself be a valid config
    for value in values:
      config.replace(**{name: value})
  check_count("--progress-every", args.progress_every, 1)
  check_count("--checkpoint-every", args.checkpoint_every, 0)
  if args.runs_per_group is not None:
    check_count("--runs-per-group", args.runs_per_group, 1)


def _total_samples(args: SweepArgs) -> int | None:
  """--total-samples, or the deprecated --samples (the same number; both given, they must agree). The
  values may be text where SweepArgs is built in code: read as on the command line."""
  total = None if args.total_samples is None else flags.parse_samples("--total-samples", args.total_samples)
  if args.samples is None:
    return total
  flags.warn("focops sweep", "--samples is deprecated: use --total-samples (the same number, as focops train's)")
  old = flags.parse_samples("--samples", args.samples)
  if total is not None and total != old:
    raise ValueError(f"--samples {old} and --total-samples {total} disagree: give --total-samples only")
  return old


def sweep_out_dir(args: SweepArgs, config: TrainConfig) -> str:
  return args.out or os.path.join("runs", f"sweep-{config.env}-{config.algo}")


@dataclasses.dataclass(frozen=True)
class SweepPlan:
  """What `focops sweep` runs, checked once (`validate_sweep`) before anything compiles."""

  args: SweepArgs
  config: TrainConfig
  axes: dict[str, tuple[float, ...]]
  seeds: tuple[int, ...]
  out: str


# What a --resume may change in a sweep: the flags that do not change what is computed.
RESUME_MAY_CHANGE = "--progress-every, --checkpoint-every, --num-devices and --tensorboard may change"


def validate_sweep(args: SweepArgs) -> SweepPlan:
  """The flags (`sweep_plan`), the output folder and (with --resume) the checkpoint, before any compile."""
  if args.resume and args.force:
    raise ValueError("--resume continues the sweep in --out, --force replaces it: pass one of them")
  if not args.resume:
    config, axes, seeds = sweep_plan(args)  # first: a bad flag is refused before the imports below load JAX
    xla_flags.avoid_cpu_hang([config.env])  # before JAX's backend starts (focops_jax/xla_flags.py)
  from focops_jax import checkpoint, logging_sinks, multihost

  # Before anything touches a device: several processes see each other's devices only if they join first.
  multihost.initialize(multihost.launch_from(args.distributed, args.coordinator, args.num_processes,
                                             args.process_id))
  # The folder is process 0's alone, with several processes: the others never touch --out, and get its
  # reading (or its error).
  if args.resume:
    config, axes, seeds, out, meta = multihost.agreed(lambda: _resume_plan(args))
    xla_flags.avoid_cpu_hang([config.env])  # the other processes of several (process 0 set it in _resume_plan)
  else:
    def check_folder() -> str:
      out = checkpoint.check_writable_dir(sweep_out_dir(args, config), "--out")
      checkpoint.check_new_run(out, args.force)
      return out

    out, meta = multihost.agreed(check_folder), None
  logging_sinks.options_from(args).check()
  if args.num_devices is not None:
    from focops_jax.sweep import runs_devices

    try:
      runs_devices(args.num_devices)  # the sweep's own check, before any compile
    except ValueError as error:
      raise ValueError(f"--num-devices: {error}") from None
  if meta is not None and args.runs_per_group is not None and args.runs_per_group != meta["runs_per_group"]:
    raise ValueError(f"--runs-per-group: the checkpointed sweep ran {meta['runs_per_group']} runs per group; "
                     f"resume it with that (or leave the flag out), not {args.runs_per_group}")
  return SweepPlan(args=args, config=config, axes=axes, seeds=seeds, out=out)


def _progress_display(config: TrainConfig, axes: dict[str, tuple[float, ...]], seeds: tuple[int, ...],
                      live: bool | None = None):
  """The sweep's progress display (focops_jax/progress.py: a bar on a terminal, plain lines elsewhere) over
  the samples of all its runs, and the `on_progress` hook that moves it."""
  from focops_jax import progress

  num_runs = math.prod(len(values) for values in axes.values()) * len(seeds)
  total = num_runs * config.num_iterations * config.batch_size
  display = progress.open_display(total, 0, f"sweep {config.algo} on {config.env}", live=live)
  rates = progress.Rate()

  def on_progress(fraction: float, left: float | None) -> None:
    done = fraction * total
    display.update(done, rates.tick(done), left)

  return display, on_progress


def _resume_plan(args: SweepArgs) -> tuple[TrainConfig, dict[str, tuple[float, ...]], tuple[int, ...], str,
                                          dict[str, Any]]:
  """--resume: the sweep's own config (its config.toml) and grid (its checkpoint's axes and seeds) with the
  flags given on top, refused where they differ; then the checkpoint, checked against them."""
  from focops_jax import checkpoint
  from focops_jax.sweep import sweep_identity

  if args.checkpoint_every == 0:
    raise ValueError("--resume needs checkpoints to go on writing: --checkpoint-every must be > 0")
  out = os.path.abspath(args.out or sweep_out_dir(args, sweep_plan(args)[0]))
  if not os.path.isdir(out):
    raise ValueError(f"--resume: {out} does not exist, so there is no sweep to resume (is --out the sweep's "
                     "folder?)")
  checkpoint.check_writable_dir(out, "--out")
  config, differences = presets.resume_config(presets.run_config(out), env=args.env, preset=args.preset,
                                              config_file=args.config, flags=_config_flags(args))
  xla_flags.avoid_cpu_hang([config.env])  # before reading the checkpoint starts JAX's backend (orbax does)
  checkpoint_dir = os.path.join(out, "checkpoints")
  meta = checkpoint.newest_meta(checkpoint_dir)
  where = f"--resume: checkpoint {os.path.join(checkpoint_dir, str(meta['step']))}"
  checkpoint.check_compatible(meta, {"kind": "sweep"}, where)  # a train run's checkpoint: said first
  identity = meta.get("identity", {})
  axes = {name: tuple(float(v) for v in values) for name, values in identity.get("axes", {}).items()}
  for name, values in _given_axes(args, config.env).items():
    if values != axes.get(name):
      differences.append(f"axes.{name} {list(axes[name]) if name in axes else '(not swept)'} -> {list(values)}")
  seeds, given_seeds = tuple(int(s) for s in identity.get("seeds", ())), _given_seeds(args)
  if given_seeds is not None and given_seeds != seeds:
    differences.append(f"seeds {list(seeds)} -> {list(given_seeds)}")
  if differences:
    raise presets.refuse_resume(out, differences, RESUME_MAY_CHANGE)
  _check_grid(args, config, axes)
  checkpoint.check_compatible(meta, sweep_identity(config, axes, seeds), where)
  return config, axes, seeds, out, meta


def sweep(plan: SweepPlan) -> int:
  from focops_jax.sweep import point_label, run_sweep
  from focops_jax import logging_sinks, multihost, provenance

  args, config, axes, seeds, out = plan.args, plan.config, plan.axes, plan.seeds, plan.out
  writer = multihost.is_writer()  # process 0 of several writes the folder and prints; the others compute
  if writer:
    if args.force:
      from focops_jax import checkpoint

      checkpoint.set_aside_run(out, log=lambda line: print(f"focops sweep: {line}", file=sys.stderr, flush=True))
    provenance.record_run(out, config, "sweep", args)
  display, on_progress = _progress_display(config, axes, seeds, live=None if writer else False)
  try:
    result = run_sweep(config, axes, seeds, out_dir=out, progress_every=args.progress_every,
                       runs_per_group=args.runs_per_group, checkpoint_every=args.checkpoint_every,
                       resume=args.resume, num_devices=args.num_devices, log=display.print,
                       on_progress=on_progress)
  except interrupt.Stopped as stopped:
    display.close()
    print(f"focops sweep: stopped {interrupt.reason()} at {stopped.where}", file=sys.stderr, flush=True)
    return interrupt.EXIT_STOPPED
  except multihost.PeerLost as lost:  # ended at once: JAX's own shutdown would wait for the lost process
    display.close()
    multihost.exit_now(f"focops sweep: error: {lost}")
  finally:
    display.close()
  if not writer:
    return EXIT_NONFINITE if result.failures else 0
  if args.tensorboard:
    logging_sinks.write_sweep_tensorboard(out, result.points, result.metrics, point_label)
  print(f"done: {len(result.points)} runs in {result.wall_s:.1f} s (compile {result.compile_s:.1f} s) -> "
        f"{out}/results.csv.gz, summary.csv", flush=True)
  if result.failures:
    for failure in result.failures:
      print(f"focops sweep: error: run {failure['run']} ({failure['label']}) became non-finite "
            f"({', '.join(failure['quantities'])}) at iteration {failure['iteration']} and was frozen there; "
            "the other runs went on", file=sys.stderr, flush=True)
    print(f"focops sweep: {len(result.failures)} of {len(result.points)} runs failed; their rows in "
          f"{out}/results.csv.gz carry nonfinite != 0 and NaN metrics from that iteration, summary.csv's status "
          "says which", file=sys.stderr, flush=True)
    return EXIT_NONFINITE
  return 0
