"""`focops` command line: `focops train --env hopper-speed ...` (run `focops train --help`).

Training runs as one compiled program per chunk of iterations (the same program is reused for every
chunk), so the host only prints progress and writes files between chunks. Every file is written atomically;
the whole training state is checkpointed every `--checkpoint-every` iterations and `--resume` continues a
killed run or sweep, bit for bit on the same device (docs/reliability.md); SIGTERM or Ctrl-C stops a run
or sweep after the chunk in flight, with a checkpoint (focops_jax/interrupt.py). Exit codes: 0 done,
2 bad input (nothing computed), 3 a run became non-finite (frozen; the last good checkpoint is kept),
4 stopped by a signal (checkpointed: --resume continues).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from typing import Annotated, Any, Optional

import tyro

from focops_jax import compile_cache, interrupt, presets
from focops_jax.config import FIELD_HELP, TrainConfig, paper_config

# Every TrainConfig field except `env` becomes an optional flag; unset flags keep the preset's or the config
# file's value (focops_jax/presets.py).
_OVERRIDABLE = [f for f in dataclasses.fields(TrainConfig) if f.name != "env"]



def _field_type(field: dataclasses.Field) -> Any:
  # config.py uses postponed annotations: resolve the string in that module's namespace.
  kind = field.type
  return eval(kind, vars(sys.modules[TrainConfig.__module__])) if isinstance(kind, str) else kind


TrainOverrides = dataclasses.make_dataclass(
    "TrainOverrides",
    [(f.name, Annotated[Optional[_field_type(f)], tyro.conf.arg(help=FIELD_HELP[f.name])],
      dataclasses.field(default=None)) for f in _OVERRIDABLE],
    frozen=True)
TrainOverrides.__doc__ = "Explicit flags: they override the --config file and the preset; unset = their value."


@dataclasses.dataclass(frozen=True)
class TrainArgs:
  """Train FOCOPS on an MJX task, show progress, write metrics, curves and final parameters."""

  env: Optional[str] = None
  """Task name (see `envs_mjx.names()`); default hopper-speed, or the --config file's env."""
  preset: Optional[presets.PresetName] = None
  """Settings under the config file and the flags: paper (Table 3 / G.2.2, the default) or fast (GPU batch
  structure, a departure: docs/quickstart.md)."""
  config: Optional[str] = None
  """TOML file of TrainConfig fields (and `preset`); it overrides the preset, explicit flags override it."""
  out: Optional[str] = None
  """Run directory (default runs/<env>-<algo>-seed<seed>)."""
  progress_every: int = 5
  """Iterations per compiled chunk: progress is printed and metrics written after each chunk."""
  checkpoint_every: int = 50
  """Save a checkpoint (whole training state + metrics so far) at least every N iterations and at the end,
  under <out>/checkpoints; 0 = never."""
  resume: bool = False
  """Continue the run in --out from its newest complete checkpoint (same settings as the run's own)."""
  plot: bool = True
  """Write curves.png (return and cost vs samples, threshold drawn)."""
  tensorboard: bool = False
  """Log every metric to TensorBoard event files under <out>/tb after each chunk."""
  wandb: bool = False
  """Log to Weights & Biases too (optional package: pip install wandb)."""
  wandb_project: Optional[str] = None
  """W&B project (default: W&B's own default)."""
  wandb_name: Optional[str] = None
  """W&B run name (default: W&B picks one)."""
  overrides: tyro.conf.OmitArgPrefixes[TrainOverrides] = dataclasses.field(default_factory=TrainOverrides)


# Exit codes: bad input (argparse's own code), and a run stopped by the non-finite guard; a signal's is
# interrupt.EXIT_STOPPED.
EXIT_BAD_INPUT = 2
EXIT_NONFINITE = 3


def _check_count(flag: str, value: Any, minimum: int) -> None:
  if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
    raise ValueError(f"{flag}: expected an integer >= {minimum}, got {value!r}")


def _fmt(x: float) -> str:
  return "n/a" if not math.isfinite(x) else f"{x:,.1f}" if abs(x) >= 10 else f"{x:.3f}"


def config_from_args(args: TrainArgs) -> TrainConfig:
  """Preset < config file < explicit flags (focops_jax/presets.py)."""
  return presets.resolve(env=args.env, preset=args.preset, config_file=args.config,
                         flags=dataclasses.asdict(args.overrides)).config


@dataclasses.dataclass(frozen=True)
class TrainPlan:
  config: TrainConfig
  run_dir: str
  checkpoint_dir: str
  resume_meta: dict[str, Any] | None  # the newest checkpoint's meta when resuming


def train_identity(config: TrainConfig) -> dict[str, Any]:
  """What a train checkpoint must match to be resumed: every config field (`config.identity_fields`)."""
  from focops_jax.config import identity_fields

  return {"kind": "train", "config": identity_fields(config)}


def train_plan(args: TrainArgs) -> TrainPlan:
  """Validate every flag, the run folder and (with --resume) the checkpoint, before anything compiles."""
  from focops_jax import checkpoint, logging_sinks

  config = config_from_args(args)
  _check_count("--progress-every", args.progress_every, 1)
  _check_count("--checkpoint-every", args.checkpoint_every, 0)
  logging_sinks.options_from(args).check()
  if args.resume and args.checkpoint_every == 0:
    raise ValueError("--resume needs checkpoints to go on writing: --checkpoint-every must be > 0")
  run_dir = args.out or os.path.join("runs", f"{config.env}-{config.algo}-seed{config.seed}")
  run_dir = checkpoint.ensure_writable_dir(run_dir, "--out")
  checkpoint_dir = os.path.join(run_dir, "checkpoints")
  meta = checkpoint.check_run_folder(checkpoint_dir, resume=args.resume, expected=train_identity(config))
  return TrainPlan(config=config, run_dir=run_dir, checkpoint_dir=checkpoint_dir, resume_meta=meta)


def _last_100_mean(metrics: dict[str, Any], key: str) -> float:
  """The mean over the last 100 finished episodes (the paper's statistic): with 1000-step episodes most
  chunks end none, and the latest iteration's few episodes are noise."""
  from focops_jax.stats import last_episodes_mean

  return last_episodes_mean(metrics[key], metrics["episodes_finished"])


def train(args: TrainArgs) -> int:
  import jax

  from focops_jax import checkpoint, logging_sinks, metadata, outputs, plotting, provenance
  from focops_jax.train import make_train, nonfinite_quantities

  plan = train_plan(args)
  config, run_dir = plan.config, plan.run_dir
  trainer = make_train(config)
  hparams = trainer.hparams()
  env = trainer.env
  threshold = float(hparams.cost_threshold)
  outputs.write_json(os.path.join(run_dir, "config.json"), outputs.run_manifest(
      config, {"cost_threshold": threshold, "threshold_is_discounted": bool(env.threshold_is_discounted)}))
  provenance.record_run(run_dir, config, "train", args)
  checkpoints = checkpoint.Checkpointer(plan.checkpoint_dir) if args.checkpoint_every > 0 else None
  total = config.num_iterations
  cost_key = "episode_discounted_cost" if env.threshold_is_discounted else "episode_cost"

  t0 = time.perf_counter()
  chunks: list[dict[str, Any]] = []
  done = 0
  earlier_s: float | None = 0.0  # the earlier processes' seconds up to the checkpoint resumed from, as in a sweep
  if plan.resume_meta is not None:
    restored = checkpoints.restore_newest(jax.eval_shape(trainer.init, None, hparams), train_identity(config),
                                          log=lambda line: print(line, file=sys.stderr, flush=True))
    state, done = restored.state, int(restored.meta["iteration"])
    earlier_s = restored.meta.get("elapsed_s")
    chunks.append(restored.history)
    _warn_if_versions_differ(restored.meta)
    print(f"resuming {run_dir} from its checkpoint at iteration {done} of {total}", flush=True)
  else:
    state = trainer.init(None, hparams)  # key from hparams.seed
  wanted = min(args.progress_every, args.checkpoint_every) if args.checkpoint_every else args.progress_every
  chunk = checkpoint.chunk_size(total, wanted, done)
  print(f"{config.algo} on {config.env}: {total} iterations x {config.batch_size} samples "
        f"({config.num_envs} envs x {config.unroll_length} steps), device {metadata.device_name()}, "
        f"b = {threshold:g} -> {run_dir}; return and cost: means of the last 100 finished episodes", flush=True)
  last_t, last_samples, last_saved = None, done * config.batch_size, done
  sinks = logging_sinks.open_sinks(run_dir, logging_sinks.options_from(args), dataclasses.asdict(config),
                                   history=outputs.concat_metrics(chunks) if chunks else None)
  print(f"{'iter':>6} {'samples':>10} {'return':>10} {'cost':>9} {'nu':>7} {'kl':>8} {'epochs':>6} {'samples/s':>10}",
        flush=True)
  for start in range(done, total, chunk):
    state, metrics = trainer.run(state, hparams, num_iterations=chunk)
    metrics = jax.device_get(metrics)
    chunks.append(metrics)
    done = start + chunk
    now = time.perf_counter()
    samples = int(metrics["samples"][-1])
    if last_t is None:
      rate, compile_note = float("nan"), f"  (first chunk incl. compile: {now - t0:.1f} s)"
    else:
      rate, compile_note = (samples - last_samples) / (now - last_t), ""
    last_t, last_samples = now, samples
    all_metrics = outputs.concat_metrics(chunks)
    mask = int(metrics["nonfinite"][-1])
    if mask:
      failed_at = int(jax.device_get(state.guard.failed_iteration))
      sinks.write(metrics, upto=failed_at - start)
      sinks.close(EXIT_NONFINITE)
      return _report_nonfinite(run_dir, checkpoints, all_metrics, failed_at, nonfinite_quantities(mask),
                               last_saved if checkpoints and last_saved > 0 else None)
    print(f"{done:>6} {samples:>10,} {_fmt(_last_100_mean(all_metrics, 'episode_return')):>10} "
          f"{_fmt(_last_100_mean(all_metrics, cost_key)):>9} {float(metrics['nu'][-1]):>7.3f} "
          f"{float(metrics['kl'][-1]):>8.4f} {float(metrics['epochs'][-1]):>6.1f} {_fmt(rate):>10}{compile_note}",
          flush=True)
    outputs.write_metrics(run_dir, all_metrics)
    sinks.write(metrics, rate)
    stopping = interrupt.requested() and done < total
    if checkpoints is not None and (stopping or checkpoint.checkpoint_due(done, last_saved, chunk,
                                                                           args.checkpoint_every, total)):
      checkpoints.save(done, state, all_metrics, {
          "kind": "train", "identity": train_identity(config), "iteration": done,
          "elapsed_s": checkpoint.elapsed_s(earlier_s, time.perf_counter() - t0)})
      last_saved = done
    if stopping:
      sinks.close(interrupt.EXIT_STOPPED)
      where = (f"checkpoint {os.path.join(plan.checkpoint_dir, str(done))}; --resume continues from it"
               if checkpoints is not None else "no checkpoint (--checkpoint-every 0): a rerun starts over")
      if checkpoints is not None:
        checkpoints.close()
      print(f"focops train: stopped on a signal at iteration {done} of {total}: {run_dir}/metrics.csv holds "
            f"the iterations so far; {where}", file=sys.stderr, flush=True)
      return interrupt.EXIT_STOPPED
  all_metrics = outputs.concat_metrics(chunks)
  outputs.write_metrics(run_dir, all_metrics)  # a resumed run that had nothing left to do rewrites them too
  wall = time.perf_counter() - t0
  ret, cost = _last_100_mean(all_metrics, "episode_return"), _last_100_mean(all_metrics, cost_key)
  outputs.save_params(os.path.join(run_dir, "params.npz"), jax.device_get(trainer.policy_params(state)))
  if args.plot:
    plotting.plot_learning_curves(all_metrics, os.path.join(run_dir, "curves.png"), threshold=threshold,
                                  cost_key=cost_key, title=f"{config.algo} on {config.env}")
  outputs.write_json(os.path.join(run_dir, "summary.json"), {
      "wall_s": wall, "wall_s_all_segments": checkpoint.elapsed_s(earlier_s, wall),
      "samples": int(all_metrics["samples"][-1]),
      "final_return": ret, "final_cost": cost, "final_statistic": "mean of the last 100 finished episodes",
      "cost_threshold": threshold, "device": metadata.device_name(),
      "resumed_from_iteration": None if plan.resume_meta is None else int(plan.resume_meta["iteration"])})
  if checkpoints is not None:
    checkpoints.close()
  sinks.close()
  stale_failure = os.path.join(run_dir, "failure.json")
  if os.path.exists(stale_failure):  # from an earlier attempt that this one got past: kept, renamed
    os.replace(stale_failure, os.path.join(run_dir, "failure-superseded.json"))
  print(f"done in {wall:.1f} s: {run_dir}/metrics.csv, curves.png, params.npz", flush=True)
  return 0


def _report_nonfinite(run_dir: str, checkpoints: Any, all_metrics: dict[str, Any], failed_at: int,
                      quantities: list[str], last_checkpoint: int | None) -> int:
  """Metrics up to the failing iteration, failure.json, a message on stderr; the last checkpoint stays."""
  from focops_jax import outputs

  upto = {name: values[:failed_at] for name, values in all_metrics.items()}
  outputs.write_metrics(run_dir, upto)
  where = (f"last good checkpoint: {os.path.join(checkpoints.directory, str(last_checkpoint))} (iteration "
           f"{last_checkpoint})" if last_checkpoint is not None else "no checkpoint was written before it")
  outputs.write_json(os.path.join(run_dir, "failure.json"), {
      "error": "nonfinite", "iteration": failed_at, "quantities": quantities,
      "last_good_checkpoint_iteration": last_checkpoint,
      "last_good_checkpoint": None if last_checkpoint is None else os.path.join(checkpoints.directory,
                                                                                 str(last_checkpoint))})
  if checkpoints is not None:
    checkpoints.close()
  print(f"focops train: error: non-finite {', '.join(quantities)} at iteration {failed_at}: the run is frozen "
        f"at iteration {failed_at - 1}'s state; {where}; metrics up to the failure in {run_dir}/metrics.csv, "
        f"details in {run_dir}/failure.json", file=sys.stderr, flush=True)
  return EXIT_NONFINITE


def _warn_if_versions_differ(meta: dict[str, Any]) -> None:
  import jax

  from focops_jax.metadata import versions

  now = {"backend": jax.default_backend(), **versions()}
  then = {"backend": meta.get("backend"), **meta.get("versions", {})}
  changed = [f"{k} {then.get(k)} -> {now.get(k)}" for k in sorted(set(now) | set(then)) if then.get(k) != now.get(k)]
  if changed:
    print(f"warning: resuming under other software than the checkpoint was written with ({'; '.join(changed)}): "
          "the run goes on, but need not be bit-identical to an uninterrupted one", file=sys.stderr, flush=True)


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
  """The tasks' physics profile: gym (Gymnasium's model, the default), fast or candidate (docs/envs.md)."""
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
  seeds: str = "1"
  """A count (10 = seeds 0..9) or a list (0,3,7)."""
  samples: Optional[str] = None
  """Samples per run (default 1e6, or the --config file's total_samples)."""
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
  """Continue the sweep in --out from its newest complete checkpoint (same grid and settings)."""
  out: Optional[str] = None
  """Output folder (default runs/sweep-<env>-<algo>)."""
  tensorboard: bool = False
  """At the end, write each run's curves as a TensorBoard run under <out>/tb/run-<i>-<point>."""


def sweep_plan(args: SweepArgs) -> tuple[TrainConfig, dict[str, tuple[float, ...]], tuple[int, ...]]:
  """Validate every flag (messages name the flag) and build the config, the axes and the seeds."""
  from focops_jax import grid
  from focops_jax.sweep import SWEEPABLE

  axes: dict[str, tuple[float, ...]] = {}
  checks = {"lam": dict(positive=True), "nu_max": dict(nonnegative=True, allow_inf=True),
            "delta": dict(positive=True), "cost_threshold": dict(positive=True)}
  for name, rules in checks.items():
    text = getattr(args, name)
    if name == "cost_threshold" and text == "calibrated":  # App. E: 25/50/75% of unconstrained PPO's cost
      from focops_jax.thresholds import calibrated_thresholds

      axes[name] = calibrated_thresholds(presets.chosen_env(args.env, args.config))  # --env may be the file's
    elif text is not None:
      axes[name] = grid.parse_number_list(f"--{name.replace('_', '-')}", text, **rules)
  for item in args.axis:
    name, sep, values = item.partition("=")
    if not sep or name not in SWEEPABLE:
      raise ValueError(f"--axis: expected NAME=v1,v2 with NAME one of {', '.join(SWEEPABLE)}, got {item!r}")
    if name in axes:
      raise ValueError(f"--axis: {name} is given twice")
    axes[name] = grid.parse_number_list(f"--axis {name}", values, allow_inf=True)
  seeds = grid.parse_seeds("--seeds", args.seeds)
  samples = None
  if args.samples is not None:
    try:
      samples = float(args.samples)
    except ValueError:
      raise ValueError(f"--samples: expected a number like 1e6, got {args.samples!r}") from None
    if not (math.isfinite(samples) and samples > 0 and samples.is_integer()):
      raise ValueError(f"--samples: expected a positive whole number, got {args.samples!r}")
  flags = {k: getattr(args, k) for k in ("algo", "physics", "num_envs", "unroll_length", "minibatch_size",
                                         "stagger_episodes", "jc_estimator", "reset_each_iteration")}
  flags["total_samples"] = None if samples is None else int(samples)
  config = presets.resolve(env=args.env, preset=args.preset, config_file=args.config, flags=flags).config
  for name, values in axes.items():  # each grid point must itself be a valid config
    for value in values:
      config.replace(**{name: value})
  _check_count("--progress-every", args.progress_every, 1)
  _check_count("--checkpoint-every", args.checkpoint_every, 0)
  if args.runs_per_group is not None:
    _check_count("--runs-per-group", args.runs_per_group, 1)
  return config, axes, seeds


def sweep_out_dir(args: SweepArgs, config: TrainConfig) -> str:
  return args.out or os.path.join("runs", f"sweep-{config.env}-{config.algo}")


def validate_sweep(args: SweepArgs) -> None:
  """The flags (`sweep_plan`), the output folder and (with --resume) the checkpoint, before any compile."""
  from focops_jax.sweep import sweep_identity
  from focops_jax import checkpoint, logging_sinks

  config, axes, seeds = sweep_plan(args)
  logging_sinks.options_from(args).check()
  if args.num_devices is not None:
    from focops_jax.sweep import runs_devices

    try:
      runs_devices(args.num_devices)  # the sweep's own check, before any compile
    except ValueError as error:
      raise ValueError(f"--num-devices: {error}") from None
  if args.resume and args.checkpoint_every == 0:
    raise ValueError("--resume needs checkpoints to go on writing: --checkpoint-every must be > 0")
  out = checkpoint.ensure_writable_dir(sweep_out_dir(args, config), "--out")
  meta = checkpoint.check_run_folder(os.path.join(out, "checkpoints"), resume=args.resume,
                                     expected=sweep_identity(config, axes, seeds))
  if meta is not None and args.runs_per_group is not None and args.runs_per_group != meta["runs_per_group"]:
    raise ValueError(f"--runs-per-group: the checkpointed sweep ran {meta['runs_per_group']} runs per group; "
                     f"resume it with that (or leave the flag out), not {args.runs_per_group}")


def sweep(args: SweepArgs) -> int:
  from focops_jax.sweep import point_label, run_sweep
  from focops_jax import logging_sinks, provenance

  validate_sweep(args)
  config, axes, seeds = sweep_plan(args)
  out = sweep_out_dir(args, config)
  provenance.record_run(out, config, "sweep", args)
  try:
    result = run_sweep(config, axes, seeds, out_dir=out, progress_every=args.progress_every,
                       runs_per_group=args.runs_per_group, checkpoint_every=args.checkpoint_every,
                       resume=args.resume, num_devices=args.num_devices,
                       log=lambda line: print(line, flush=True))
  except interrupt.Stopped as stopped:
    print(f"focops sweep: stopped on a signal at {stopped.where}", file=sys.stderr, flush=True)
    return interrupt.EXIT_STOPPED
  if args.tensorboard:
    logging_sinks.write_sweep_tensorboard(out, result.points, result.metrics, point_label)
  print(f"done: {len(result.points)} runs in {result.wall_s:.1f} s (compile {result.compile_s:.1f} s) -> "
        f"{out}/results.csv, summary.csv", flush=True)
  if result.failures:
    for failure in result.failures:
      print(f"focops sweep: error: run {failure['run']} ({failure['label']}) became non-finite "
            f"({', '.join(failure['quantities'])}) at iteration {failure['iteration']} and was frozen there; "
            "the other runs went on", file=sys.stderr, flush=True)
    print(f"focops sweep: {len(result.failures)} of {len(result.points)} runs failed; their rows in "
          f"{out}/results.csv carry nonfinite != 0 and NaN metrics from that iteration, summary.csv's status "
          "says which", file=sys.stderr, flush=True)
    return EXIT_NONFINITE
  return 0


from focops_jax import policy_cli  # noqa: E402  (focops eval, focops export)

COMMANDS = {"train": (TrainArgs, train, train_plan), "sweep": (SweepArgs, sweep, validate_sweep),
            "eval": (policy_cli.EvalArgs, policy_cli.evaluate_command, policy_cli.eval_plan),
            "export": (policy_cli.ExportArgs, policy_cli.export_command, policy_cli.export_plan)}


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else argv
  if not argv or argv[0] not in COMMANDS:
    from focops_jax import plugins  # subcommands registered as entry points (focops paper: experiments.paper)

    registered = plugins.commands(COMMANDS)
    if argv and argv[0] in registered:
      return plugins.run(registered[argv[0]], argv[1:])
    print(f"usage: focops {{{','.join([*COMMANDS, *registered])}}} [--help]", file=sys.stderr)
    return 2
  args_class, command, validate = COMMANDS[argv[0]]
  args = tyro.cli(args_class, args=argv[1:], prog=f"focops {argv[0]}")
  try:
    validate(args)  # before any compile: a clear message naming the field or flag, no traceback
  except ValueError as error:
    print(f"focops {argv[0]}: error: {error}", file=sys.stderr)
    return EXIT_BAD_INPUT
  compile_cache.enable()  # a rerun or a --resume of the same settings loads its programs instead of compiling
  if command in (train, sweep):  # their loops check for a stop between chunks; eval and export do not
    with interrupt.graceful():
      return command(args)
  return command(args)


if __name__ == "__main__":
  sys.exit(main())
