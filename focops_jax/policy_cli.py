"""`focops eval` and `focops export`: what to do with a trained policy (registered in cli.COMMANDS).

    focops eval runs/hopper --episodes 10 --seeds 10                  # MJX, deterministic + stochastic
    focops eval runs/hopper --backend gymnasium                       # + Gymnasium's MuJoCo, side by side
    focops eval runs/hopper/checkpoints/50 --video episode.mp4        # + a video and a per-step cost plot
    focops export runs/hopper policy.npz                              # arrays for focops_jax/numpy_policy.py

Every input is checked before anything compiles (exit code 2 with a message naming the flag or path);
see docs/evaluation.md for what the numbers are and how to read them.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from typing import Annotated, Any, Literal, Optional

import tyro

from focops_jax.flags import EXIT_BAD_INPUT, check_count
from focops_jax.stats import format_interval


@dataclasses.dataclass(frozen=True)
class EvalArgs:
  """Evaluate a trained policy: whole episodes on its task, mean (deterministic) and sampled (stochastic)
  actions, per-episode return and cost, bootstrap intervals, the constraint; JSON + a table."""

  path: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="RUN")]
  """A run folder written by `focops train` (its params.npz, else its newest checkpoint), a params .npz,
  its checkpoints/ folder (newest), one checkpoint folder checkpoints/<iteration>, or a finished sweep's
  folder with --run."""
  run: Optional[int] = None
  """With a sweep's folder: the run to evaluate (the `run` column of its summary.csv)."""
  cost_mode: Optional[Literal["paper", "safety_gymnasium"]] = None
  """Score the episodes by this cost (default: the run's own): paper (b on the discounted episode cost) or
  safety_gymnasium (1 per step over the velocity limit, b = 25 on the undiscounted sum), for comparing with
  Safety-Gymnasium / OmniSafe tables."""
  episodes: int = 10
  """Episodes per seed and mode."""
  seeds: str = "10"
  """Evaluation seeds: a count (10 = seeds 0..9) or a list (0,3,7); episode e of seed s starts from
  fold_in(PRNGKey(s), e)."""
  backend: Literal["mjx", "gymnasium"] = "mjx"
  """mjx: the MJX task only; gymnasium: also Gymnasium's MuJoCo (CPU, float64) version, side by side."""
  gym_physics: Literal["matched", "shipped"] = "matched"
  """With --backend gymnasium: matched = our solver settings copied into Gymnasium's model; shipped = as is."""
  env: Optional[str] = None
  """The task the policy must have been trained on (a check; default: the run's own)."""
  out: Optional[str] = None
  """Results JSON (default <run folder>/eval.json; a sweep's run: <sweep>/eval-run<N>.json)."""
  video: Optional[str] = None
  """Render the first seed's episode 0 with mean actions to this .mp4 or .gif, and its per-step cost to
  <video stem>-cost.png."""
  video_width: int = 640
  video_height: int = 480
  num_bootstrap: int = 1000
  """Bootstrap resamples for the 95% intervals."""


@dataclasses.dataclass(frozen=True)
class EvalPlan:
  args: EvalArgs
  saved: Any          # saved_policy.SavedPolicy
  trainer: Any        # train.Trainer: the env and networks exactly as training built them
  seeds: tuple[int, ...]
  out: str
  threshold: float
  cost_mode: str      # what the episodes are scored by (the run's own unless --cost-mode)
  video: Any = None   # video.VideoSettings when --video


def _writable_file(path: str, flag: str, suffixes: tuple[str, ...]) -> str:
  from focops_jax import checkpoint

  if not path.lower().endswith(suffixes):
    raise ValueError(f"{flag}: expected a path ending in {' or '.join(suffixes)}, got {path!r}")
  path = os.path.abspath(path)
  if os.path.isdir(path):
    raise ValueError(f"{flag}: {path} is a folder")
  checkpoint.check_writable_dir(os.path.dirname(path), flag)
  return path


def _scored_config(config: Any, cost_mode: str | None) -> Any:
  """The run's config under another cost mode: that mode's cost and its own default bound b (a bound the run
  set was in the other mode's unit)."""
  if cost_mode is None or cost_mode == config.cost_mode:
    return config
  try:
    return config.replace(cost_mode=cost_mode, cost_threshold=None)
  except ValueError as error:
    raise ValueError(f"--cost-mode {cost_mode}: {error}") from None


def _prefer_headless_gl() -> None:
  # MuJoCo picks its GL backend on import; a video needs a headless one unless the user chose otherwise.
  if "mujoco" not in sys.modules:
    os.environ.setdefault("MUJOCO_GL", "egl")


def eval_plan(args: EvalArgs) -> EvalPlan:
  """Every flag, the run and (as asked) Gymnasium and OpenGL, checked before anything compiles."""
  if args.video:
    _prefer_headless_gl()
  from focops_jax import grid, gym_backend, saved_policy
  from focops_jax.train import make_train

  check_count("--episodes", args.episodes, 1)
  check_count("--num-bootstrap", args.num_bootstrap, 2)
  seeds = grid.parse_seeds("--seeds", args.seeds)
  saved = saved_policy.load_saved_policy(args.path, "RUN", run=args.run)
  if args.env is not None and args.env != saved.config.env:
    raise ValueError(f"--env {args.env}: {saved.describe()} holds a policy trained on {saved.config.env!r}")
  scored = _scored_config(saved.config, args.cost_mode)
  trainer = make_train(scored)
  saved_policy.check_fits(saved, trainer.networks)
  task = trainer.env.env
  if args.backend == "gymnasium":
    gym_backend.make_gym_env(saved.config.env, task, args.gym_physics).close()
  settings = None
  if args.video:
    from focops_jax import video

    _writable_file(args.video, "--video", video.VIDEO_SUFFIXES)
    video.check_video_path(args.video)
    settings = video.VideoSettings(width=args.video_width, height=args.video_height)
    if getattr(task, "mj_model", None) is None:
      raise ValueError(f"--video: {saved.config.env} is not a MuJoCo task; there is nothing to render")
    try:
      video.FrameRenderer(task.mj_model, video.VideoSettings(width=16, height=16)).close()  # GL works here?
    except video.RenderError as error:
      raise ValueError(f"--video: {error}") from None
  default_out = "eval.json" if saved.run is None else f"eval-run{saved.run}.json"  # a file per run of a sweep
  out = _writable_file(args.out or os.path.join(saved.run_dir, default_out), "--out", (".json",))
  threshold = float(trainer.hparams().cost_threshold)
  return EvalPlan(args=args, saved=saved, trainer=trainer, seeds=seeds, out=out, threshold=threshold,
                  cost_mode=scored.cost_mode, video=settings)


def _number(x: float) -> str:
  if not math.isfinite(x):
    return "n/a"
  return f"{x:,.1f}" if abs(x) >= 100 else f"{x:.2f}" if abs(x) >= 0.01 or x == 0 else f"{x:.1e}"


def _interval(stat: dict[str, float]) -> str:
  return format_interval(stat, _number, missing=None)


def results_table(results: dict[str, dict[str, Any]]) -> str:
  """One row per backend x mode: return, discounted and undiscounted cost, length (means [95% CI]), and
  whether the mean cost in b's unit keeps the bound."""
  header = ["backend", "mode", "return [95% CI]", "cost_discounted [95% CI]", "cost_undiscounted [95% CI]",
            "length [95% CI]", "mean <= b", "episodes <= b"]
  cells = lambda backend, mode, s: [backend, mode, _interval(s["return"]), _interval(s["discounted_cost"]),
                                    _interval(s["cost"]), _interval(s["length"])]
  rows = [header]
  for backend, modes in results.items():
    for mode, result in modes.items():
      constraint = result["summary"]["constraint"]
      rows.append(cells(backend, mode, result["summary"]) +
                  ["yes" if constraint["satisfied"] else "NO", f"{constraint['fraction_of_episodes_satisfied']:.0%}"])
  for mode, result in results.get("gymnasium", {}).items():  # episodes paired by initial state
    rows.append(cells("gym - mjx", mode, result["minus_mjx"]))
  least = (11, 15, 30, 30, 30, 24, 11, 13)  # the usual widths; a wider cell (a 1,000-step length) widens its column
  widths = [max([least[i]] + [len(row[i]) + 2 for row in rows if i < len(row)]) for i in range(len(header))]
  return "\n".join("".join(f"{cell:<{width}}" for cell, width in zip(row, widths)).rstrip() for row in rows)


def _overlay(trace: dict[str, Any], threshold: float, discounted: bool, gamma: float, mode: str):
  import numpy as np

  alive = np.asarray(trace["alive"], bool)
  running_return = np.cumsum(np.where(alive, trace["reward"], 0.0))
  weights = gamma ** np.arange(alive.size) if discounted else np.ones(alive.size)
  running_cost = np.cumsum(np.where(alive, weights * trace["cost"], 0.0))
  unit = "disc. cost" if discounted else "cost"

  def text(t: int) -> tuple[str, str]:
    return (f"return\n{unit}\nstep", f"{running_return[t]:.1f}\n{running_cost[t]:.2f} (b {threshold:g})\n"
            f"{t + 1} ({mode})")

  return text


def evaluate_command(plan: EvalPlan) -> int:
  from focops_jax import evaluate, export, gym_backend, metadata, outputs
  from focops_jax.config import bound_unit

  args, saved, trainer, config = plan.args, plan.saved, plan.trainer, plan.saved.config
  env = trainer.env
  discounted = bool(env.threshold_is_discounted)
  unit = bound_unit(discounted, env.cost_discount, plan.cost_mode) + (
      "" if plan.cost_mode == config.cost_mode else f" (trained under {config.cost_mode})")
  print(f"{config.algo} on {config.env} from {saved.describe()}: {len(plan.seeds)} seeds x {args.episodes} "
        f"episodes per mode, b = {plan.threshold:g} on the {unit}", flush=True)
  t0 = time.perf_counter()
  runner = evaluate.make_episode_runner(env, trainer.networks, config.obs_clip)
  mjx = evaluate.evaluate(runner, saved.arrays, plan.seeds, args.episodes)
  timings = {"mjx_compile_s": mjx.compile_s, "mjx_run_s": mjx.run_s}

  def section(episodes: dict[str, Any]) -> dict[str, Any]:
    return {"summary": evaluate.summarize(episodes, plan.threshold, discounted, args.num_bootstrap),
            "episodes": evaluate.episode_table(episodes, plan.seeds, args.episodes, plan.threshold, discounted)}

  results = {"mjx": {mode: section(mjx.episodes[mode]) for mode in evaluate.MODES}}
  doc: dict[str, Any] = {}
  if args.backend == "gymnasium":
    t1 = time.perf_counter()
    policy = export.numpy_policy_from_saved(saved)
    gym_env = gym_backend.make_gym_env(config.env, env.env, args.gym_physics)
    try:
      gym = gym_backend.play_paired(env.env, gym_env, policy, runner, mjx, plan.seeds, args.episodes)
    finally:
      gym_env.close()
    results["gymnasium"] = {mode: section(gym[mode]) for mode in evaluate.MODES}
    for mode in evaluate.MODES:  # same initial states: per-episode differences
      results["gymnasium"][mode]["minus_mjx"] = evaluate.paired_difference(gym[mode], mjx.episodes[mode],
                                                                           args.num_bootstrap)
    timings["gymnasium_s"] = time.perf_counter() - t1
    doc["gymnasium"] = {"id": gym_backend.gym_id(config.env), "physics": args.gym_physics}
  render_error = None
  if plan.video is not None:
    from focops_jax import video

    trace, task, t2 = mjx.trace, env.env, time.perf_counter()
    doc["cost_plot"] = video.cost_plot_path(os.path.abspath(args.video))
    video.plot_episode_cost(doc["cost_plot"], trace, threshold=plan.threshold, threshold_is_discounted=discounted,
                            cost_discount=runner.cost_discount, episode_length=runner.episode_length,
                            title=f"{config.algo} on {config.env}: seed {plan.seeds[0]}, episode 0, mean action")
    overlay = _overlay(trace, plan.threshold, discounted, runner.cost_discount, "deterministic")
    try:
      doc["video"] = video.write_episode_video(os.path.abspath(args.video), task.mj_model, trace, float(task.dt),
                                               plan.video, overlay)
      doc["video"]["episode"] = {"mode": "deterministic", "seed": plan.seeds[0], "episode": 0}
    except video.RenderError as error:  # the GL check passed before; keep the results all the same
      render_error = str(error)
    timings["video_s"] = time.perf_counter() - t2
  outputs.write_json(plan.out, {
      "env": config.env, "algo": config.algo, "source": saved.source, "source_kind": saved.kind,
      "checkpoint_iteration": saved.step, "sweep_run": saved.run, "cost_mode": plan.cost_mode,
      "trained_cost_mode": config.cost_mode, "threshold": plan.threshold, "threshold_is_discounted": discounted,
      "cost_discount": runner.cost_discount, "episode_length": runner.episode_length, "seeds": list(plan.seeds),
      "episodes_per_seed": args.episodes, "num_bootstrap": args.num_bootstrap, "interval": "normal 95% bootstrap",
      **doc, "results": results, "timings": timings, "device": metadata.device_name(),
      "versions": metadata.versions(), "commit": metadata.git_commit()})
  print(results_table(results), flush=True)
  extras = "".join(f", {doc[k] if k == 'cost_plot' else doc[k]['path']}" for k in ("video", "cost_plot") if k in doc)
  print(f"done in {time.perf_counter() - t0:.1f} s: {plan.out}{extras}", flush=True)
  if render_error is not None:
    print(f"focops eval: error: --video: {render_error} (the results are written)", file=sys.stderr)
    return EXIT_BAD_INPUT
  return 0


@dataclasses.dataclass(frozen=True)
class ExportArgs:
  """Write a trained policy's weights and observation normaliser as plain arrays (.npz) for
  focops_jax/numpy_policy.py, which acts with NumPy alone."""

  path: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="RUN")]
  """A run folder, its params.npz, its checkpoints/ folder, one checkpoint folder, or a finished sweep's
  folder with --run (as for `focops eval`)."""
  out: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="OUT")]
  """The .npz to write, in a folder that exists; never a run's own params.npz."""
  force: bool = False
  """Write over OUT if it exists."""
  run: Optional[int] = None
  """With a sweep's folder: the run to export (the `run` column of its summary.csv)."""


@dataclasses.dataclass(frozen=True)
class ExportPlan:
  saved: Any  # saved_policy.SavedPolicy
  out: str


def export_plan(args: ExportArgs) -> ExportPlan:
  """The output path and the saved policy, checked against the networks its config builds."""
  from focops_jax import saved_policy
  from focops_jax.train import make_train

  out = _writable_file(args.out, "OUT", (".npz",))
  folder = os.path.dirname(out)
  if not os.path.isdir(folder):
    raise ValueError(f"OUT: the folder {folder} does not exist; export creates none (make it first)")
  run_weights = os.path.basename(out) == saved_policy.PARAMS_FILE
  if run_weights and os.path.exists(os.path.join(folder, saved_policy.CONFIG_FILE)):  # even with --force
    raise ValueError(f"OUT: {out} is a run's own {saved_policy.PARAMS_FILE}, which eval and export read; an export "
                     "(another format) would replace the run's weights: write it elsewhere")
  if os.path.exists(out) and not args.force:
    raise ValueError(f"OUT: {out} exists; pass --force to write over it, or choose another path")
  saved = saved_policy.load_saved_policy(args.path, "RUN", run=args.run)
  saved_policy.check_fits(saved, make_train(saved.config).networks)
  return ExportPlan(saved=saved, out=out)


def export_command(plan: ExportPlan) -> int:
  from focops_jax import export

  saved, out = plan.saved, plan.out
  policy = export.numpy_policy_from_saved(saved)
  export.write_policy(out, policy, env=saved.config.env, algo=saved.config.algo, source=saved.describe())
  print(f"{saved.config.algo} policy for {saved.config.env} from {saved.describe()}: obs {policy.observation_size}, "
        f"actions {policy.action_size}, hidden {[k.shape[1] for k, _ in policy.hidden]} -> {out}", flush=True)
  return 0
