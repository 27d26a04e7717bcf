"""`focops train`: one run, its flags, its checks before any compile, and its files (registered in cli.COMMANDS).

The host loop (chunks, checkpoints, --resume, a stop on a signal) is focops_jax/runner.py's; this module
says what a chunk means to a train run: a progress line, metrics.csv/json and the logging sinks after each,
failure.json when the run becomes non-finite, and params.npz, curves.png, summary.json at the end.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
import typing
from typing import TYPE_CHECKING, Annotated, Any, Optional, Sequence

import tyro

from focops_jax import flags, interrupt, names, presets
from focops_jax.config import FIELD_HELP, TrainConfig, bound_unit
from focops_jax.flags import EXIT_NONFINITE, check_count

if TYPE_CHECKING:
  from focops_jax import runner

# Every TrainConfig field except `env` becomes an optional flag; unset flags keep the preset's or the config
# file's value (focops_jax/presets.py).
_OVERRIDABLE = [f for f in dataclasses.fields(TrainConfig) if f.name != "env"]
_FLAG_TYPES = {"total_samples": flags.Samples}  # fields whose flag reads more than their type: 1e6 samples


def _field_type(field: dataclasses.Field) -> Any:
  # config.py uses postponed annotations: resolve the string in that module's namespace.
  kind = field.type
  kind = eval(kind, vars(sys.modules[TrainConfig.__module__])) if isinstance(kind, str) else kind
  args = [a for a in typing.get_args(kind) if a is not type(None)]
  return args[0] if len(args) == 1 and type(None) in typing.get_args(kind) else kind  # X | None -> X


def _metavar(kind: Any) -> str:
  """The flag's value in --help (tyro's own would read {None}|FLOAT: None is the flag left out)."""
  if kind is flags.Samples:
    return "N"
  if typing.get_origin(kind) is tuple:
    return f"{_metavar(typing.get_args(kind)[0])} [...]"
  return {bool: "{True,False}", int: "INT", float: "FLOAT"}.get(kind, "STR")


TrainOverrides = dataclasses.make_dataclass(
    "TrainOverrides",
    [(f.name, Annotated[Optional[_FLAG_TYPES.get(f.name, _field_type(f))],
                        tyro.conf.arg(help=FIELD_HELP[f.name], metavar=_metavar(_FLAG_TYPES.get(f.name, _field_type(f))))],
      dataclasses.field(default=None)) for f in _OVERRIDABLE],
    frozen=True)
TrainOverrides.__doc__ = "Explicit flags: they override the --config file and the preset; unset = their value."


@dataclasses.dataclass(frozen=True)
class TrainArgs:
  """Train one policy with any of the five algorithms (FOCOPS, PPO, PPO-Lagrangian, TRPO-Lagrangian, CPO) on a
  task: progress, metrics, curves, final parameters."""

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
  """Continue the run in --out from its newest complete checkpoint, with the run's own settings (its
  config.toml); --total-samples may grow to extend it, other settings given must be the run's."""
  force: bool = False
  """Start a new run in --out even where one is already there: that run's files are moved to
  <out>/superseded-<time>/ first."""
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


def help_defaults(argv: Sequence[str]) -> dict[str, Any]:
  """tyro's `default` and `description` for `focops train --help`: each hyperparameter at the value this
  command would run with when its flag is left out, under the --preset, --env, --algo and --config given
  beside --help (the paper preset's for hopper-speed and FOCOPS without them), instead of None."""
  given = {name: next(iter(flags.given_values(argv, [f"--{name}"])), None) for name in ("env", "preset", "config",
                                                                                       "algo")}
  try:
    resolved = presets.resolve(env=given["env"], preset=given["preset"], config_file=given["config"],
                               flags={"algo": given["algo"]})
  except ValueError:  # a bad value beside --help: the plain defaults here; running the command names the error
    resolved = presets.resolve()
  config = resolved.config
  source = f"the {resolved.preset} preset" + (f" and {resolved.config_file}" if resolved.config_file else "")
  description = (f"{' '.join(TrainArgs.__doc__.split())}\n\nThe defaults shown are {source} for {config.env} "
                 f"and {config.algo} ({config.num_envs} envs x {config.unroll_length} steps = {config.batch_size:,}"
                 " samples per iteration): --preset, --env, --algo and --config given with --help change them (the "
                 "paper preset is Table 3's column of each algorithm, with G.2.2's settings on the circle tasks).")
  values = {f.name: getattr(config, f.name) for f in _OVERRIDABLE}
  return {"default": TrainArgs(overrides=TrainOverrides(**values)), "description": description}


def _fmt(x: float) -> str:
  return "n/a" if not math.isfinite(x) else f"{x:,.1f}" if abs(x) >= 10 else f"{x:.3f}"


def config_from_args(args: TrainArgs) -> TrainConfig:
  """Preset < config file < explicit flags (focops_jax/presets.py)."""
  return presets.resolve(env=args.env, preset=args.preset, config_file=args.config,
                         flags=dataclasses.asdict(args.overrides)).config


@dataclasses.dataclass(frozen=True)
class TrainPlan:
  """What `focops train` runs, checked once (`train_plan`) before anything compiles."""

  args: "TrainArgs"
  config: TrainConfig
  run_dir: str
  checkpoint_dir: str
  resume_meta: dict[str, Any] | None  # the newest checkpoint's meta when resuming
  extended_from: int | None = None    # the iterations the resumed run was set to, where --total-samples grew


# What a --resume may change in a train run: the sample budget, upward (the run is extended), and the flags
# outside TrainConfig (chunking, checkpoints, plots, logging), which do not change what is computed.
EXTENDABLE = ("total_samples",)
RESUME_MAY_CHANGE = ("only --total-samples may grow (to extend the run; the learning rates then anneal to 0 at "
                     "the new end), and --progress-every, --checkpoint-every, --plot and the logging flags may "
                     "change")


def train_identity(config: TrainConfig) -> dict[str, Any]:
  """What a train checkpoint must match to be resumed: every config field (`config.identity_fields`)."""
  from focops_jax import outputs
  from focops_jax.config import identity_fields

  return {"kind": "train", "config": identity_fields(config), **outputs.physics_model_identity(config)}


def train_plan(args: TrainArgs) -> TrainPlan:
  """Validate every flag, the run folder and (with --resume) the checkpoint, before anything compiles."""
  check_count("--progress-every", args.progress_every, 1)
  check_count("--checkpoint-every", args.checkpoint_every, 0)
  if args.resume and args.checkpoint_every == 0:
    raise ValueError("--resume needs checkpoints to go on writing: --checkpoint-every must be > 0")
  if args.resume and args.force:
    raise ValueError("--resume continues the run in --out, --force replaces it: pass one of them")
  # A new run's config from the flags first: a bad value is refused before the imports below load JAX. A
  # resumed run's config is its own (config.toml) with the flags on top.
  plan = _resume_plan(args) if args.resume else None
  config = plan.config if plan is not None else config_from_args(args)
  given = [name for name, value in dataclasses.asdict(args.overrides).items() if value is not None]
  for line in presets.warnings_for(config, given):
    flags.warn("focops train", line)
  from focops_jax import checkpoint, logging_sinks

  logging_sinks.options_from(args).check()
  if plan is not None:
    return plan
  run_dir = checkpoint.check_writable_dir(args.out or _default_out(config), "--out")
  checkpoint.check_new_run(run_dir, args.force)
  return TrainPlan(args=args, config=config, run_dir=run_dir, checkpoint_dir=os.path.join(run_dir, "checkpoints"),
                   resume_meta=None)


def _default_out(config: TrainConfig) -> str:
  return os.path.join("runs", f"{config.env}-{config.algo}-seed{config.seed}")


def _resume_plan(args: TrainArgs) -> TrainPlan:
  """--resume: the run's own config with the flags given on top, refused where they change more than
  `RESUME_MAY_CHANGE` allows; then its newest checkpoint, checked against that config."""
  from focops_jax import checkpoint

  run_dir = os.path.abspath(args.out or _default_out(config_from_args(args)))
  if not os.path.isdir(run_dir):
    raise ValueError(f"--resume: {run_dir} does not exist, so there is no run to resume (is --out the run's "
                     "folder?)")
  checkpoint.check_writable_dir(run_dir, "--out")
  config, differences = presets.resume_config(
      presets.run_config(run_dir), env=args.env, preset=args.preset, config_file=args.config,
      flags=dataclasses.asdict(args.overrides), may_grow=EXTENDABLE)
  if differences:
    raise presets.refuse_resume(run_dir, differences, RESUME_MAY_CHANGE)
  checkpoint_dir = os.path.join(run_dir, "checkpoints")
  meta = checkpoint.check_run_folder(checkpoint_dir, resume=True, expected=train_identity(config),
                                     may_grow=EXTENDABLE)
  before = config.replace(total_samples=int(meta["identity"]["config"]["total_samples"]))
  return TrainPlan(args=args, config=config, run_dir=run_dir, checkpoint_dir=checkpoint_dir, resume_meta=meta,
                   extended_from=before.num_iterations if before.num_iterations < config.num_iterations else None)


def _last_100_mean(metrics: dict[str, Any], key: str) -> float:
  """The mean over the last 100 finished episodes (the paper's statistic): with 1000-step episodes most
  chunks end none, and the latest iteration's few episodes are noise."""
  from focops_jax.stats import last_episodes_mean

  return last_episodes_mean(metrics[key], metrics["episodes_finished"])


def train(plan: TrainPlan) -> int:
  import jax

  from focops_jax import checkpoint, logging_sinks, metadata, outputs, plotting, progress, provenance, runner
  from focops_jax.train import make_train, nonfinite_quantities

  args, config, run_dir = plan.args, plan.config, plan.run_dir
  if args.force:
    checkpoint.set_aside_run(run_dir, log=lambda line: print(f"focops train: {line}", file=sys.stderr, flush=True))
  trainer = make_train(config)
  hparams = trainer.hparams()
  env = trainer.env
  threshold = float(hparams.cost_threshold)
  outputs.write_json(os.path.join(run_dir, "config.json"), outputs.run_manifest(
      config, {"cost_threshold": threshold, "threshold_is_discounted": bool(env.threshold_is_discounted)}))
  provenance.record_run(run_dir, config, "train", args)
  checkpoints = checkpoint.Checkpointer(plan.checkpoint_dir) if args.checkpoint_every > 0 else None
  total = config.num_iterations
  cost_key = names.threshold_cost(env.threshold_is_discounted)  # the per-iteration cost in b's unit

  run = runner.Run(checkpoints, train_identity(config), args.checkpoint_every)
  history: list[dict[str, Any]] = []
  done = 0
  if plan.resume_meta is not None:
    restored = run.restore(jax.eval_shape(trainer.init, None, hparams),
                           log=lambda line: print(line, file=sys.stderr, flush=True), may_grow=EXTENDABLE)
    state, done = restored.state, int(restored.meta["iteration"])
    history.append(restored.history)
    _warn_if_versions_differ(restored.meta)
    extended = "" if plan.extended_from is None else f", extended from {plan.extended_from} iterations" + (
        f" (the learning rates follow the anneal of a run of {total} iterations from here)" if config.anneal_lr else "")
    print(f"resuming {run_dir} from its checkpoint at iteration {done} of {total}{extended}", flush=True)
  else:
    state = trainer.init(None, hparams)  # key from hparams.seed
  chunk = runner.chunk_size(total, args.progress_every, args.checkpoint_every, done)
  cost_last100 = names.last100(cost_key)
  print(f"{config.algo} on {config.env}: {total} iterations x {config.batch_size} samples "
        f"({config.num_envs} envs x {config.unroll_length} steps), device {metadata.device_name()}, "
        f"b = {threshold:g} on {cost_last100} (the {bound_unit(env.threshold_is_discounted, env.cost_discount, config.cost_mode)}) "
        f"-> {run_dir}; *_last100: {names.LAST100_MEANING}", flush=True)
  sinks = logging_sinks.open_sinks(run_dir, logging_sinks.options_from(args), dataclasses.asdict(config),
                                   history=outputs.concat_metrics(history) if history else None)
  total_samples = total * config.batch_size
  display = progress.open_display(total_samples, done * config.batch_size, f"{config.algo} on {config.env}")
  display.print(f"{'iter':>6} {'samples':>10} {names.RETURN_LAST100:>14} {cost_last100:>{len(cost_last100)}} "
                f"{'nu':>7} {'kl':>8} {'epochs':>6} {'samples/s':>10} {'eta':>12}")
  rates, pace = progress.Rate(done * config.batch_size), progress.Pace(total_samples)

  def on_chunk(c: runner.Chunk) -> bool:
    """Progress line, metrics files and sinks; on a non-finite run, its report and a halt."""
    now, samples = time.perf_counter(), int(c.metrics["samples"][-1])
    rate, compile_note = rates.tick(samples, now), ""
    if pace.since is None:  # this chunk compiled the program: its pace is not the run's (rate: NaN)
      compile_note = f"  (first chunk incl. compile: {now - run.t0:.1f} s)"
      pace.start(samples, now)
    left = pace.left(samples, now)
    mask = int(c.metrics["nonfinite"][-1])
    if mask:
      display.close()  # the report goes to stderr, below the bar
      failed_at = int(jax.device_get(c.state.guard.failed_iteration))
      sinks.write(c.metrics, upto=failed_at - c.start)
      sinks.close(EXIT_NONFINITE)
      _report_nonfinite(run_dir, run, c.history, failed_at, nonfinite_quantities(mask),
                        c.saved if run.checkpoints is not None and c.saved > 0 else None)
      return False
    display.print(
        f"{c.done:>6} {samples:>10,} {_fmt(_last_100_mean(c.history, names.RETURN_ITER_MEAN)):>14} "
        f"{_fmt(_last_100_mean(c.history, cost_key)):>{len(cost_last100)}} {float(c.metrics['nu'][-1]):>7.3f} "
        f"{float(c.metrics['kl'][-1]):>8.4f} {float(c.metrics['epochs'][-1]):>6.1f} "
        f"{_fmt(rate):>10} {progress.format_seconds(left):>12}{compile_note}")
    display.update(samples, rate, left)
    outputs.write_metrics(run_dir, c.history)
    sinks.write(c.metrics, rate)
    return True

  try:
    segment = run.drive(lambda s: trainer.run(s, hparams, num_iterations=chunk), state, total=total, chunk=chunk,
                        first=done, history=history, on_chunk=on_chunk,
                        snapshot=lambda done, metrics: (done, metrics, {"iteration": done}))
  finally:
    display.close()  # the terminal's bar ends whatever ended the loop
  if segment.end == "halted":
    return EXIT_NONFINITE
  if segment.end == "stopped":
    sinks.close(interrupt.EXIT_STOPPED)
    where = (f"checkpoint {os.path.join(plan.checkpoint_dir, str(segment.done))}; --resume continues from it"
             if run.checkpoints is not None else "no checkpoint (--checkpoint-every 0): a rerun with --force "
             "starts over")
    run.close()
    print(f"focops train: stopped {interrupt.reason()} at iteration {segment.done} of {total}: {run_dir}/metrics.csv "
          f"holds the iterations so far; {where}", file=sys.stderr, flush=True)
    return interrupt.EXIT_STOPPED
  all_metrics = segment.history
  outputs.write_metrics(run_dir, all_metrics)  # a resumed run that had nothing left to do rewrites them too
  wall = run.seconds()
  outputs.save_params(os.path.join(run_dir, "params.npz"), jax.device_get(trainer.policy_params(segment.state)))
  if args.plot:
    plotting.plot_learning_curves(all_metrics, os.path.join(run_dir, "curves.png"), threshold=threshold,
                                  cost_key=cost_key, title=f"{config.algo} on {config.env}")
  outputs.write_json(os.path.join(run_dir, "summary.json"), {
      "wall_s": wall, "wall_s_all_segments": run.elapsed_s(wall),
      "samples": int(all_metrics["samples"][-1]),
      **{names.last100(n): _last_100_mean(all_metrics, n) for n in names.SUMMARIZED},
      "statistic": f"*_last100: {names.LAST100_MEANING}", "cost_threshold": threshold,
      "threshold_statistic": cost_last100, "device": metadata.device_name(),
      "resumed_from_iteration": None if plan.resume_meta is None else int(plan.resume_meta["iteration"])})
  run.close()
  sinks.close()
  stale_failure = os.path.join(run_dir, "failure.json")
  if os.path.exists(stale_failure):  # from an earlier attempt that this one got past: kept, renamed
    os.replace(stale_failure, os.path.join(run_dir, "failure-superseded.json"))
  print(f"done in {wall:.1f} s: {run_dir}/metrics.csv, curves.png, params.npz", flush=True)
  return 0


def _report_nonfinite(run_dir: str, run: runner.Run, all_metrics: dict[str, Any], failed_at: int,
                      quantities: list[str], last_checkpoint: int | None) -> None:
  """Metrics up to the failing iteration, failure.json, a message on stderr; the last checkpoint stays."""
  from focops_jax import outputs

  upto = {name: values[:failed_at] for name, values in all_metrics.items()}
  outputs.write_metrics(run_dir, upto)
  directory = run.checkpoints.directory if run.checkpoints is not None else None
  where = (f"last good checkpoint: {os.path.join(directory, str(last_checkpoint))} (iteration "
           f"{last_checkpoint})" if last_checkpoint is not None else "no checkpoint was written before it")
  outputs.write_json(os.path.join(run_dir, "failure.json"), {
      "error": "nonfinite", "iteration": failed_at, "quantities": quantities,
      "last_good_checkpoint_iteration": last_checkpoint,
      "last_good_checkpoint": None if last_checkpoint is None else os.path.join(directory, str(last_checkpoint))})
  run.close()
  print(f"focops train: error: non-finite {', '.join(quantities)} at iteration {failed_at}: the run is frozen "
        f"at iteration {failed_at - 1}'s state; {where}; metrics up to the failure in {run_dir}/metrics.csv, "
        f"details in {run_dir}/failure.json", file=sys.stderr, flush=True)


def _warn_if_versions_differ(meta: dict[str, Any]) -> None:
  import jax

  from focops_jax.metadata import versions

  now = {"backend": jax.default_backend(), **versions()}
  then = {"backend": meta.get("backend"), **meta.get("versions", {})}
  changed = [f"{k} {then.get(k)} -> {now.get(k)}" for k in sorted(set(now) | set(then)) if then.get(k) != now.get(k)]
  if changed:
    print(f"warning: resuming under other software than the checkpoint was written with ({'; '.join(changed)}): "
          "the run goes on, but need not be bit-identical to an uninterrupted one", file=sys.stderr, flush=True)
