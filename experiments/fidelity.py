"""The fidelity gate of the `fast` physics profile: do policies trained under `fast` keep the task in
Gymnasium's exact model? (docs/envs.md, "Fidelity gate")

    python -m experiments.fidelity --fast results/cpu-2core/sweeps/hopper-speed-focops-fast \\
        --gym results/cpu-2core/sweeps/hopper-speed-focops-default --out results/cpu-2core/fidelity/hopper-speed

Every run's final policy of both sweeps plays `--episodes` episodes from each of the `--seeds` (evaluation
seeds unseen in training), both modes (mean action and sampled), in MJX under the sweep's own physics and,
from the same initial states with the same action noise, in Gymnasium's CPU MuJoCo as Gymnasium ships the
model (RK4, the XML's solver and every collision: `gym_backend` physics "shipped"). Statistics pool the
episodes of all runs of a sweep (mean, normal 95% bootstrap interval; per-run means are listed beside them).

The gate, per mode (docs/envs.md):
  transfer  the fast policies' Gymnasium return and constraint cost are within `--tolerance` (5%) of their MJX
            `fast` values, or the 95% interval of the paired per-episode difference contains 0;
  task      the fast policies' Gymnasium return is at least the lower end of the gym-trained policies'
            Gymnasium return interval, and their Gymnasium constraint cost is at most b or at most the
            gym-trained policies' own interval top (equal or better constraint satisfaction).
Writes OUT.json (every number) and OUT.md (the table docs/envs.md quotes).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any, Sequence

import numpy as np

TOLERANCE = 0.05


def load_sweep(folder: str) -> tuple[Any, int, dict[str, Any]]:
  """(TrainConfig, number of runs, sweep.json) of a finished sweep folder."""
  from focops_jax import saved_policy

  path = os.path.join(folder, "sweep.json")
  if not os.path.exists(path):
    raise ValueError(f"{folder}: no sweep.json (not a finished sweep)")
  with open(path) as f:
    meta = json.load(f)
  return saved_policy.config_from_json(meta["config"], path), int(meta["num_runs"]), meta


def play_sweep(folder: str, seeds: Sequence[int], episodes: int, log=print) -> dict[str, Any]:
  """Every run's final policy in MJX (the sweep's physics) and in Gymnasium (as shipped), paired episodes."""
  from experiments.sweep import load_run_policy
  from focops_jax import evaluate, export, gym_backend
  from focops_jax.train import make_train

  config, num_runs, meta = load_sweep(folder)
  trainer = make_train(config)
  env, task = trainer.env, trainer.env.env
  runner = evaluate.make_episode_runner(env, trainer.networks, config.obs_clip)
  gym_env = gym_backend.make_gym_env(config.env, task, "shipped")
  runs = []
  try:
    for run in range(num_runs):
      t0 = time.perf_counter()
      arrays = load_run_policy(folder, run)
      mjx = evaluate.evaluate(runner, arrays, seeds, episodes)
      policy = export.numpy_policy_from_params(arrays, config.obs_clip)
      noise = evaluate.action_noise(seeds, episodes, runner.episode_length, policy.action_size)
      gym = {mode: gym_backend.run_gym_episodes(
          task, gym_env, policy, seeds, episodes, stochastic=(mode == "stochastic"),
          episode_length=runner.episode_length, cost_discount=runner.cost_discount, initial=mjx.initial,
          noise=noise) for mode in evaluate.MODES}
      runs.append({"mjx": mjx.episodes, "gymnasium": gym})
      log(f"  {os.path.basename(folder)} run {run}: {time.perf_counter() - t0:.1f} s (MJX compile "
          f"{mjx.compile_s:.1f} s)")
  finally:
    gym_env.close()
  return {"config": config, "threshold": float(trainer.hparams().cost_threshold),
          "discounted": bool(env.threshold_is_discounted), "runs": runs, "wall_s": meta.get("wall_s"),
          "device": meta.get("device")}


def _pooled(runs: list[dict[str, Any]], backend: str, mode: str) -> dict[str, np.ndarray]:
  return {name: np.concatenate([np.asarray(r[backend][mode][name]) for r in runs])
          for name in runs[0][backend][mode]}


def _close(a: float, b: float, difference: dict[str, float], tolerance: float) -> bool:
  within = abs(a - b) <= tolerance * max(abs(b), 1e-9)
  return bool(within or difference["ci_low"] <= 0.0 <= difference["ci_high"])


def gate(fast: dict[str, Any], gym: dict[str, Any], tolerance: float = TOLERANCE,
         num_bootstrap: int = 1000) -> dict[str, Any]:
  """The gate's numbers and verdicts per mode, from `play_sweep` of the fast and the gym-trained sweep."""
  from focops_jax import evaluate

  threshold, discounted = fast["threshold"], fast["discounted"]
  cost_key = "discounted_cost" if discounted else "cost"
  out: dict[str, Any] = {"threshold": threshold, "cost_key": cost_key, "tolerance": tolerance, "modes": {}}
  for mode in evaluate.MODES:
    summary = lambda played, backend: evaluate.summarize(_pooled(played["runs"], backend, mode), threshold,
                                                         discounted, num_bootstrap)
    per_run = lambda played, backend: [
        {"return": float(np.mean(r[backend][mode]["return"])),
         "constraint": float(np.mean(evaluate.constraint_cost(r[backend][mode], discounted)))}
        for r in played["runs"]]
    fast_mjx, fast_gym, gym_gym = summary(fast, "mjx"), summary(fast, "gymnasium"), summary(gym, "gymnasium")
    difference = evaluate.paired_difference(_pooled(fast["runs"], "gymnasium", mode),
                                            _pooled(fast["runs"], "mjx", mode), num_bootstrap)
    transfer = (_close(fast_gym["return"]["mean"], fast_mjx["return"]["mean"], difference["return"], tolerance)
                and _close(fast_gym["constraint"]["mean"], fast_mjx["constraint"]["mean"], difference[cost_key],
                           tolerance))
    task = bool(fast_gym["return"]["mean"] >= gym_gym["return"]["ci_low"]
                and fast_gym["constraint"]["mean"] <= max(threshold, gym_gym["constraint"]["ci_high"]))
    out["modes"][mode] = {
        "fast_policies_mjx_fast": fast_mjx, "fast_policies_gymnasium": fast_gym,
        "gym_policies_gymnasium": gym_gym, "gym_policies_mjx_gym": summary(gym, "mjx"),
        "gymnasium_minus_mjx_fast": difference,
        "per_run": {"fast_mjx": per_run(fast, "mjx"), "fast_gymnasium": per_run(fast, "gymnasium"),
                    "gym_gymnasium": per_run(gym, "gymnasium")},
        "transfer_pass": bool(transfer), "task_pass": task, "pass": bool(transfer and task)}
  out["pass"] = all(m["pass"] for m in out["modes"].values())
  return out


def _cell(stat: dict[str, float]) -> str:
  return f"{stat['mean']:.1f} [{stat['ci_low']:.1f}, {stat['ci_high']:.1f}]"


def markdown(env: str, result: dict[str, Any]) -> str:
  b = result["threshold"]
  lines = [f"{env}: b = {b:g} on the {result['cost_key'].replace('_', ' ')}; mean [95% interval] over the pooled "
           "episodes of every run",
           "",
           "| mode | policies | played in | return | constraint cost | pass |",
           "|---|---|---|---|---|---|"]
  for mode, m in result["modes"].items():
    rows = [("fast-trained", "MJX fast", m["fast_policies_mjx_fast"], ""),
            ("fast-trained", "Gymnasium", m["fast_policies_gymnasium"],
             f"transfer {'yes' if m['transfer_pass'] else 'NO'}"),
            ("gym-trained", "MJX gym", m["gym_policies_mjx_gym"], ""),
            ("gym-trained", "Gymnasium", m["gym_policies_gymnasium"], f"task {'yes' if m['task_pass'] else 'NO'}")]
    for who, where, stat, verdict in rows:
      lines.append(f"| {mode} | {who} | {where} | {_cell(stat['return'])} | {_cell(stat['constraint'])} | {verdict} |")
  lines += ["", f"Gate: {'PASS' if result['pass'] else 'FAIL'}", ""]
  return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--fast", required=True, help="a finished sweep trained under physics fast")
  parser.add_argument("--gym", required=True, help="the same sweep trained under physics gym")
  parser.add_argument("--out", required=True, help="output path without suffix (.json and .md are written)")
  parser.add_argument("--seeds", default="1000,1001,1002,1003,1004", help="evaluation seeds (unseen in training)")
  parser.add_argument("--episodes", type=int, default=2, help="episodes per evaluation seed and mode")
  parser.add_argument("--tolerance", type=float, default=TOLERANCE, help="relative tolerance of the transfer test")
  args = parser.parse_args(argv)
  from experiments import grid
  from focops_jax import outputs

  try:
    seeds = grid.parse_seeds("--seeds", args.seeds)
    if args.episodes < 1:
      raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    fast_config, _, _ = load_sweep(args.fast)
    gym_config, _, _ = load_sweep(args.gym)
    if fast_config.physics != "fast" or gym_config.physics != "gym":
      raise ValueError(f"--fast must be a physics=fast sweep and --gym a physics=gym one; got "
                       f"{fast_config.physics!r} and {gym_config.physics!r}")
    if (fast_config.env, fast_config.algo) != (gym_config.env, gym_config.algo):
      raise ValueError(f"the sweeps differ in task or algorithm: {fast_config.env}/{fast_config.algo} vs "
                       f"{gym_config.env}/{gym_config.algo}")
  except ValueError as error:
    print(f"experiments.fidelity: error: {error}", file=sys.stderr)
    return 2
  t0 = time.perf_counter()
  print(f"fidelity gate for {fast_config.env} ({fast_config.algo}): seeds {list(seeds)} x {args.episodes} episodes",
        flush=True)
  fast, gym = play_sweep(args.fast, seeds, args.episodes), play_sweep(args.gym, seeds, args.episodes)
  result = gate(fast, gym, args.tolerance)
  table = markdown(fast_config.env, result)
  doc = {"env": fast_config.env, "algo": fast_config.algo, "fast_sweep": args.fast, "gym_sweep": args.gym,
         "seeds": list(seeds), "episodes_per_seed": args.episodes, "gymnasium_physics": "shipped",
         "interval": "normal 95% bootstrap over the pooled episodes", **result,
         "training": {"fast": {"wall_s": fast["wall_s"], "device": fast["device"]},
                      "gym": {"wall_s": gym["wall_s"], "device": gym["device"]}},
         "wall_s": time.perf_counter() - t0, "device": outputs.device_name(), "commit": outputs.git_commit(),
         "versions": outputs.versions()}
  outputs.write_json(args.out + ".json", doc)
  outputs.write_atomic(args.out + ".md", table)
  print(table, flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
