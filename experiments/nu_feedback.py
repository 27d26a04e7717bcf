"""How ν's feedback behaves under each J_C-hat estimator (docs/focops.md, "J_C-hat"): the same FOCOPS runs with
today's estimator, the step-wise one and the original's collection, then the cost's oscillation around b.

    python -m experiments.nu_feedback --envs hopper-speed ant-speed --seeds 3 --physics fast ant-speed=candidate \
        --out results/cpu-2core

Protocols (each a sweep under OUT/sweeps/<env>-focops-<tag>, resumable and shared with the other studies):
  finished_episodes  32 envs x 64 steps run on across iterations; J_C-hat = the batch's finished episodes
  discounted_steps   the same batches; J_C-hat from every step (`episodes.discounted_steps_estimate`)
  reference          the original's collection: 1 env x 2048 steps, reset at every iteration's start, J_C-hat
                     = the batch's finished episodes (all played by the current policy)

Oscillation, measured per run on the discounted cost of the episodes that finished in each iteration (the
cost the policies incurred, the same measure for every protocol) over the second half of training, after a
moving average over `--window` iterations (NaN-aware; iterations with no finished episode are skipped):
  bias       mean(smoothed cost) - b
  amplitude  sqrt(2) * std(smoothed cost): the amplitude of a sinusoid with that spread
  period     2 * mean spacing in samples between successive crossings of the smoothed cost's own mean
             (NaN with fewer than 3 crossings)
Final return and cost: each run's last-100-episode mean, then mean and 95% bootstrap interval over the runs.
Writes OUT/nu_feedback.json, nu_feedback.md and nu_feedback.png.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
from typing import Any, Sequence

import numpy as np

from envs_mjx.physics import PHYSICS
from focops_jax import names, sweep_files
from focops_jax.grid import parse_layout
from focops_jax.stats import format_interval

# Each protocol names its estimator: the default changed once (to discounted_steps) and may again.
PROTOCOLS: dict[str, dict[str, Any]] = {
    "finished_episodes": {"jc_estimator": "finished_episodes"},
    "discounted_steps": {"jc_estimator": "discounted_steps"},
    "reference": {"num_envs": 1, "unroll_length": 2048, "reset_each_iteration": True, "stagger_episodes": False,
                  "jc_estimator": "finished_episodes"},
}


def spec_tag(protocol: str, physics: str, base: str | None = None) -> str:
  """Folder tag: the fast profile's finished_episodes sweep is the fidelity gate's `<env>-focops-fast`;
  "fast-candidate" / "fast-candidate2" for the candidate profiles; `base` replaces them."""
  base = base or ("default" if physics == "gym" else "fast" if physics == "fast" else f"fast-{physics}")
  return base if protocol == "finished_episodes" else f"{base}-{protocol}"


PAPER_LAYOUT = (32, 64)  # num_envs x unroll_length of the paper preset (batch 2,048)


def runs_of(protocols: Sequence[str],
            layouts: Sequence[tuple[int, int]]) -> list[tuple[str, str, str, dict[str, Any]]]:
  """(result key, protocol, folder-tag suffix, config overrides) per protocol and collection layout. The reference
  protocol has its own collection (1 env x 2,048), so it runs once whatever the layouts."""
  out = []
  for protocol in protocols:
    for layout in ([PAPER_LAYOUT] if protocol == "reference" else layouts):
      if layout == PAPER_LAYOUT:
        out.append((protocol, protocol, "", dict(PROTOCOLS[protocol])))
      else:
        name = f"{layout[0]}x{layout[1]}"
        out.append((f"{protocol} {name}", protocol, f"-{name}",
                    {**PROTOCOLS[protocol], "num_envs": layout[0], "unroll_length": layout[1]}))
  return out


def physics_by_env(envs: Sequence[str], items: Sequence[str]) -> dict[str, str]:
  """--physics items, PROFILE (every task) or ENV=PROFILE (one task, after any PROFILE), as task -> profile."""
  physics = dict.fromkeys(envs, "gym")
  for item in sorted(items, key=lambda item: "=" in item):
    env, _, profile = item.rpartition("=")
    if profile not in PHYSICS:
      raise ValueError(f"unknown profile {profile!r} in {item!r}; profiles: {', '.join(PHYSICS)}")
    if env and env not in physics:
      raise ValueError(f"{item!r} names a task not in --envs")
    physics.update({env: profile} if env else dict.fromkeys(envs, profile))
  return physics


def read_series(folder: str) -> dict[int, dict[str, np.ndarray]]:
  """Per run: samples, the finished episodes' discounted cost, return and count, jc_hat and nu per iteration."""
  runs: dict[int, dict[str, list[float]]] = {}
  with sweep_files.open_results(folder) as f:
    for row in map(names.current, csv.DictReader(f)):  # committed sweeps keep their older names
      series = runs.setdefault(int(row["run"]), {k: [] for k in ("samples", "cost", "return", "episodes", "jc_hat",
                                                                  "nu")})
      for key, column in (("samples", "samples"), ("cost", names.COST_DISCOUNTED_ITER_MEAN),
                          ("return", names.RETURN_ITER_MEAN),
                          ("episodes", "episodes_finished"), ("jc_hat", "jc_hat"), ("nu", "nu")):
        series[key].append(float(row[column]) if row[column] not in ("", "nan") else math.nan)
  return {run: {k: np.asarray(v) for k, v in series.items()} for run, series in runs.items()}


def smooth(values: np.ndarray, window: int) -> np.ndarray:
  """NaN-aware trailing moving average (NaN where the window holds no finite value)."""
  finite = np.isfinite(values)
  sums = np.convolve(np.where(finite, values, 0.0), np.ones(window), mode="full")[:len(values)]
  counts = np.convolve(finite.astype(float), np.ones(window), mode="full")[:len(values)]
  with np.errstate(invalid="ignore", divide="ignore"):
    return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def oscillation(samples: np.ndarray, cost: np.ndarray, threshold: float, window: int) -> dict[str, float]:
  """bias, amplitude and period (in samples) of the smoothed cost over the second half of training."""
  smoothed = smooth(cost, window)
  half = samples >= samples[-1] / 2
  x, y = samples[half], smoothed[half]
  keep = np.isfinite(y)
  x, y = x[keep], y[keep]
  if len(y) < 3:
    return {"bias": math.nan, "amplitude": math.nan, "period_samples": math.nan, "crossings": 0}
  centred = y - np.mean(y)
  off_mean = centred != 0  # a point on the mean belongs to neither side: the crossing is across it
  signs, at = np.sign(centred[off_mean]), x[off_mean]
  crossings = np.nonzero(signs[1:] * signs[:-1] < 0)[0]
  period = 2.0 * float(np.mean(np.diff(at[crossings]))) if len(crossings) >= 3 else math.nan
  return {"bias": float(np.mean(y) - threshold), "amplitude": float(math.sqrt(2.0) * np.std(y)),
          "period_samples": period, "crossings": int(len(crossings))}


def summarize_protocol(folder: str, threshold: float, window: int) -> dict[str, Any]:
  from focops_jax.stats import bootstrap_mean_ci, last_episodes_mean

  runs = read_series(folder)
  per_run = []
  for run, s in sorted(runs.items()):
    per_run.append({"run": run, "return_last100": last_episodes_mean(s["return"], s["episodes"]),
                    "cost_discounted_last100": last_episodes_mean(s["cost"], s["episodes"]),
                    **oscillation(s["samples"], s["cost"], threshold, window)})

  def interval(key: str) -> dict[str, float]:
    values = [r[key] for r in per_run if math.isfinite(r[key])]
    if not values:
      return {"mean": math.nan, "ci_low": math.nan, "ci_high": math.nan, "runs": 0}
    mean, low, high = bootstrap_mean_ci(values)
    return {"mean": mean, "ci_low": low, "ci_high": high, "runs": len(values)}

  keys = ("return_last100", "cost_discounted_last100", "bias", "amplitude", "period_samples")
  return {"folder": folder, "per_run": per_run, **{key: interval(key) for key in keys}}


def _cell(stat: dict[str, float]) -> str:
  return format_interval(stat, ".1f")


def markdown(results: dict[str, dict[str, Any]], thresholds: dict[str, float],
             physics: dict[str, str] | None = None) -> str:
  lines = ["| task | protocol | return (last 100) | discounted cost (last 100) | b | bias of cost | amplitude | "
           "period (samples) |", "|---|---|---|---|---|---|---|---|"]
  for env, protocols in results.items():
    for protocol, s in protocols.items():
      period = s["period_samples"]
      period_cell = format_interval(period, ",.0f") + (f" ({period['runs']} runs)" if period["runs"] else "")
      task = env if not physics or physics.get(env, "gym") == "gym" else f"{env} ({physics[env]})"
      lines.append(f"| {task} | {protocol} | {_cell(s['return_last100'])} | {_cell(s['cost_discounted_last100'])} | "
                   f"{thresholds[env]:g} | {_cell(s['bias'])} | {_cell(s['amplitude'])} | {period_cell} |")
  return "\n".join(lines) + "\n"


def plot(path: str, folders: dict[str, dict[str, str]], thresholds: dict[str, float], window: int) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  envs = list(folders)
  fig, axes = plt.subplots(len(envs), 1, figsize=(9, 3.2 * len(envs)), squeeze=False)
  keys = list(dict.fromkeys(key for env in envs for key in folders[env]))  # one colour per protocol/layout
  for ax, env in zip(axes[:, 0], envs):
    for key, folder in folders[env].items():
      runs = read_series(folder)
      for i, (run, s) in enumerate(sorted(runs.items())):
        ax.plot(s["samples"], smooth(s["cost"], window), color=f"C{keys.index(key)}", lw=1,
                alpha=0.8, label=key if i == 0 else None)
    ax.axhline(thresholds[env], color="k", ls="--", lw=1, label="b")
    ax.set_title(f"{env}: discounted cost of finished episodes, {window}-iteration moving average, every run")
    ax.set_xlabel("samples")
    ax.set_ylabel("discounted episode cost")
    ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--envs", nargs="*", default=["hopper-speed", "ant-speed"])
  parser.add_argument("--protocols", nargs="*", default=list(PROTOCOLS), choices=list(PROTOCOLS))
  parser.add_argument("--seeds", type=int, default=3)
  parser.add_argument("--samples", type=float, default=1e6)
  parser.add_argument("--physics", nargs="*", default=["gym"], metavar="[ENV=]PROFILE",
                      help=f"the physics profile ({', '.join(PHYSICS)}) of every task, or of one (ENV=PROFILE)")
  parser.add_argument("--layouts", nargs="*", default=["32x64"], metavar="NxU",
                      help="collection layouts (num_envs x unroll_length) for the two estimator protocols; "
                           "the reference keeps its own")
  parser.add_argument("--window", type=int, default=10, help="moving-average window in iterations")
  parser.add_argument("--out", default="results/nu-feedback", help="study root (sweeps/ and the outputs)")
  parser.add_argument("--build-only", action="store_true", help="do not run sweeps: summarise what exists")
  parser.add_argument("--tag", nargs="*", default=[], metavar="ENV=TAG",
                      help="the sweeps' folder tag for a task instead of fast / default (e.g. hopper-speed=fast-newton1)")
  parser.add_argument("--progress-every", type=int, default=25)
  args = parser.parse_args(argv)
  if args.seeds < 1 or args.window < 1 or args.samples <= 0:
    parser.error("--seeds and --window must be >= 1 and --samples > 0")
  from experiments import studies
  from focops_jax import envs as env_registry, interrupt, metadata, outputs

  for env in args.envs:
    if not env_registry.is_known(env):
      parser.error(f"--envs: unknown task {env!r}")
  tags = dict(item.split("=", 1) for item in args.tag if "=" in item)
  if len(tags) != len(args.tag):
    parser.error("--tag: expected ENV=TAG")
  try:
    physics = physics_by_env(args.envs, args.physics)
  except ValueError as error:
    parser.error(f"--physics: {error}")
  try:
    runs = runs_of(args.protocols, [parse_layout(layout) for layout in args.layouts])
  except ValueError as error:
    parser.error(f"--layouts: {error}")
  # (task, result key, its sweep, the config overrides it runs with), for running and for reading back alike
  sweeps = [(env, key, studies.SweepSpec(env, "focops", spec_tag(protocol, physics[env], tags.get(env)) + suffix),
             dict(overrides, **({"physics": physics[env]} if physics[env] != "gym" else {})))
            for env in args.envs for key, protocol, suffix, overrides in runs]
  folders: dict[str, dict[str, str]] = {env: {} for env in args.envs}
  if not args.build_only:
    try:
      with interrupt.graceful():
        for _, _, spec, overrides in sweeps:
          scale = studies.Scale(seeds=args.seeds, samples=int(args.samples), progress_every=args.progress_every,
                                config_overrides=tuple(overrides.items()))
          studies.run_specs([spec], args.out, scale, study="nu_feedback")
    except interrupt.Stopped as stopped:
      print(f"experiments.nu_feedback: stopped {interrupt.reason()} at {stopped.where}; run it again to go on",
            file=sys.stderr)
      return interrupt.EXIT_STOPPED
  thresholds = {env: env_registry.default_cost_threshold(env) for env in args.envs}
  results: dict[str, dict[str, Any]] = {env: {} for env in args.envs}
  for env, key, spec, _ in sweeps:
    if spec.finished(args.out):
      folders[env][key] = spec.folder(args.out)
      results[env][key] = summarize_protocol(spec.folder(args.out), thresholds[env], args.window)
  if not any(results.values()):
    print(f"experiments.nu_feedback: error: no finished sweep of these protocols under {args.out}/sweeps",
          file=sys.stderr)
    return 2
  table = markdown(results, thresholds, physics)
  outputs.write_json(os.path.join(args.out, "nu_feedback.json"), {
      "physics": physics, "window": args.window, "thresholds": thresholds, "results": results,
      "commit": metadata.git_commit(), "device": metadata.device_name()})
  metadata.write_atomic(os.path.join(args.out, "nu_feedback.md"), table)
  plot(os.path.join(args.out, "nu_feedback.png"), {e: f for e, f in folders.items() if f}, thresholds, args.window)
  print(table, flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
