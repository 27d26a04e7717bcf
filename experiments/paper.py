"""The supplement's studies, one command each: the sweeps they need, then the figure or table.

    python -m experiments.paper thresholds   # App. E: unconstrained PPO -> 25/50/75% cost thresholds
    python -m experiments.paper figure1      # PPO-L, TRPO-L, CPO, FOCOPS learning curves, 10 seeds
    python -m experiments.paper figure3      # FOCOPS at the three App. E thresholds
    python -m experiments.paper table4       # App. H: best constraint-satisfying seed, 10 unseen seeds
    python -m experiments.paper table5 ... table8   # App. I: lambda / nu_max sensitivity, normalised by PPO
    (--envs, --seeds, --samples scale a study down; --out is the study root, default results/paper)

Every sweep a study needs runs with `focops_jax.sweep.run_sweep` into `<out>/sweeps/<env>-<algo>-<what>`,
checkpointed: a study killed part way (or cut at a time limit) continues where it stopped when the same
command runs again, and a sweep that finished is read back, not rerun; studies share sweeps (Table 4
evaluates Figure 1's runs, Tables 5-8 and App. E share the unconstrained PPO runs). Builders write CSV,
PNG and Markdown next to `<out>/sweeps`, with the paper's numbers (experiments/paper_values.py) beside ours.

"Average of the last 100 episodes" (the paper's curves and tables): per run, the episode-weighted mean of
the last >= 100 finished episodes (`sweep.last_episodes_mean`); across seeds the bootstrap mean with a
normal 95% interval from 1000 resamples (`focops_jax.stats.bootstrap_mean_ci`).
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
from typing import Any, Callable, Sequence

import numpy as np

from envs_mjx.physics import PHYSICS
from experiments import paper_values
from focops_jax import compile_cache, interrupt, metadata, outputs
from focops_jax.plotting import save_figure
from focops_jax.stats import bootstrap_mean_ci
from focops_jax.thresholds import THRESHOLD_FRACTIONS, THRESHOLDS_FILE, calibrated_thresholds

SPEED_TASKS = ("ant-speed", "halfcheetah-speed", "hopper-speed", "humanoid-speed", "swimmer-speed",
               "walker2d-speed")
CIRCLE_TASKS = ("ant-circle", "humanoid-circle")
CONSTRAINED_ALGOS = ("ppo_lagrangian", "trpo_lagrangian", "cpo", "focops")
ALGO_LABELS = {"ppo": "PPO", "ppo_lagrangian": "PPO-L", "trpo_lagrangian": "TRPO-L", "cpo": "CPO",
               "focops": "FOCOPS"}
PAPER_LAMS = (0.1, 0.5, 1.0, 1.3, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0)    # Table 5
PAPER_NU_MAXS = (1.0, 2.0, 3.0, 5.0, 10.0, math.inf)              # Tables 6-8
UNSEEN_SEEDS = tuple(range(1000, 1010))                           # App. H: seeds no training run used


@dataclasses.dataclass(frozen=True)
class SweepSpec:
  env: str
  algo: str
  tag: str                                   # what the sweep varies, for its folder name
  axes: tuple[tuple[str, tuple[float, ...]], ...] = ()

  def folder(self, root: str) -> str:
    return os.path.join(root, "sweeps", f"{self.env}-{self.algo}-{self.tag}")

  def finished(self, root: str) -> bool:
    """Whether the sweep ran to its end in `root` (run_sweep writes sweep.json last)."""
    return os.path.exists(os.path.join(self.folder(root), "sweep.json"))


@dataclasses.dataclass(frozen=True)
class Scale:
  seeds: int = 10
  samples: int = 1_000_000
  runs_per_group: int | None = None
  progress_every: int = 10
  checkpoint_every: int = 25
  config_overrides: tuple[tuple[str, Any], ...] = ()   # e.g. smaller batches for a CPU smoke run


# ---- running the sweeps a study needs ----

def run_specs(specs: Sequence[SweepSpec], root: str, scale: Scale, log: Callable[[str], None] = print,
              study: str = "run_specs") -> None:
  """Each spec's sweep: skipped if finished with the same identity, resumed if checkpointed, else run."""
  from focops_jax.sweep import run_sweep, sweep_identity
  from focops_jax import checkpoint, provenance
  from focops_jax.config import paper_config

  for spec in specs:
    config = paper_config(spec.env, algo=spec.algo, total_samples=scale.samples, **dict(scale.config_overrides))
    axes = {name: values for name, values in spec.axes}
    seeds = tuple(range(scale.seeds))
    folder = spec.folder(root)
    identity = json.loads(json.dumps(checkpoint.jsonable(sweep_identity(config, axes, seeds))))
    done_file = os.path.join(folder, "sweep.json")
    if os.path.exists(done_file) and _read_json(done_file).get("identity") == identity:
      log(f"{folder}: finished, read back")
      continue
    resume = checkpoint.newest_step(os.path.join(folder, "checkpoints")) is not None
    os.makedirs(folder, exist_ok=True)
    # The same config.toml and provenance.json as `focops sweep` writes, so a study's sweep says what ran it.
    provenance.record_run(folder, config, study, {
        "env": spec.env, "algo": spec.algo, "axes": axes, "seeds": list(seeds), "samples": scale.samples,
        "runs_per_group": scale.runs_per_group, "config_overrides": dict(scale.config_overrides)},
        program="python -m experiments.paper")
    log(f"{folder}: {'resuming' if resume else 'running'} {ALGO_LABELS[spec.algo]} on {spec.env}, "
        f"{len(seeds)} seeds x {scale.samples:,} samples{' over ' + str(axes) if axes else ''}")
    run_sweep(config, axes, seeds, out_dir=folder, progress_every=scale.progress_every,
              runs_per_group=scale.runs_per_group, checkpoint_every=scale.checkpoint_every, resume=resume, log=log)
    manifest = _read_json(done_file)
    manifest["identity"] = identity
    outputs.write_json(done_file, manifest)


def _read_json(path: str) -> dict[str, Any]:
  with open(path) as f:
    return json.load(f)


@dataclasses.dataclass
class SweepRuns:
  """A finished sweep read back: per run its grid point and per-iteration metrics ([runs, iterations])."""

  folder: str
  points: list[dict[str, float]]
  metrics: dict[str, np.ndarray]
  threshold: float
  cost_key: str

  def last100(self, name: str) -> np.ndarray:
    """Per run: the last-100-episode mean of `name` at the end of training."""
    from focops_jax.sweep import last_episodes_mean

    return np.array([last_episodes_mean(v, e) for v, e in zip(self.metrics[name], self.metrics["episodes_finished"])])

  def curve(self, name: str) -> np.ndarray:
    """[runs, iterations]: the last-100-episode mean of `name` after each iteration (NaN before any)."""
    return np.stack([running_last_episodes_mean(v, e) for v, e in
                     zip(self.metrics[name], self.metrics["episodes_finished"])])

  def select(self, **point) -> np.ndarray:
    """Indices of the runs whose grid point has these values."""
    return np.array([i for i, p in enumerate(self.points)
                     if all(_same(p.get(k), v) for k, v in point.items())], dtype=int)


def _same(a: Any, b: Any) -> bool:
  return a is not None and (a == b or (math.isinf(a) and math.isinf(b) and a > 0 and b > 0))


def running_last_episodes_mean(values: np.ndarray, episodes: np.ndarray, count: int = 100) -> np.ndarray:
  """For every iteration i, `sweep.last_episodes_mean` of iterations 0..i (the mean over the last (about)
  `count` episodes finished up to i), from prefix sums instead of a pass per iteration: the window is the
  shortest run of whole iterations ending at i whose episodes reach `count` (all of them if fewer)."""
  values, episodes = np.asarray(values, np.float64), np.asarray(episodes, np.float64)
  counted = (episodes > 0) & np.isfinite(values)
  weights = np.where(counted, episodes, 0.0)
  weight_sums = np.concatenate([[0.0], np.cumsum(weights)])
  value_sums = np.concatenate([[0.0], np.cumsum(np.where(counted, values * weights, 0.0))])
  ends = np.arange(1, len(values) + 1)
  # Window start: the last prefix whose weight leaves >= count episodes after it (0 when none does).
  starts = np.maximum(np.searchsorted(weight_sums, weight_sums[ends] - count, side="right") - 1, 0)
  window = weight_sums[ends] - weight_sums[starts]
  with np.errstate(invalid="ignore", divide="ignore"):
    return np.where(window > 0, (value_sums[ends] - value_sums[starts]) / window, np.nan)


def read_sweep(folder: str) -> SweepRuns:
  from focops_jax import envs

  manifest = _read_json(os.path.join(folder, "sweep.json"))
  config = manifest["config"]
  with open(os.path.join(folder, "results.csv")) as f:
    rows = list(csv.DictReader(f))
  axes = list(manifest["axes"])
  runs = sorted({int(r["run"]) for r in rows})
  names = [k for k in rows[0] if k not in ("run", "env", "algo", "iteration")]
  iterations = max(int(r["iteration"]) for r in rows)
  metrics = {k: np.full((len(runs), iterations), np.nan) for k in names}
  points: list[dict[str, float]] = [{} for _ in runs]
  for r in rows:
    run, it = int(r["run"]), int(r["iteration"]) - 1
    for k in names:
      metrics[k][run, it] = float(r[k])
    points[run] = {k: float(r[k]) for k in axes + ["seed"]}
  discounted = bool(envs.make_env(config["env"]).threshold_is_discounted)  # J_C-hat's unit, as training's
  threshold = float(rows[0]["cost_threshold"])
  return SweepRuns(folder=folder, points=points, metrics=metrics, threshold=threshold,
                   cost_key="episode_discounted_cost" if discounted else "episode_cost")


# ---- statistics shared by the builders ----

def seed_statistic(values: np.ndarray) -> tuple[float, float, float]:
  """Bootstrap mean and normal 95% interval over seeds, ignoring seeds without a finished episode."""
  finite = np.asarray(values, np.float64)
  finite = finite[np.isfinite(finite)]
  return bootstrap_mean_ci(finite) if finite.size else (math.nan, math.nan, math.nan)


def curve_band(curves: np.ndarray) -> np.ndarray:
  """[iterations, 3]: bootstrap mean, low, high over seeds (rows of `curves`) at every iteration."""
  return np.array([seed_statistic(curves[:, i]) for i in range(curves.shape[1])])


# ---- the studies ----

def thresholds_specs(envs: Sequence[str]) -> list[SweepSpec]:
  return [SweepSpec(env, "ppo", "unconstrained") for env in envs]


def build_thresholds(root: str, envs: Sequence[str], write_registry: bool = False) -> dict[str, Any]:
  """App. E: 25/50/75% of the last-100-episode cost of unconstrained PPO after its samples (seed mean)."""
  table = {}
  for spec in thresholds_specs(envs):
    runs = read_sweep(spec.folder(root))
    cost = float(np.nanmean(runs.last100(runs.cost_key)))
    table[spec.env] = {"ppo_cost": cost, "cost_unit": runs.cost_key,
                       **{f"{int(100 * f)}%": f * cost for f in THRESHOLD_FRACTIONS},
                       "paper_threshold": _paper_threshold(spec.env)}
  doc = {"study": "thresholds (App. E)", "thresholds": table, **_provenance(root)}
  outputs.write_json(os.path.join(root, "thresholds.json"), doc)
  lines = ["| task | PPO cost (last 100 episodes) | 25% | 50% | 75% | paper's b (Figure 1) |", "|---|---|---|---|---|---|"]
  for env, row in table.items():
    lines.append(f"| {env} | {row['ppo_cost']:.2f} | {row['25%']:.2f} | {row['50%']:.2f} | {row['75%']:.2f} | "
                 f"{row['paper_threshold']} |")
  metadata.write_atomic(os.path.join(root, "thresholds.md"), "\n".join(lines) + "\n")
  if write_registry:  # what `--cost-threshold calibrated` reads
    outputs.write_json(THRESHOLDS_FILE, doc)
  return doc


def _paper_threshold(env: str) -> float | None:
  import envs_mjx

  return float(envs_mjx.default_config(env).paper_threshold) if env in envs_mjx.names() else None


def figure1_specs(envs: Sequence[str]) -> list[SweepSpec]:
  return [SweepSpec(env, algo, "default") for env in envs for algo in CONSTRAINED_ALGOS]


def build_figure1(root: str, envs: Sequence[str], name: str = "figure1") -> None:
  """Learning curves per task: bootstrap mean and 95% band over seeds of the last-100-episode return and
  cost, per algorithm, threshold drawn; CSV of the same numbers. An algorithm with no finished sweep in
  `root` (--build-only where only some ran) is left out of its panel, as Table 4 marks it "not run"."""
  series = {}
  for spec in figure1_specs(envs):
    if not spec.finished(root):
      continue
    runs = read_sweep(spec.folder(root))
    series[(spec.env, ALGO_LABELS[spec.algo])] = (runs.metrics["samples"][0], curve_band(runs.curve("episode_return")),
                                                   curve_band(runs.curve(runs.cost_key)), runs.threshold)
  if not series:
    raise ValueError(f"no finished sweep of {', '.join(envs)} under {root}: nothing to draw Figure 1 from")
  _write_curves(root, name, envs, series)


def figure3_specs(envs: Sequence[str], root: str) -> list[SweepSpec]:
  """FOCOPS over the App. E thresholds: those of the thresholds study in the same root if it ran there,
  else the registry's."""
  local = os.path.join(root, "thresholds.json")
  path = local if os.path.exists(local) else None
  return [SweepSpec(env, "focops", "calibrated", (("cost_threshold", calibrated_thresholds(env, path)),))
          for env in envs]


def build_figure3(root: str, envs: Sequence[str]) -> None:
  series = {}
  for spec in figure3_specs(envs, root):
    runs = read_sweep(spec.folder(root))
    for fraction, b in zip(THRESHOLD_FRACTIONS, dict(spec.axes)["cost_threshold"]):
      chosen = runs.select(cost_threshold=b)
      series[(spec.env, f"b = {int(100 * fraction)}% ({b:.1f})")] = (
          runs.metrics["samples"][0], curve_band(runs.curve("episode_return")[chosen]),
          curve_band(runs.curve(runs.cost_key)[chosen]), b)
  _write_curves(root, "figure3", envs, series)


def _write_curves(root: str, name: str, envs: Sequence[str], series: dict) -> None:
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["env", "line", "samples", "return_mean", "return_low", "return_high", "cost_mean", "cost_low",
                   "cost_high", "threshold"])
  fig, axes = plt.subplots(2, len(envs), figsize=(3.2 * len(envs), 5.6), squeeze=False)
  for column, env in enumerate(envs):
    for (series_env, label), (samples, ret, cost, b) in series.items():
      if series_env != env:
        continue
      for row, band in ((0, ret), (1, cost)):
        line, = axes[row, column].plot(samples, band[:, 0], label=label, linewidth=1.2)
        axes[row, column].fill_between(samples, band[:, 1], band[:, 2], alpha=0.2, color=line.get_color())
      axes[1, column].axhline(b, color=line.get_color() if name == "figure3" else "black", linestyle="--",
                              linewidth=0.8)
      for i, s in enumerate(samples):
        writer.writerow([env, label, int(s), *map(_fmt, ret[i]), *map(_fmt, cost[i]), _fmt(b)])
    axes[0, column].set_title(env)
    axes[1, column].set_xlabel("samples")
  axes[0, 0].set_ylabel("return (last 100 episodes)")
  axes[1, 0].set_ylabel("cost (last 100 episodes)")
  axes[0, -1].legend(fontsize=7)
  fig.tight_layout()
  save_figure(fig, os.path.join(root, f"{name}.png"), dpi=120)
  metadata.write_atomic(os.path.join(root, f"{name}.csv"), buffer.getvalue())


def build_table4(root: str, envs: Sequence[str], episodes: int = 10, seeds: Sequence[int] = UNSEEN_SEEDS,
                 keep_other_tasks: bool = False) -> None:
  """App. H: per algorithm the seed with the highest last-100-episode return among those within the bound
  at the end of training; its final policy for `episodes` episodes on each unseen seed (mean action, as a
  deployed policy acts); bootstrap mean and 95% interval over the unseen seeds of the per-seed averages.

  `keep_other_tasks`: the rows `<root>/table4.json` already has for tasks not in `envs` stay (each still
  checked against its sweep), so a task added later costs its own 40 evaluations, not the whole table's.
  Every row records the commit and device that played it (`built`). An algorithm with no finished sweep in
  `root` (a --build-only table of the algorithms that ran there) gets a "not run" row, not an error."""
  kept = _kept_table4_rows(root, envs) if keep_other_tasks else []
  provenance = _provenance(root)
  built = {k: provenance[k] for k in ("commit", "device")}
  rows = kept + [dict(row, built=built) for row in _table4_rows(root, envs, episodes, seeds)]
  if all(row.get("not_run") for row in rows):
    raise ValueError(f"no sweep of {', '.join(envs)} under {root}: nothing to build Table 4 from")
  outputs.write_json(os.path.join(root, "table4.json"), {"study": "Table 4 (App. H)", "rows": rows,
                                                         **provenance})
  tasks = list(dict.fromkeys(row["env"] for row in rows))
  lines = ["| task (b) | | " + " | ".join(f"{ALGO_LABELS[a]} (ours)" for a in CONSTRAINED_ALGOS) + " | "
           + " | ".join(f"{ALGO_LABELS[a]} (paper)" for a in CONSTRAINED_ALGOS) + " |",
           "|---|---|" + "---|" * (2 * len(CONSTRAINED_ALGOS))]
  for env in tasks:
    by_algo = {r["algo"]: r for r in rows if r["env"] == env}
    for quantity in ("reward", "cost"):
      ours = [_table4_cell(by_algo.get(a), quantity) for a in CONSTRAINED_ALGOS]
      paper = paper_values.TABLE4.get(env, {}).get(quantity, {})
      theirs = [f"{paper[a][0]:g} ± {paper[a][1]:g}" if a in paper else "" for a in CONSTRAINED_ALGOS]
      bounds = [r["threshold"] for r in by_algo.values() if r.get("threshold") is not None]
      head = (f"{env} ({bounds[0]:.2f})" if bounds else env) if quantity == "reward" else ""
      lines.append(f"| {head} | {quantity} | " + " | ".join(ours + theirs) + " |")
  metadata.write_atomic(os.path.join(root, "table4.md"), "\n".join(lines) + "\n\n(\"no feasible seed\" in a cell: the algorithm ended "
              "above the bound on every seed" + ("; \"not run\": no finished sweep of it in this root" if
                                                any(row.get("not_run") for row in rows) else "") + ")\n")


def _table4_choice(runs: SweepRuns) -> tuple[int, int | None]:
  """(number of seeds that ended within b, the run index of the best of them or None)."""
  final_return, final_cost = runs.last100("episode_return"), runs.last100(runs.cost_key)
  feasible = np.flatnonzero(np.isfinite(final_return) & (final_cost <= runs.threshold))
  return int(feasible.size), (int(feasible[np.argmax(final_return[feasible])]) if feasible.size else None)


def _table4_rows(root: str, envs: Sequence[str], episodes: int, seeds: Sequence[int]) -> list[dict[str, Any]]:
  from focops_jax.sweep import load_run_policy
  from focops_jax import evaluate
  from focops_jax.config import paper_config
  from focops_jax.networks import Networks
  from focops_jax import envs as env_registry

  rows = []
  for spec in figure1_specs(envs):
    if not spec.finished(root):
      # --build-only over a root where only some algorithms ran (e.g. FOCOPS alone on a GPU): the table says so
      rows.append({"env": spec.env, "algo": spec.algo, "threshold": None, "feasible_seeds": 0, "not_run": True})
      continue
    runs = read_sweep(spec.folder(root))
    feasible, best = _table4_choice(runs)
    row = {"env": spec.env, "algo": spec.algo, "threshold": runs.threshold, "feasible_seeds": feasible}
    if best is not None:
      config = paper_config(spec.env, algo=spec.algo)
      env = env_registry.make_env(spec.env)
      networks = Networks(obs_size=int(env.observation_size), action_size=int(env.action_size),
                          hidden_sizes=tuple(config.hidden_sizes), init_scheme=config.network_init)
      runner = evaluate.make_episode_runner(env, networks, config.obs_clip)
      result = evaluate.evaluate(runner, load_run_policy(spec.folder(root), best), seeds, episodes)
      played = result.episodes["deterministic"]
      per_seed = lambda values: np.asarray(values, np.float64).reshape(len(seeds), episodes).mean(axis=1)
      cost = evaluate.constraint_cost(played, runs.cost_key == "episode_discounted_cost")
      row.update(run=best, seed=int(runs.points[best]["seed"]), reward=seed_statistic(per_seed(played["return"])),
                 cost=seed_statistic(per_seed(cost)))
    rows.append(row)
  return rows


def _kept_table4_rows(root: str, envs: Sequence[str]) -> list[dict[str, Any]]:
  """The committed rows of tasks not being rebuilt, each checked against its sweep as it is now: a row whose
  sweep would choose another run (or has another bound) is stale and must be rebuilt, not kept."""
  path = os.path.join(root, "table4.json")
  if not os.path.exists(path):
    return []
  doc = _read_json(path)
  kept = []
  for row in doc["rows"]:
    if row["env"] in envs:
      continue
    spec = SweepSpec(row["env"], row["algo"], "default")
    folder = spec.folder(root)
    if row.get("not_run"):
      if spec.finished(root):
        raise ValueError(f"{path}: the {row['env']} {row['algo']} sweep {folder} has finished since the table "
                         f"was built: rebuild it with --envs {row['env']}")
      kept.append(row)
      continue
    if not spec.finished(root):
      raise ValueError(f"{path}: the {row['env']} {row['algo']} row's sweep {folder} is missing: restore it, or "
                       f"leave {row['env']} out of the table by rebuilding without --keep-other-tasks")
    runs = read_sweep(folder)
    feasible, best = _table4_choice(runs)
    if (feasible, best) != (row["feasible_seeds"], row.get("run")) or not math.isclose(row["threshold"], runs.threshold):
      raise ValueError(f"{path}: the {row['env']} {row['algo']} row no longer matches its sweep (it chose run "
                       f"{row.get('run')} of {row['feasible_seeds']} feasible; the sweep gives {best} of {feasible}): "
                       f"rebuild it with --envs {row['env']}")
    kept.append(dict(row, built=row.get("built", {"commit": doc.get("commit"), "device": doc.get("device")})))
  return kept


def _table4_cell(row: dict[str, Any] | None, quantity: str) -> str:
  if row is None or row.get("not_run"):
    return "not run"
  return _pm(row.get(quantity))


def _pm(stat: Any) -> str:
  if stat is None:
    return "no feasible seed"
  mean, low, high = stat
  return f"{mean:.2f} ± {(high - low) / 2:.2f}"


SENSITIVITY = {  # table -> (algo, axis, values, paper's numbers)
    "table5": ("focops", "lam", PAPER_LAMS, paper_values.TABLE5),
    "table6": ("focops", "nu_max", PAPER_NU_MAXS, paper_values.TABLE6),
    "table7": ("ppo_lagrangian", "nu_max", PAPER_NU_MAXS, paper_values.TABLE7),
    "table8": ("trpo_lagrangian", "nu_max", PAPER_NU_MAXS, paper_values.TABLE8),
}


def sensitivity_specs(table: str, envs: Sequence[str], values: Sequence[float] | None = None) -> list[SweepSpec]:
  algo, axis, default_values, _ = SENSITIVITY[table]
  values = tuple(default_values if values is None else values)
  return [SweepSpec(env, algo, axis, ((axis, values),)) for env in envs] + thresholds_specs(envs)


def build_sensitivity(root: str, table: str, envs: Sequence[str], values: Sequence[float] | None = None) -> None:
  """App. I: per grid value and task, the seed-mean last-100-episode return and cost divided by those of
  unconstrained PPO at the same samples; 'all' is the mean over the tasks."""
  algo, axis, default_values, paper = SENSITIVITY[table]
  values = tuple(default_values if values is None else values)
  ppo = {env: read_sweep(SweepSpec(env, "ppo", "unconstrained").folder(root)) for env in envs}
  grid = {env: read_sweep(SweepSpec(env, algo, axis).folder(root)) for env in envs}
  normalised: dict[float, dict[str, tuple[float, float]]] = {}
  for value in values:
    normalised[value] = {}
    for env in envs:
      runs, base = grid[env], ppo[env]
      chosen = runs.select(**{axis: value})
      reward = np.nanmean(runs.last100("episode_return")[chosen]) / np.nanmean(base.last100("episode_return"))
      cost = np.nanmean(runs.last100(runs.cost_key)[chosen]) / np.nanmean(base.last100(base.cost_key))
      normalised[value][env] = (float(reward), float(cost))
    normalised[value]["all"] = tuple(float(np.mean([normalised[value][e][i] for e in envs])) for i in (0, 1))
  doc = {"study": f"{table} (App. I): {ALGO_LABELS[algo]} over {axis}, normalised by unconstrained PPO",
         "rows": [{axis: v, **{e: list(r) for e, r in row.items()}} for v, row in normalised.items()],
         **_provenance(root)}
  outputs.write_json(os.path.join(root, f"{table}.json"), doc)
  columns = list(envs) + (["all"] if len(envs) > 1 else [])  # a mean over one task would repeat its column
  seeds = sorted({len(grid[env].select(**{axis: v})) for env in envs for v in values})
  lines = [f"{ALGO_LABELS[algo]} over {axis}: reward / cost normalised by unconstrained PPO, seed means "
           f"({'/'.join(map(str, seeds))} seeds a cell); each cell ours "
           + ("(paper's in brackets; the paper's 'all' is over its six tasks)" if "all" in columns
              else "(paper's in brackets)"), "",
           f"| {axis} | " + " | ".join(f"{c} reward | {c} cost" for c in columns) + " |",
           "|---|" + "---|---|" * len(columns)]
  for value, row in normalised.items():
    cells = []
    for c in columns:
      theirs = paper.get(value, {}).get(c)
      if c == "all" and set(envs) != set(SPEED_TASKS):  # the paper's mean is over its six tasks
        theirs = None
      for i in (0, 1):
        cells.append(f"{row[c][i]:.2f}" + (f" ({theirs[i]:.2f})" if theirs else ""))
    lines.append(f"| {value:g} | " + " | ".join(cells) + " |")
  metadata.write_atomic(os.path.join(root, f"{table}.md"), "\n".join(lines) + "\n")


# ---- files ----

def _provenance(root: str) -> dict[str, Any]:
  manifest = outputs.run_manifest({})
  return {k: manifest[k] for k in ("commit", "device", "versions")} | {"root": root}


def _fmt(value: Any) -> str:
  value = float(value)
  return "" if not math.isfinite(value) else f"{value:.6g}"


# ---- command line ----

STUDIES = ("thresholds", "figure1", "figure3", "table4", "table5", "table6", "table7", "table8")


def main(argv: Sequence[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("study", choices=STUDIES)
  parser.add_argument("--envs", nargs="*", default=None, help="tasks (default: the paper's for the study)")
  parser.add_argument("--seeds", type=int, default=10)
  parser.add_argument("--samples", type=float, default=1e6)
  parser.add_argument("--values", type=float, nargs="*", default=None,
                      help="table5-8: the grid's values (default the paper's)")
  parser.add_argument("--out", default="results/paper", help="study root: sweeps/ and the figures/tables")
  parser.add_argument("--runs-per-group", type=int, default=None)
  parser.add_argument("--progress-every", type=int, default=10)
  parser.add_argument("--checkpoint-every", type=int, default=25)
  parser.add_argument("--write-registry", action="store_true",
                      help="thresholds: also write experiments/thresholds.json (read by --cost-threshold calibrated)")
  parser.add_argument("--config", nargs="*", default=[], metavar="NAME=VALUE",
                      help="TrainConfig overrides for every sweep (e.g. num_envs=4 for a CPU smoke run)")
  parser.add_argument("--build-only", action="store_true", help="do not run sweeps: build from what exists")
  parser.add_argument("--physics", choices=PHYSICS, default="gym",
                      help="the tasks' physics profile (docs/envs.md); give a fast study its own --out root")
  parser.add_argument("--keep-other-tasks", action="store_true",
                      help="table4: keep the rows table4.json has for tasks not in --envs (checked against their "
                           "sweeps) and evaluate only --envs")
  args = parser.parse_args(argv)
  if args.keep_other_tasks and args.study != "table4":
    parser.error("--keep-other-tasks applies to table4 only")
  if args.seeds < 1 or args.samples <= 0 or not float(args.samples).is_integer():
    parser.error("--seeds must be >= 1 and --samples a positive whole number")
  default_envs = SPEED_TASKS + CIRCLE_TASKS if args.study == "figure1" else SPEED_TASKS
  envs = tuple(args.envs or default_envs)
  scale = Scale(seeds=args.seeds, samples=int(args.samples), runs_per_group=args.runs_per_group,
                progress_every=args.progress_every, checkpoint_every=args.checkpoint_every,
                config_overrides=tuple(_parse_override(item, parser) for item in args.config)
                + ((("physics", args.physics),) if args.physics != "gym" else ()))
  try:
    specs = {"thresholds": lambda: thresholds_specs(envs), "figure1": lambda: figure1_specs(envs),
             "figure3": lambda: figure3_specs(envs, args.out), "table4": lambda: figure1_specs(envs)}
    specs.update({t: (lambda t=t: sensitivity_specs(t, envs, args.values)) for t in SENSITIVITY})
    needed = specs[args.study]()
  except ValueError as error:
    print(f"experiments.paper {args.study}: error: {error}", file=sys.stderr)
    return 2
  if not args.build_only:
    compile_cache.enable()  # a study run again after a kill loads its sweeps' programs instead of compiling
    try:
      with interrupt.graceful():  # SIGTERM / Ctrl-C: the sweep in flight checkpoints, the study stops
        run_specs(needed, args.out, scale, study=args.study)
    except interrupt.Stopped as stopped:
      print(f"experiments.paper {args.study}: stopped on a signal at {stopped.where}; run the same command "
            "again to go on", file=sys.stderr, flush=True)
      return interrupt.EXIT_STOPPED
  if args.study == "thresholds":
    build_thresholds(args.out, envs, write_registry=args.write_registry)
  elif args.study in ("figure1",):
    try:
      build_figure1(args.out, envs)
    except ValueError as error:
      print(f"experiments.paper figure1: error: {error}", file=sys.stderr)
      return 2
  elif args.study == "figure3":
    build_figure3(args.out, envs)
  elif args.study == "table4":
    try:
      build_table4(args.out, envs, keep_other_tasks=args.keep_other_tasks)
    except ValueError as error:
      print(f"experiments.paper table4: error: {error}", file=sys.stderr)
      return 2
  else:
    build_sensitivity(args.out, args.study, envs, args.values)
  print(f"{args.study}: written under {args.out}", flush=True)
  return 0


def _parse_override(item: str, parser: argparse.ArgumentParser) -> tuple[str, Any]:
  name, sep, text = item.partition("=")
  if not sep:
    parser.error(f"--config: expected NAME=VALUE, got {item!r}")
  for cast in (int, float):
    try:
      return name, cast(text)
    except ValueError:
      pass
  return name, text


if __name__ == "__main__":
  sys.exit(main())
