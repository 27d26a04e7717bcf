"""The supplement's tables from finished sweeps, each JSON and Markdown under the study root with the
paper's numbers (experiments/paper_values.py) beside ours: the App. E thresholds, Table 4 (App. H: the best
constraint-satisfying seed on unseen seeds) and Tables 5-8 (App. I: lambda / nu_max sensitivity)."""

from __future__ import annotations

import math
import os
from typing import Any, Sequence

import numpy as np

from experiments import paper_values
from experiments.studies import (ALGO_LABELS, CONSTRAINED_ALGOS, SENSITIVITY, SPEED_TASKS, UNSEEN_SEEDS, SweepSpec,
                                 figure1_specs, thresholds_specs)
from experiments.sweep_results import SweepRuns, ratio_draws, read_json, read_sweep, seed_statistic
from focops_jax import metadata, names, outputs
from focops_jax.stats import normal_interval
from focops_jax.thresholds import THRESHOLD_FRACTIONS, THRESHOLDS_FILE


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


def build_table4(root: str, envs: Sequence[str], episodes: int = 10, seeds: Sequence[int] = UNSEEN_SEEDS,
                 keep_other_tasks: bool = False, gymnasium: bool = False) -> None:
  """App. H: per algorithm the seed with the highest last-100-episode return among those within the bound
  at the end of training; its final policy for `episodes` episodes on each unseen seed (mean action, as a
  deployed policy acts); bootstrap mean and 95% interval over the unseen seeds of the per-seed averages.

  `keep_other_tasks`: the rows `<root>/table4.json` already has for tasks not in `envs` stay (each still
  checked against its sweep), so a task added later costs its own 40 evaluations, not the whole table's.
  Every row records the commit and device that played it (`built`). An algorithm with no finished sweep in
  `root` (a --build-only table of the algorithms that ran there) gets a "not run" row, not an error.

  Each chosen policy plays in MJX under its sweep's own config (physics profile included). `gymnasium`: it also
  plays the same episodes (same starts, mean action) in Gymnasium's CPU MuJoCo with the model as shipped, the
  sim-to-sim check of docs/evaluation.md; the rows get a `gymnasium` entry and table4.md a second table."""
  kept = _kept_table4_rows(root, envs) if keep_other_tasks else []
  provenance = _provenance(root)
  built = {k: provenance[k] for k in ("commit", "device")}
  rows = kept + [dict(row, built=built) for row in _table4_rows(root, envs, episodes, seeds, gymnasium)]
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
  text = "\n".join(lines) + "\n\n(\"no feasible seed\" in a cell: the algorithm ended above the bound on every seed" + (
      "; \"not run\": no finished sweep of it in this root" if any(row.get("not_run") for row in rows) else "") + ")\n"
  if any("gymnasium" in row for row in rows):
    text += "\n" + _table4_gymnasium_markdown(rows, seeds, episodes)
  metadata.write_atomic(os.path.join(root, "table4.md"), text)


def _table4_choice(runs: SweepRuns) -> tuple[int, int | None]:
  """(number of seeds that ended within b, the run index of the best of them or None)."""
  final_return, final_cost = runs.last100(names.RETURN_ITER_MEAN), runs.last100(runs.cost_key)
  feasible = np.flatnonzero(np.isfinite(final_return) & (final_cost <= runs.threshold))
  return int(feasible.size), (int(feasible[np.argmax(final_return[feasible])]) if feasible.size else None)


def _table4_rows(root: str, envs: Sequence[str], episodes: int, seeds: Sequence[int],
                 gymnasium: bool = False) -> list[dict[str, Any]]:
  from experiments.fidelity import load_sweep
  from focops_jax.saved_policy import load_run_policy
  from focops_jax import evaluate
  from focops_jax.train import make_train

  rows = []
  for spec in figure1_specs(envs):
    if not spec.finished(root):
      # --build-only over a root where only some algorithms ran (e.g. FOCOPS alone on a GPU): the table says so
      rows.append({"env": spec.env, "algo": spec.algo, "threshold": None, "feasible_seeds": 0, "not_run": True})
      continue
    folder = spec.folder(root)
    runs = read_sweep(folder)
    feasible, best = _table4_choice(runs)
    row = {"env": spec.env, "algo": spec.algo, "threshold": runs.threshold, "feasible_seeds": feasible}
    if best is not None:
      # The sweep's own config: the physics profile, network and observation clip its policies trained with.
      config = load_sweep(folder)[0]
      trainer = make_train(config)
      runner = evaluate.make_episode_runner(trainer.env, trainer.networks, config.obs_clip)
      arrays = load_run_policy(folder, best)
      result = evaluate.evaluate(runner, arrays, seeds, episodes)
      played = result.episodes["deterministic"]
      discounted = runs.cost_key == names.COST_DISCOUNTED_ITER_MEAN
      row.update(run=best, seed=int(runs.points[best]["seed"]), physics=config.physics,
                 reward=seed_statistic(_per_seed(played["return"], seeds, episodes)),
                 cost=seed_statistic(_per_seed(evaluate.constraint_cost(played, discounted), seeds, episodes)))
      if gymnasium:
        row["gymnasium"] = _table4_gymnasium(config, trainer.env.env, runner, arrays, result, seeds, episodes,
                                             discounted)
    rows.append(row)
  return rows


def _per_seed(values: Any, seeds: Sequence[int], episodes: int) -> np.ndarray:
  """Seed-major episodes -> each unseen seed's average, the unit of Table 4's interval."""
  return np.asarray(values, np.float64).reshape(len(seeds), episodes).mean(axis=1)


def _table4_gymnasium(config: Any, task: Any, runner: Any, arrays: dict[str, Any], result: Any,
                      seeds: Sequence[int], episodes: int, discounted: bool) -> dict[str, Any]:
  """The chosen policy's Table 4 episodes again in Gymnasium's CPU MuJoCo (model as shipped), each from its MJX
  episode's start state, mean action: per-seed statistics as Table 4's, and the paired differences."""
  from focops_jax import evaluate, export, gym_backend

  gym_env = gym_backend.make_gym_env(config.env, task, "shipped")
  try:
    policy = export.numpy_policy_from_params(arrays, config.obs_clip)
    played = gym_backend.run_gym_episodes(task, gym_env, policy, seeds, episodes, stochastic=False,
                                          episode_length=runner.episode_length, cost_discount=runner.cost_discount,
                                          initial=result.initial)
  finally:
    gym_env.close()
  difference = evaluate.paired_difference(played, result.episodes["deterministic"])
  cost_name = "discounted_cost" if discounted else "cost"
  return {"physics": "shipped",
          "reward": seed_statistic(_per_seed(played["return"], seeds, episodes)),
          "cost": seed_statistic(_per_seed(evaluate.constraint_cost(played, discounted), seeds, episodes)),
          "minus_mjx": {"reward": difference["return"], "cost": difference[cost_name]}}


def _table4_gymnasium_markdown(rows: Sequence[dict[str, Any]], seeds: Sequence[int], episodes: int) -> str:
  """Sim-to-sim: each chosen policy in MJX (Table 4's cells) and in Gymnasium, with the paired differences."""
  def difference(row: dict[str, Any], quantity: str) -> str:
    d = row["gymnasium"]["minus_mjx"][quantity]
    return f"{d['mean']:+.2f} [{d['ci_low']:+.2f}, {d['ci_high']:+.2f}]"

  lines = [f"Sim-to-sim: the chosen policies' {len(seeds)} × {episodes} episodes again in Gymnasium's CPU MuJoCo "
           "(the model as it ships), each from its MJX episode's start, mean action; gym − MJX: mean paired "
           "difference per episode [95% bootstrap interval].", "",
           "| task | algorithm | physics (MJX) | return MJX | return Gymnasium | gym − MJX | cost MJX | "
           "cost Gymnasium | gym − MJX | within b in Gymnasium |", "|---|---|---|---|---|---|---|---|---|---|"]
  for row in rows:
    if "gymnasium" not in row:
      continue
    gym = row["gymnasium"]
    within = "yes" if gym["cost"][0] <= row["threshold"] else "no"
    lines.append(f"| {row['env']} | {ALGO_LABELS[row['algo']]} | {row.get('physics', 'gym')} | {_pm(row['reward'])} | "
                 f"{_pm(gym['reward'])} | {difference(row, 'reward')} | {_pm(row['cost'])} | {_pm(gym['cost'])} | "
                 f"{difference(row, 'cost')} | {within} |")
  return "\n".join(lines) + "\n"


def _kept_table4_rows(root: str, envs: Sequence[str]) -> list[dict[str, Any]]:
  """The committed rows of tasks not being rebuilt, each checked against its sweep as it is now: a row whose
  sweep would choose another run (or has another bound) is stale and must be rebuilt, not kept."""
  path = os.path.join(root, "table4.json")
  if not os.path.exists(path):
    return []
  doc = read_json(path)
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



def tabled_tasks(root: str, table: str) -> list[str]:
  """The tasks `<root>/<table>.json` (one of Tables 5-8) has columns for, in its order; none without one."""
  path = os.path.join(root, f"{table}.json")
  if not os.path.exists(path):
    return []
  rows = read_json(path)["rows"]
  axis = SENSITIVITY[table][1]
  return [key for key in (rows[0] if rows else {}) if key not in (axis, "all", "intervals")]


def with_tabled_tasks(root: str, table: str, envs: Sequence[str]) -> list[str]:
  """The tasks the table already has, then those of `envs` it lacks: a table rebuilt for one task
  (--keep-other-tasks) keeps the other columns, recomputed from their sweeps (and "all" over every column)."""
  tabled = tabled_tasks(root, table)
  return tabled + [env for env in envs if env not in tabled]


def build_sensitivity(root: str, table: str, envs: Sequence[str], values: Sequence[float] | None = None) -> None:
  """App. I: per grid value and task, the seed-mean last-100-episode return and cost divided by those of
  unconstrained PPO at the same samples, with a bootstrap 95% interval (the grid's and PPO's seeds resampled
  each on their own); 'all' is the mean over the tasks, its interval from the same draws."""
  algo, axis, default_values, paper = SENSITIVITY[table]
  values = tuple(default_values if values is None else values)
  ppo = {env: read_sweep(SweepSpec(env, "ppo", "unconstrained").folder(root)) for env in envs}
  grid = {env: read_sweep(SweepSpec(env, algo, axis).folder(root)) for env in envs}
  normalised: dict[float, dict[str, tuple[float, float]]] = {}
  intervals: dict[float, dict[str, tuple[tuple[float, float], tuple[float, float]]]] = {}
  ret = names.RETURN_ITER_MEAN
  for value in values:
    normalised[value], intervals[value], draws = {}, {}, {}
    for env in envs:
      runs, base = grid[env], ppo[env]
      chosen = runs.select(**{axis: value})
      cells = [ratio_draws(runs.last100(key)[chosen], base.last100(base_key), seed=i)
               for i, (key, base_key) in enumerate(((ret, ret), (runs.cost_key, base.cost_key)))]
      normalised[value][env] = tuple(point for point, _ in cells)
      intervals[value][env] = tuple(normal_interval(point, d) for point, d in cells)
      draws[env] = [d for _, d in cells]
    means = tuple(float(np.mean([normalised[value][e][i] for e in envs])) for i in (0, 1))
    normalised[value]["all"] = means
    intervals[value]["all"] = tuple(normal_interval(means[i], np.mean([draws[e][i] for e in envs], axis=0))
                                    for i in (0, 1))
  doc = {"study": f"{table} (App. I): {ALGO_LABELS[algo]} over {axis}, normalised by unconstrained PPO",
         "rows": [{axis: v, **{e: list(r) for e, r in row.items()},
                   "intervals": {e: [list(i) for i in cell] for e, cell in intervals[v].items()}}
                  for v, row in normalised.items()],
         **_provenance(root)}
  outputs.write_json(os.path.join(root, f"{table}.json"), doc)
  columns = list(envs) + (["all"] if len(envs) > 1 else [])  # a mean over one task would repeat its column
  seeds = sorted({len(grid[env].select(**{axis: v})) for env in envs for v in values})
  lines = [f"{ALGO_LABELS[algo]} over {axis}: reward / cost normalised by unconstrained PPO, seed means "
           f"({'/'.join(map(str, seeds))} seeds a cell) [bootstrap 95% interval]; each cell ours "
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
        low, high = intervals[value][c][i]
        cells.append(f"{row[c][i]:.2f} [{low:.2f}, {high:.2f}]" + (f" ({theirs[i]:.2f})" if theirs else ""))
    lines.append(f"| {value:g} | " + " | ".join(cells) + " |")
  metadata.write_atomic(os.path.join(root, f"{table}.md"), "\n".join(lines) + "\n")


# ---- files ----

def _provenance(root: str) -> dict[str, Any]:
  manifest = outputs.run_manifest({})
  return {k: manifest[k] for k in ("commit", "device", "versions")} | {"root": root}

