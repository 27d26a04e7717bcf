"""One table and one plot over every committed sweep folder: return and cost per task and algorithm.

    python -m experiments.overview results/cpu-2core      # -> overview.md, overview.csv, overview.png there

Reads `<root>/**/sweep.json` and the `summary.csv` beside it (one row per run) and writes, per sweep folder
and grid point, the seed mean of the last-100-episode return and cost with a 95% bootstrap interval
(`focops_jax.stats.bootstrap_mean_ci`, as results/README.md quotes them), the cost as a fraction of b,
the return as a fraction of the task's unconstrained PPO (when the root holds exactly one PPO sweep of that
task; Table 5's normalisation), how the envs' first episodes started, wall time, device and commit. The plot
puts each constrained result at (cost / b, return / PPO's return), one panel per task: the safe-RL
trade-off at a glance, feasible to the left of the dashed line.

Nothing is rerun; the files are derived from the folders, so rerunning the command after a new sweep keeps
them true. Every file is written atomically.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import json
import math
import os
import sys
from typing import Any, Sequence


from focops_jax import envs, names, provenance
from focops_jax.stats import bootstrap_mean_ci

ALGORITHM_ORDER = ("ppo", "ppo_lagrangian", "trpo_lagrangian", "cpo", "focops")


@dataclasses.dataclass(frozen=True)
class Entry:
  """One grid point of one sweep folder, over its seeds."""

  task: str
  algo: str
  folder: str                     # relative to the root
  point: tuple[tuple[str, float], ...]  # the sweep's axes at this point (empty for a seeds-only sweep)
  episode_start: str              # "staggered", or "together" (also for sweeps from before the option)
  seeds: int
  return_ci: tuple[float, float, float]
  cost_ci: tuple[float, float, float]
  threshold: float                # b, in the cost's unit
  wall_s: float
  compile_s: float
  device: str
  commit: str
  wall_complete: bool = True      # False: a resumed sweep from before totals were kept; wall_s is its last part
  setup: str = "gym"              # physics profile, J_C-hat estimator and collection where not the defaults

  @property
  def cost_ratio(self) -> float:
    return self.cost_ci[0] / self.threshold if self.threshold > 0 else math.nan


def _read_csv(path: str) -> list[dict[str, str]]:
  with open(path, newline="") as f:
    return list(csv.DictReader(f))


def sweep_wall_s(manifest: dict[str, Any]) -> tuple[float, bool]:
  """(seconds, complete): a resumed sweep's wall time is that of all its processes (`wall_s_all_segments`);
  one resumed from a checkpoint written before that was kept has only its last process's `wall_s`."""
  total = manifest.get("wall_s_all_segments")
  if total is not None:
    return float(total), True
  return float(manifest.get("wall_s", math.nan)), manifest.get("resumed_from_step") is None


def sweep_devices(folder: str, manifest: dict[str, Any]) -> str:
  """Every device the sweep ran on, in order (`provenance.json`'s attempts: a sweep resumed on another
  machine ran on both), else the manifest's, which names only the last process's."""
  devices: list[str] = []
  for attempt in provenance.read_attempts(folder):
    device = attempt.get("device")
    if device and device not in devices:
      devices.append(str(device))
  return " + ".join(devices) if devices else str(manifest.get("device", "?"))


def read_folder(folder: str, root: str) -> list[Entry]:
  """The entries of one sweep folder (one per grid point); a run that did not finish fails loudly. A sweep
  read out of a grid (experiments/grid_slices.py) has none: its runs are the grid's entry at that point."""
  with open(os.path.join(folder, "sweep.json")) as f:
    manifest = json.load(f)
  if "derived_from" in manifest:
    return []
  config = manifest["config"]
  discounted = bool(envs.make_env(config["env"], cost_mode=config.get("cost_mode", "paper"))
                   .threshold_is_discounted)  # the threshold's unit
  rows = [names.current(row, discounted) for row in _read_csv(os.path.join(folder, "summary.csv"))]
  if not rows:
    raise ValueError(f"{folder}/summary.csv has no runs")
  bad = [r["run"] for r in rows if r.get("status", "ok") != "ok"]
  if bad:
    raise ValueError(f"{folder}: runs {', '.join(bad)} did not finish (status != ok); the overview needs whole sweeps")
  axes = sorted(manifest.get("axes") or {})
  groups: dict[tuple[tuple[str, float], ...], list[dict[str, str]]] = {}
  for row in rows:
    groups.setdefault(tuple((name, float(row[name])) for name in axes), []).append(row)
  wall_s, complete = sweep_wall_s(manifest)
  entries = []
  for point, members in groups.items():
    returns = [float(r[names.RETURN_LAST100]) for r in members]
    costs = [float(r[names.last100(names.threshold_cost(discounted))]) for r in members]
    thresholds = {round(float(r["cost_threshold"]), 4) for r in members}
    if len(thresholds) != 1:  # cost_threshold is then an axis, and is in `point`
      raise ValueError(f"{folder}: runs of one grid point have different thresholds {sorted(thresholds)}")
    entries.append(Entry(
        task=config["env"], algo=config["algo"], folder=os.path.relpath(folder, root), point=point,
        episode_start="staggered" if config.get("stagger_episodes") else "together", seeds=len(members),
        return_ci=bootstrap_mean_ci(returns), cost_ci=bootstrap_mean_ci(costs), threshold=thresholds.pop(),
        wall_s=wall_s, compile_s=float(manifest.get("compile_s", math.nan)),
        device=sweep_devices(folder, manifest), commit=str(manifest.get("commit", "?")), wall_complete=complete,
        setup=setup_label(config, manifest.get("physics_profile"))))
  return entries


def setup_label(config: dict[str, Any], profile: dict[str, Any] | None = None) -> str:
  """`gym` or `fast (Newton i/l)`, the J_C-hat estimator, and the collection where not the default."""
  physics = config.get("physics", "gym")  # sweeps from before the field ran Gymnasium's model
  parts = [physics if physics == "gym" or not profile else
           f"{physics} (Newton {profile['solver_iterations']}/{profile['ls_iterations']})"]
  parts.append(f"J_C-hat {config.get('jc_estimator', 'finished_episodes')}")  # the old runs: finished_episodes
  if config.get("reset_each_iteration"):
    parts.append(f"reset each iteration, {config['num_envs']}×{config['unroll_length']}")
  return ", ".join(parts)


def collect(root: str) -> list[Entry]:
  """Every sweep folder under `root` (a folder with sweep.json and summary.csv), sorted by task, algorithm
  (ALGORITHM_ORDER) and folder."""
  folders = sorted(dirpath for dirpath, _, files in os.walk(root) if {"sweep.json", "summary.csv"} <= set(files))
  if not folders:
    raise ValueError(f"no sweep folders (sweep.json + summary.csv) under {root}")
  entries = [entry for folder in folders for entry in read_folder(folder, root)]
  rank = {name: i for i, name in enumerate(ALGORITHM_ORDER)}
  return sorted(entries, key=lambda e: (e.task, rank.get(e.algo, len(rank)), e.folder, e.point))


def ppo_reference(entries: Sequence[Entry]) -> dict[str, float]:
  """Per task, the mean return of its one unconstrained PPO entry; a task with none or several has none."""
  by_task: dict[str, list[Entry]] = {}
  for entry in entries:
    if entry.algo == "ppo":
      by_task.setdefault(entry.task, []).append(entry)
  return {task: found[0].return_ci[0] for task, found in by_task.items() if len(found) == 1}


def _ci(stat: tuple[float, float, float]) -> str:
  mean, low, high = stat
  digits = 0 if abs(mean) >= 100 else 1
  return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _ratio(value: float) -> str:
  return "" if not math.isfinite(value) else f"{value:.2f}"


def table_rows(entries: Sequence[Entry]) -> list[dict[str, Any]]:
  reference = ppo_reference(entries)
  rows = []
  for e in entries:
    ppo_return = reference.get(e.task, math.nan)
    rows.append({
        "task": e.task, "algo": e.algo, "folder": e.folder,
        "point": " ".join(f"{k}={v:g}" for k, v in e.point), "setup": e.setup, "episode_start": e.episode_start,
        "seeds": e.seeds,
        "return": e.return_ci[0], "return_low": e.return_ci[1], "return_high": e.return_ci[2],
        "cost": e.cost_ci[0], "cost_low": e.cost_ci[1], "cost_high": e.cost_ci[2], "threshold": e.threshold,
        "cost_over_b": e.cost_ratio, "return_over_ppo": e.return_ci[0] / ppo_return,
        "wall_s": e.wall_s, "wall_complete": e.wall_complete, "compile_s": e.compile_s, "device": e.device,
        "commit": e.commit})
  return rows


def markdown(rows: Sequence[dict[str, Any]], root: str) -> str:
  lines = [f"# Overview of {root}", "",
           "Generated by `python -m experiments.overview` from every sweep folder here; do not edit by hand. "
           "Per grid point: seed mean of the last-100-episode return and cost with a 95% bootstrap interval, "
           "the cost over b, the return over the task's unconstrained PPO (Table 5's normalisation). "
           "`together`: every env's first episode started at once (all sweeps from before `stagger_episodes`); "
           "`staggered`: the default since (docs/focops.md). Setup: the physics profile (docs/envs.md; sweeps "
           "from before the profiles ran `gym`), the J_C-hat estimator (sweeps from before the option: "
           "`finished_episodes`; `discounted_steps` is the default since) and, where not the default, the "
           "collection (docs/focops.md). Wall time: every process of a resumed sweep; `≥`: a "
           "resumed sweep from before that was recorded, its last process only. "
           "Read results/README.md for what each means.", "",
           "| task | algorithm | folder | point | first episodes | seeds | setup | return | cost | b | cost / b | "
           "return / PPO | wall s (compile) | device | commit |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
  for r in rows:
    lines.append(
        f"| {r['task']} | {r['algo']} | `{r['folder']}` | {r['point']} | {r['episode_start']} | {r['seeds']} | {r['setup']} | "
        f"{_ci((r['return'], r['return_low'], r['return_high']))} | {_ci((r['cost'], r['cost_low'], r['cost_high']))} | "
        f"{r['threshold']:g} | {_ratio(r['cost_over_b'])} | {_ratio(r['return_over_ppo'])} | "
        f"{'' if r['wall_complete'] else '≥ '}{r['wall_s']:.0f} ({r['compile_s']:.0f}) | {r['device']} | "
        f"{r['commit']} |")
  return "\n".join(lines) + "\n"


def csv_text(rows: Sequence[dict[str, Any]]) -> str:
  buffer = io.StringIO()
  writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
  writer.writeheader()
  writer.writerows(rows)
  return buffer.getvalue()


def plot(rows: Sequence[dict[str, Any]], path: str) -> None:
  """Per task, each constrained entry at (cost / b, return / PPO), with its cost interval as a bar."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  from focops_jax.plotting import save_figure

  constrained = [r for r in rows if r["algo"] != "ppo" and math.isfinite(r["cost_over_b"])]
  tasks = sorted({r["task"] for r in constrained})
  if not tasks:
    raise ValueError("no constrained sweep to plot")
  fig, axes = plt.subplots(1, len(tasks), figsize=(3.4 * len(tasks), 3.4), squeeze=False, constrained_layout=True)
  colours = {name: f"C{i}" for i, name in enumerate(ALGORITHM_ORDER)}
  markers = {"staggered": "o", "together": "^"}
  for ax, task in zip(axes[0], tasks):
    entries = [r for r in constrained if r["task"] == task]
    normalised = all(math.isfinite(r["return_over_ppo"]) for r in entries)  # per task: its PPO sweep or none
    ax.set_ylabel("return / unconstrained PPO's" if normalised else "return (no single PPO sweep)")
    for r in entries:
      y = r["return_over_ppo"] if normalised else r["return"]
      low, high = r["cost_low"] / r["threshold"], r["cost_high"] / r["threshold"]
      ax.errorbar(r["cost_over_b"], y, xerr=[[r["cost_over_b"] - low], [high - r["cost_over_b"]]],
                  fmt=markers[r["episode_start"]], color=colours.get(r["algo"], "k"), ms=6, capsize=2, lw=1)
    ax.axvline(1.0, color="tab:red", ls="--", lw=1)
    ax.set_title(task)
    ax.set_xlabel("cost / b")
    ax.grid(alpha=0.3)
  handles = [plt.Line2D([], [], color=colours[a], marker="o", ls="") for a in ALGORITHM_ORDER[1:]]
  handles += [plt.Line2D([], [], color="grey", marker=m, ls="") for m in markers.values()]
  fig.legend(handles, list(ALGORITHM_ORDER[1:]) + [f"first episodes {k}" for k in markers], loc="outside lower center",
             ncol=min(len(handles), 2 * len(tasks)), fontsize=8)  # a narrow figure wraps its legend
  save_figure(fig, path)


def write_overview(root: str, with_plot: bool = True) -> list[dict[str, Any]]:
  from focops_jax.metadata import write_atomic

  rows = table_rows(collect(root))
  write_atomic(os.path.join(root, "overview.md"), markdown(rows, root))
  write_atomic(os.path.join(root, "overview.csv"), csv_text(rows))
  if with_plot:
    plot(rows, os.path.join(root, "overview.png"))
  return rows


def main(argv: Sequence[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("root", help="a folder holding sweep folders, e.g. results/cpu-2core")
  parser.add_argument("--no-plot", action="store_true", help="write overview.md and overview.csv only")
  args = parser.parse_args(argv)
  try:
    rows = write_overview(args.root, with_plot=not args.no_plot)
  except (OSError, ValueError, KeyError) as error:
    print(f"experiments.overview: error: {error}", file=sys.stderr)
    return 2
  print(f"{len(rows)} entries -> {os.path.join(args.root, 'overview.md')}, overview.csv"
        + ("" if args.no_plot else ", overview.png"))
  return 0


if __name__ == "__main__":
  sys.exit(main())
