"""A grid of runs as one compiled program: `jax.vmap` over the traced hyperparameters (and seeds).

    result = run_sweep(paper_config("ant-speed", total_samples=10**6), axes={"lam": (0.5, 1.5)}, seeds=range(10),
                       out_dir="runs/sweep")

The grid is vmapped over its runs axis and stepped through in chunks of iterations (one compiled program
for every chunk), so progress is printed and the tidy CSV rewritten between chunks. A grid that does not
fit the device's memory is split into equal groups of runs (padded), which reuse the same program.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import time
from typing import Any, Callable, Mapping, Sequence

import jax
import numpy as np

from experiments import grid
from focops_jax import outputs
from focops_jax.config import TRACED_FIELDS, TrainConfig
from focops_jax.train import make_train

# Traced fields a sweep may vary (everything in HParams); `seed` comes from the seeds list.
SWEEPABLE = tuple(name for name in TRACED_FIELDS if name != "seed")


@dataclasses.dataclass
class SweepResult:
  points: list[dict[str, Any]]            # one dict per run: the varied values and the seed
  hparams: list[dict[str, float]]         # every traced hyperparameter of each run
  metrics: dict[str, np.ndarray]          # name -> [runs, iterations]
  wall_s: float
  compile_s: float
  runs_per_group: int
  traces: int                             # times the per-chunk program was traced (1 = one compile)


def last_episodes_mean(values: np.ndarray, episodes: np.ndarray, count: int = 100) -> float:
  """Mean over (about) the last `count` finished episodes, from per-iteration means weighted by the
  number of episodes each iteration finished (the paper's "average of the last 100 episodes")."""
  values, episodes = np.asarray(values, np.float64), np.asarray(episodes, np.float64)
  total, weight = 0.0, 0.0
  for value, n in zip(values[::-1], episodes[::-1]):
    if n > 0 and math.isfinite(value):
      total += value * n
      weight += n
      if weight >= count:
        break
  return total / weight if weight > 0 else float("nan")


def fit_runs_per_group(compile_for: Callable[[int], Any], num_runs: int, memory_limit: int | None,
                       fraction: float = 0.8) -> tuple[int, Any]:
  """Largest runs-per-group (halving from the whole grid) whose compiled program fits `fraction` of the
  device memory by XLA's own memory analysis; returns it with its compiled program, so the program that
  was measured is the one that runs. No known limit (CPU): the whole grid, compiled once."""
  runs = num_runs
  while True:
    program = compile_for(runs)
    analysis = program.memory_analysis() if memory_limit is not None else None
    if analysis is None or runs == 1:
      return runs, program
    needed = (analysis.argument_size_in_bytes + analysis.output_size_in_bytes + analysis.temp_size_in_bytes
              - analysis.alias_size_in_bytes)
    if needed <= fraction * memory_limit:
      return runs, program
    runs = (runs + 1) // 2


def device_memory_limit() -> int | None:
  stats = jax.devices()[0].memory_stats() if jax.devices()[0].platform != "cpu" else None
  return int(stats["bytes_limit"]) if stats and "bytes_limit" in stats else None


def run_sweep(config: TrainConfig, axes: Mapping[str, Sequence[float]], seeds: Sequence[int], *,
              out_dir: str | None = None, progress_every: int = 10, runs_per_group: int | None = None,
              log: Callable[[str], None] = print) -> SweepResult:
  unknown = sorted(set(axes) - set(SWEEPABLE))
  if unknown:
    raise ValueError(f"cannot sweep {unknown}: sweepable hyperparameters are {', '.join(SWEEPABLE)}")
  points = grid.cartesian(axes, list(seeds))
  if config.eta is None and "delta" in axes and "eta" not in axes:
    points = [{**p, "eta": p["delta"]} for p in points]  # eta=None means the gate is 1[KL <= delta]
  trainer = make_train(config)
  base = trainer.hparams()
  num_iterations = config.num_iterations
  chunk = max(d for d in range(1, min(progress_every, num_iterations) + 1) if num_iterations % d == 0)
  traces = {"count": 0}

  def run_chunk(state, hp):
    traces["count"] += 1  # Python side effect: runs once per trace, i.e. once per compile
    return jax.vmap(lambda s, h: trainer.run(s, h, num_iterations=chunk))(state, hp)

  init_runs = jax.jit(jax.vmap(lambda hp: trainer.init(None, hp)))
  run_runs = jax.jit(run_chunk, donate_argnums=0)

  def compile_for(runs: int):
    hp = grid.stack_hparams(base, points[:1] * runs)
    state = jax.eval_shape(init_runs, hp)
    return run_runs.lower(state, hp).compile()

  t0 = time.perf_counter()
  if runs_per_group is None:
    runs_per_group, program = fit_runs_per_group(compile_for, len(points), device_memory_limit())
  else:
    runs_per_group = max(1, min(runs_per_group, len(points)))
    program = compile_for(runs_per_group)
  compile_s = time.perf_counter() - t0
  padded, num_real = grid.pad_to_multiple(points, runs_per_group)
  groups = grid.chunks(padded, runs_per_group)
  log(f"sweep {config.algo} on {config.env}: {num_real} runs ({len(groups)} group(s) of {runs_per_group}) x "
      f"{num_iterations} iterations x {config.batch_size} samples; device {outputs.device_name()}")

  all_metrics: list[dict[str, np.ndarray]] = []
  for g, group in enumerate(groups):
    hp = grid.stack_hparams(base, group)
    state = init_runs(hp)
    group_chunks = []
    for start in range(0, num_iterations, chunk):
      state, metrics = program(state, hp)
      metrics = jax.device_get(metrics)
      group_chunks.append(metrics)
      cost_key = "episode_discounted_cost" if trainer.env.threshold_is_discounted else "episode_cost"
      episodes = np.asarray(metrics["episodes_finished"])
      ret = [last_episodes_mean(r, e, count=1) for r, e in zip(metrics["episode_return"], episodes)]
      cost = [last_episodes_mean(c, e, count=1) for c, e in zip(metrics[cost_key], episodes)]
      log(f"group {g + 1}/{len(groups)} iter {start + chunk}/{num_iterations}: return {_spread(ret)}, "
          f"cost {_spread(cost)}, nu mean {np.mean(metrics['nu'][:, -1]):.3f}, {time.perf_counter() - t0:.0f} s")
      if out_dir is not None:
        partial = _concat_groups(all_metrics + [_concat_iterations(group_chunks)], num_real)
        write_tidy_csv(os.path.join(out_dir, "results.csv"), config, points[:partial["samples"].shape[0]],
                       _hparam_rows(base, points[:partial["samples"].shape[0]]), partial)
    all_metrics.append(_concat_iterations(group_chunks))
  metrics = _concat_groups(all_metrics, num_real)
  wall = time.perf_counter() - t0
  result = SweepResult(points=points, hparams=_hparam_rows(base, points), metrics=metrics, wall_s=wall,
                       compile_s=compile_s, runs_per_group=runs_per_group, traces=traces["count"])
  if out_dir is not None:
    write_tidy_csv(os.path.join(out_dir, "results.csv"), config, points, result.hparams, metrics)
    write_summary(os.path.join(out_dir, "summary.csv"), config, result, trainer.env.threshold_is_discounted)
    plot_sweep(os.path.join(out_dir, "curves.png"), config, result, float(base.cost_threshold),
               trainer.env.threshold_is_discounted)
    outputs.write_json(os.path.join(out_dir, "sweep.json"), outputs.run_manifest(config, {
        "axes": {k: list(v) for k, v in axes.items()}, "seeds": list(seeds), "num_runs": num_real,
        "runs_per_group": runs_per_group, "wall_s": wall, "compile_s": compile_s,
        "total_samples_all_runs": int(num_real * num_iterations * config.batch_size)}))
  return result


def plot_sweep(path: str, config: TrainConfig, result: SweepResult, threshold: float,
               threshold_is_discounted: bool) -> None:
  """Learning curves: one line per grid point (mean over its seeds, band = min..max), threshold drawn."""
  from focops_jax.plotting import plot_sweep_curves

  cost_key = "episode_discounted_cost" if threshold_is_discounted else "episode_cost"
  groups: dict[str, list[int]] = {}
  for run, point in enumerate(result.points):
    label = ", ".join(f"{k}={v:g}" for k, v in point.items() if k not in ("seed", "eta")) or config.algo
    groups.setdefault(label, []).append(run)
  m = result.metrics
  series = {f"{label} ({len(runs)} seeds)": (m["episode_return"][runs], m[cost_key][runs])
            for label, runs in groups.items()}
  plot_sweep_curves(m["samples"][0], series, path, threshold=threshold,
                    cost_label=cost_key.replace("_", " "), title=f"{config.algo} on {config.env}")


def _concat_iterations(chunks: list[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
  return {k: np.concatenate([np.asarray(c[k]) for c in chunks], axis=1) for k in chunks[0]}


def _concat_groups(groups: list[Mapping[str, np.ndarray]], num_real: int) -> dict[str, np.ndarray]:
  merged = {k: np.concatenate([g[k] for g in groups], axis=0) for k in groups[0]}
  return {k: v[:num_real] for k, v in merged.items()}


def _hparam_rows(base: Any, points: Sequence[Mapping[str, Any]]) -> list[dict[str, float]]:
  rows = []
  for point in points:
    row = {name: float(np.asarray(getattr(base, name))) for name in TRACED_FIELDS}
    row.update({k: float(v) for k, v in point.items()})
    row["seed"] = int(point["seed"])
    rows.append(row)
  return rows


def write_tidy_csv(path: str, config: TrainConfig, points, hparams, metrics: Mapping[str, np.ndarray]) -> None:
  """One row per run x iteration; every traced hyperparameter in its own column."""
  metric_names = ["samples"] + sorted(k for k in metrics if k != "samples")
  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["run", "env", "algo"] + list(TRACED_FIELDS) + ["iteration"] + metric_names)
  num_runs, num_iterations = metrics["samples"].shape
  for run in range(num_runs):
    head = [run, config.env, config.algo] + [_fmt(hparams[run][name]) for name in TRACED_FIELDS]
    for it in range(num_iterations):
      writer.writerow(head + [it + 1] + [_fmt(metrics[name][run, it]) for name in metric_names])
  outputs.write_atomic(path, buffer.getvalue())


def write_summary(path: str, config: TrainConfig, result: SweepResult, threshold_is_discounted: bool) -> None:
  cost_key = "episode_discounted_cost" if threshold_is_discounted else "episode_cost"
  buffer = io.StringIO()
  writer = csv.writer(buffer)
  writer.writerow(["run", "env", "algo"] + list(TRACED_FIELDS) +
                  ["last100_return", "last100_cost", "final_nu", "samples"])
  m = result.metrics
  for run in range(m["samples"].shape[0]):
    episodes = m["episodes_finished"][run]
    writer.writerow([run, config.env, config.algo] + [_fmt(result.hparams[run][n]) for n in TRACED_FIELDS] + [
        _fmt(last_episodes_mean(m["episode_return"][run], episodes)),
        _fmt(last_episodes_mean(m[cost_key][run], episodes)),
        _fmt(m["nu"][run, -1]), int(m["samples"][run, -1])])
  outputs.write_atomic(path, buffer.getvalue())


def _spread(values: Sequence[float]) -> str:
  """'mean [min, max]' over runs, ignoring runs without a finished episode."""
  finite = [v for v in values if math.isfinite(v)]
  if not finite:
    return "n/a (no episode ended)"
  return f"{np.mean(finite):.2f} [{min(finite):.2f}, {max(finite):.2f}]"


def _fmt(value: Any) -> str:
  value = float(value)
  return repr(int(value)) if value.is_integer() and abs(value) < 2**53 else f"{value:.8g}"
