"""The fidelity gate of the `fast` physics profile: do policies trained under `fast` keep the task in
Gymnasium's exact model? (docs/envs.md, "Fidelity gate")

    python -m experiments.fidelity --fast results/cpu-2core/sweeps/hopper-speed-focops-fast \\
        --gym results/cpu-2core/sweeps/hopper-speed-focops-default --out results/cpu-2core/fidelity/hopper-speed

Every run's final policy of both sweeps plays `--episodes` episodes from each of the `--seeds` (evaluation
seeds unseen in training), both modes (mean action and sampled), in MJX under the sweep's own physics and,
from the same initial states with the same action noise, in Gymnasium's CPU MuJoCo as Gymnasium ships the
model (RK4, the XML's solver and every collision: `gym_backend` physics "shipped").

The gate, per mode (docs/envs.md):
  transfer  (the same policies in two models; episodes paired by start and noise) the fast policies'
            Gymnasium return and constraint cost are within `--tolerance` (5%) of their MJX `fast` values, or
            the 95% interval of the paired per-episode difference contains 0;
  task      (two sets of trained runs; the run is the unit, as training seeds differ far more than episodes)
            the mean over runs of the fast-trained policies' Gymnasium return is at least the lower end of
            the gym-trained runs' interval, and their mean constraint cost is at most b or at most the
            gym-trained runs' interval top (equal or better constraint satisfaction).
Intervals: normal 95% bootstrap, over the pooled episodes (transfer, and the table's episode statistics) or
over the per-run means (task).
Without `--gym` only the transfer test runs (the verdict "transfer only"): for a task whose gym-trained side is not
trained yet (the circle tasks at a budget that learns them), what the fast-trained policies do in Gymnasium.
`--fast A B` / `--gym A B` pool the runs of several sweeps of one setting (e.g. seeds 3-5 run after seeds
0-2; the sweeps must differ in seeds only). `--fast-point lam=1.5` plays only the --fast sweeps' runs at that
grid point (e.g. the λ = 1.5 seeds of Table 5's grid), to gate a bigger study's policies against a --gym sweep
of that one setting.
Writes OUT.json (every number, with every episode) and OUT.md (the table docs/envs.md quotes);
`--rejudge OUT.json` recomputes the gate and the table from the episodes OUT.json holds, without playing.

`--variants SWEEP... --out FILE.json` is the diagnosis behind the profile's choices: a sweep's final policies
played (mean action) in Gymnasium's CPU MuJoCo as shipped and with `fast`'s edits applied one set at a time
(e.g. "euler,nodamp,newton1_4,contacts"), so what an edit does to the task shows without training on it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from typing import Any, Sequence

import numpy as np

from focops_jax import xla_flags
from focops_jax.config import cost_statistic
from focops_jax.stats import format_interval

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


def select_runs(folder: str, point: dict[str, float]) -> list[int]:
  """The runs of a finished sweep at grid point `point` (e.g. {"lam": 1.5}: that λ, every seed)."""
  from experiments.sweep_results import read_sweep

  sweep = read_sweep(folder)
  missing = sorted(set(point) - set(sweep.points[0]))
  if missing:
    raise ValueError(f"{folder}: its runs have no {', '.join(missing)} (their grid: {', '.join(sweep.points[0])})")
  runs = [int(i) for i in sweep.select(**point)]
  if not runs:
    values = {k: sorted({p[k] for p in sweep.points}) for k in point}
    raise ValueError(f"{folder}: no run at {point}; its values: {values}")
  return runs


def parse_point(text: str) -> dict[str, float]:
  """'lam=1.5,nu_max=2' -> {"lam": 1.5, "nu_max": 2.0}."""
  point = {}
  for item in filter(None, text.split(",")):
    name, sep, value = item.partition("=")
    try:
      if not sep or not name.strip():
        raise ValueError
      point[name.strip()] = float(value)
    except ValueError:
      raise ValueError(f"--fast-point: NAME=VALUE[,NAME=VALUE], e.g. lam=1.5, not {text!r}") from None
  return point


def play_sweep(folder: str, seeds: Sequence[int], episodes: int, log=print,
               runs: Sequence[int] | None = None) -> dict[str, Any]:
  """Every run's (or `runs`') final policy in MJX (the sweep's physics) and in Gymnasium (as shipped), paired
  episodes."""
  from focops_jax.sweep import load_run_policy
  from focops_jax import evaluate, export, gym_backend
  from focops_jax.train import make_train

  config, num_runs, meta = load_sweep(folder)
  trainer = make_train(config)
  env, task = trainer.env, trainer.env.env
  runner = evaluate.make_episode_runner(env, trainer.networks, config.obs_clip)
  gym_env = gym_backend.make_gym_env(config.env, task, "shipped")
  indices = list(range(num_runs)) if runs is None else list(runs)
  played = []
  try:
    for run in indices:
      t0 = time.perf_counter()
      arrays = load_run_policy(folder, run)
      mjx = evaluate.evaluate(runner, arrays, seeds, episodes)
      policy = export.numpy_policy_from_params(arrays, config.obs_clip)
      gym = gym_backend.play_paired(task, gym_env, policy, runner, mjx, seeds, episodes)
      played.append({"mjx": mjx.episodes, "gymnasium": gym})
      log(f"  {os.path.basename(folder)} run {run}: {time.perf_counter() - t0:.1f} s (MJX compile "
          f"{mjx.compile_s:.1f} s)")
  finally:
    gym_env.close()
  return {"config": config, "threshold": float(trainer.hparams().cost_threshold),
          "discounted": bool(env.threshold_is_discounted), "runs": played, "wall_s": meta.get("wall_s"),
          "device": meta.get("device"), "run_indices": indices}


def side_config(folders: Sequence[str], flag: str) -> Any:
  """The TrainConfig the sweeps of one side share; sweeps that differ in anything but the seed are refused
  (their runs would not be seeds of one setting)."""
  configs = [load_sweep(folder)[0] for folder in folders]
  for folder, config in zip(folders[1:], configs[1:]):
    if dataclasses.replace(config, seed=0) != dataclasses.replace(configs[0], seed=0):
      differ = [f.name for f in dataclasses.fields(config)
                if f.name != "seed" and getattr(config, f.name) != getattr(configs[0], f.name)]
      raise ValueError(f"{flag}: {folder} differs from {folders[0]} in {', '.join(differ)}; the sweeps of one "
                       "side must differ in seeds only")
  return configs[0]


def play_side(folders: Sequence[str], seeds: Sequence[int], episodes: int, log=print,
              runs: Sequence[Sequence[int]] | None = None) -> dict[str, Any]:
  """`play_sweep` of each folder (with its `runs`, if given), the runs pooled as one set."""
  played = [play_sweep(folder, seeds, episodes, log, folder_runs)
            for folder, folder_runs in zip(folders, runs or [None] * len(folders))]
  if len(played) == 1:
    return played[0]
  walls = [p["wall_s"] for p in played]
  return {**played[0], "runs": [run for p in played for run in p["runs"]],
          "wall_s": None if None in walls else float(sum(walls)),
          "device": ", ".join(dict.fromkeys(str(p["device"]) for p in played)),
          "run_indices": [[folder, p["run_indices"]] for folder, p in zip(folders, played)]}


def _pooled(runs: list[dict[str, Any]], backend: str, mode: str) -> dict[str, np.ndarray]:
  return {name: np.concatenate([np.asarray(r[backend][mode][name]) for r in runs])
          for name in runs[0][backend][mode]}


def _over_runs(per_run: list[dict[str, float]]) -> dict[str, dict[str, float]]:
  """Mean and 95% bootstrap interval over the runs' mean return and mean constraint cost."""
  from focops_jax.stats import bootstrap_mean_ci

  out = {}
  for key in ("return", "constraint"):
    mean, low, high = bootstrap_mean_ci([r[key] for r in per_run])
    out[key] = {"mean": mean, "ci_low": low, "ci_high": high}
  return out


def _close(a: float, b: float, difference: dict[str, float], tolerance: float) -> bool:
  within = abs(a - b) <= tolerance * max(abs(b), 1e-9)
  return bool(within or difference["ci_low"] <= 0.0 <= difference["ci_high"])


def gate(fast: dict[str, Any], gym: dict[str, Any] | None, tolerance: float = TOLERANCE,
         num_bootstrap: int = 1000) -> dict[str, Any]:
  """The gate's numbers and verdicts per mode, from `play_sweep` of the fast and the gym-trained sweep; with
  `gym` None the transfer test alone (`pass` and each mode's `task_pass` None: not judged)."""
  from focops_jax import evaluate

  threshold, discounted = fast["threshold"], fast["discounted"]
  cost_key = cost_statistic(discounted)
  out: dict[str, Any] = {"threshold": threshold, "cost_key": cost_key, "tolerance": tolerance, "modes": {}}
  for mode in evaluate.MODES:
    summary = lambda played, backend: evaluate.summarize(_pooled(played["runs"], backend, mode), threshold,
                                                         discounted, num_bootstrap)
    per_run = lambda played, backend: [
        {"return": float(np.mean(r[backend][mode]["return"])),
         "constraint": float(np.mean(evaluate.constraint_cost(r[backend][mode], discounted)))}
        for r in played["runs"]]
    fast_mjx, fast_gym = summary(fast, "mjx"), summary(fast, "gymnasium")
    difference = evaluate.paired_difference(_pooled(fast["runs"], "gymnasium", mode),
                                            _pooled(fast["runs"], "mjx", mode), num_bootstrap)
    transfer = (_close(fast_gym["return"]["mean"], fast_mjx["return"]["mean"], difference["return"], tolerance)
                and _close(fast_gym["constraint"]["mean"], fast_mjx["constraint"]["mean"], difference[cost_key],
                           tolerance))
    fast_per_run = per_run(fast, "gymnasium")
    fast_runs = _over_runs(fast_per_run)
    result = {"fast_policies_mjx_fast": fast_mjx, "fast_policies_gymnasium": fast_gym,
              "gymnasium_minus_mjx_fast": difference,
              "per_run": {"fast_mjx": per_run(fast, "mjx"), "fast_gymnasium": fast_per_run},
              "over_runs": {"fast_gymnasium": fast_runs}, "transfer_pass": bool(transfer)}
    if gym is None:
      out["modes"][mode] = {**result, "task_pass": None, "pass": None}
      continue
    gym_per_run = per_run(gym, "gymnasium")
    gym_runs = _over_runs(gym_per_run)
    task = bool(fast_runs["return"]["mean"] >= gym_runs["return"]["ci_low"]
                and fast_runs["constraint"]["mean"] <= max(threshold, gym_runs["constraint"]["ci_high"]))
    result["per_run"]["gym_gymnasium"] = gym_per_run
    result["over_runs"]["gym_gymnasium"] = gym_runs
    out["modes"][mode] = {**result, "gym_policies_gymnasium": summary(gym, "gymnasium"),
                          "gym_policies_mjx_gym": summary(gym, "mjx"), "task_pass": task,
                          "pass": bool(transfer and task)}
  out["pass"] = None if gym is None else all(m["pass"] for m in out["modes"].values())
  return out


def _cell(stat: dict[str, float]) -> str:
  return format_interval(stat, ".1f", missing=None)


def markdown(env: str, result: dict[str, Any]) -> str:
  b = result["threshold"]
  judged = result["pass"] is not None
  lines = [f"{env}: b = {b:g} on the {result['cost_key'].replace('_', ' ')}; mean [95% interval] over the pooled "
           "episodes of every run, or over the runs' means (rows \"over runs\": each run's return / cost listed); "
           "transfer compares the first two rows of a mode" + (", task the two \"over runs\" rows" if judged else
                                                               "; no gym-trained side, so no task test"),
           "",
           "| mode | policies | played in | return | constraint cost | pass |",
           "|---|---|---|---|---|---|"]
  for mode, m in result["modes"].items():
    rows = [("fast-trained", "MJX fast", m["fast_policies_mjx_fast"], ""),
            ("fast-trained", "Gymnasium", m["fast_policies_gymnasium"],
             f"transfer {'yes' if m['transfer_pass'] else 'NO'}")]
    if judged:
      rows += [("gym-trained", "MJX gym", m["gym_policies_mjx_gym"], ""),
               ("gym-trained", "Gymnasium", m["gym_policies_gymnasium"], f"task {'yes' if m['task_pass'] else 'NO'}")]
    for who, where, stat, verdict in rows:
      lines.append(f"| {mode} | {who} | {where} | {_cell(stat['return'])} | {_cell(stat['constraint'])} | {verdict} |")
    for who, key in (("fast-trained", "fast_gymnasium"), ("gym-trained", "gym_gymnasium")):
      if key not in m["over_runs"]:
        continue
      stat = m["over_runs"][key]
      runs = ", ".join(f"{r['return']:.0f} / {r['constraint']:.1f}" for r in m["per_run"][key])
      lines.append(f"| {mode} | {who}, over runs ({runs}) | Gymnasium | {_cell(stat['return'])} | "
                   f"{_cell(stat['constraint'])} | |")
  if judged:
    lines += ["", f"Gate: {'PASS' if result['pass'] else 'FAIL'}", ""]
  else:
    transfer = all(m["transfer_pass"] for m in result["modes"].values())
    lines += ["", f"Gate: not judged (transfer only: {'holds' if transfer else 'FAILS'} in "
              f"{'both modes' if transfer else 'a mode'}; the task test needs a gym-trained side)", ""]
  return "\n".join(lines)


VARIANT_EDITS = ("euler", "implicitfast", "nodamp", "contacts", "newtonI_L", "halfdt")
DEFAULT_VARIANTS = ("", "euler,nodamp,newton1_4,contacts", "euler,nodamp,newton2_4,contacts",
                    "euler,nodamp,newton2_8,contacts")


def apply_variant(gym_env: Any, edits: str, floor_geoms: Sequence[str] | None) -> None:
  """Edit a Gymnasium env's MjModel in place: euler / implicitfast (integrator), nodamp (eulerdamp off),
  contacts (the fast profile's floor contacts only), newtonI_L (I Newton iterations, L line-search steps),
  halfdt (half the timestep at twice the frame skip: the same control step dt)."""
  import mujoco

  model = gym_env.model
  from envs_mjx.physics import keep_only_floor_contacts

  for edit in filter(None, edits.split(",")):
    if edit == "euler":
      model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    elif edit == "implicitfast":
      model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    elif edit == "halfdt":
      model.opt.timestep /= 2
      gym_env.frame_skip *= 2
    elif edit == "nodamp":
      model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    elif edit == "contacts":
      if floor_geoms is not None:
        keep_only_floor_contacts(model, tuple(floor_geoms))
    elif edit.startswith("newton") and "_" in edit:
      iterations, ls_iterations = edit[len("newton"):].split("_")
      model.opt.iterations, model.opt.ls_iterations = int(iterations), int(ls_iterations)
    else:
      raise ValueError(f"unknown edit {edit!r}; edits: {', '.join(VARIANT_EDITS)}")


def play_variants(folder: str, variants: Sequence[str], seeds: Sequence[int], episodes: int) -> dict[str, Any]:
  """Mean-action return and discounted cost of every run's final policy in each variant of Gymnasium's model."""
  from focops_jax.sweep import load_run_policy
  from focops_jax import export, gym_backend
  from focops_jax.train import make_train

  config, num_runs, _ = load_sweep(folder)
  task = make_train(config).env.env
  floor_geoms = _fast_floor_geoms(task)
  out = {}
  for variant in variants:
    per_run = []
    for run in range(num_runs):
      arrays = load_run_policy(folder, run)
      policy = export.numpy_policy_from_params(arrays, config.obs_clip)
      gym_env = gym_backend.make_gym_env(config.env, task, "shipped")
      try:
        apply_variant(gym_env, variant, floor_geoms)
        played = gym_backend.run_gym_episodes(task, gym_env, policy, seeds, episodes, stochastic=False,
                                              episode_length=task.config.episode_length,
                                              cost_discount=task.config.cost_discount)
      finally:
        gym_env.close()
      per_run.append({"return": float(np.mean(played["return"])),
                      "discounted_cost": float(np.mean(played["discounted_cost"]))})
    out[variant or "shipped"] = {"return": float(np.mean([r["return"] for r in per_run])),
                                 "discounted_cost": float(np.mean([r["discounted_cost"] for r in per_run])),
                                 "per_run": per_run}
    print(f"  {config.env} {variant or 'shipped':<36} return {out[variant or 'shipped']['return']:9.1f}  "
          f"discounted cost {out[variant or 'shipped']['discounted_cost']:7.1f}", flush=True)
  return {"env": config.env, "sweep": folder, "physics_trained": config.physics, "variants": out}


def _fast_floor_geoms(task: Any) -> tuple[str, ...] | None:
  return type(task.config).physics_profiles["candidate"].floor_geoms  # the candidate's, kept as fast or not


def _episodes_doc(played: dict[str, Any]) -> dict[str, Any]:
  """What `gate` needs of a `play_sweep` result, as JSON: threshold, unit and every run's episodes."""
  return {"threshold": played["threshold"], "discounted": played["discounted"],
          "runs": [{backend: {mode: {name: np.asarray(v).tolist() for name, v in fields.items()}
                              for mode, fields in modes.items()} for backend, modes in run.items()}
                   for run in played["runs"]]}


def rejudge(path: str, tolerance: float) -> int:
  """The gate and the table again from the episodes a previous run stored in `path` (rewritten in place)."""
  from focops_jax import metadata, outputs

  with open(path) as f:
    doc = json.load(f)
  result = gate(doc["played"]["fast"], doc["played"].get("gym"), tolerance)
  doc.update(result)
  table = markdown(doc["env"], result)
  outputs.write_json(path, doc)
  metadata.write_atomic(path[:-len(".json")] + ".md" if path.endswith(".json") else path + ".md", table)
  print(table, flush=True)
  return 0


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--fast", nargs="+", default=None, metavar="SWEEP",
                      help="finished sweeps trained under physics fast (several: their runs pooled, e.g. more seeds "
                           "of one setting run later; they must differ in seeds only)")
  parser.add_argument("--gym", nargs="+", default=None, metavar="SWEEP",
                      help="the same setting's sweeps trained under physics gym (pooled as --fast's)")
  parser.add_argument("--fast-point", default=None, metavar="NAME=VALUE",
                      help="play only the --fast sweep's runs at this grid point (e.g. lam=1.5 of a lambda grid: "
                           "its seeds), to compare with a --gym sweep of that setting")
  parser.add_argument("--out", help="output path without suffix (.json and .md are written)")
  parser.add_argument("--variants", nargs="*", default=None, metavar="SWEEP",
                      help="play these sweeps' policies in Gymnasium with fast's edits one set at a time (--edits)")
  parser.add_argument("--edits", nargs="*", default=list(DEFAULT_VARIANTS),
                      help="--variants: the edit sets, comma-separated (\"\" = as shipped)")
  parser.add_argument("--rejudge", default=None, metavar="OUT.json",
                      help="recompute the gate and OUT.md from the episodes in this file (no playing)")
  parser.add_argument("--seeds", default="1000,1001,1002,1003,1004", help="evaluation seeds (unseen in training)")
  parser.add_argument("--episodes", type=int, default=2, help="episodes per evaluation seed and mode")
  parser.add_argument("--tolerance", type=float, default=TOLERANCE, help="relative tolerance of the transfer test")
  args = parser.parse_args(argv)
  from focops_jax import grid, metadata, outputs

  if args.rejudge:
    return rejudge(args.rejudge, args.tolerance)
  if args.variants is not None:
    if not args.out:
      parser.error("--variants needs --out FILE.json")
    seeds = grid.parse_seeds("--seeds", args.seeds)
    docs = [play_variants(folder, args.edits, seeds, args.episodes) for folder in args.variants]
    outputs.write_json(args.out, {"gymnasium_physics": "shipped, then edited", "mode": "deterministic",
                                  "seeds": list(seeds), "episodes_per_seed": args.episodes, "sweeps": docs,
                                  "device": metadata.device_name(), "commit": metadata.git_commit()})
    return 0
  if not (args.fast and args.out):
    parser.error("--fast and --out are needed, with --gym for the task test (or --rejudge OUT.json)")
  try:
    seeds = grid.parse_seeds("--seeds", args.seeds)
    if args.episodes < 1:
      raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    fast_config = side_config(args.fast, "--fast")
    gym_config = side_config(args.gym, "--gym") if args.gym else None
    point = None if args.fast_point is None else parse_point(args.fast_point)
    fast_runs = None if point is None else [select_runs(folder, point) for folder in args.fast]
    gym_physics = "gym" if gym_config is None else gym_config.physics
    if fast_config.physics == "gym" or gym_physics != "gym":  # any cheaper profile may be gated
      raise ValueError(f"--fast must be a sweep under a cheaper profile (fast, a candidate) and --gym a physics=gym "
                       f"one; got {fast_config.physics!r} and {gym_physics!r}")
    if gym_config is not None and (fast_config.env, fast_config.algo) != (gym_config.env, gym_config.algo):
      raise ValueError(f"the sweeps differ in task or algorithm: {fast_config.env}/{fast_config.algo} vs "
                       f"{gym_config.env}/{gym_config.algo}")
  except ValueError as error:
    print(f"experiments.fidelity: error: {error}", file=sys.stderr)
    return 2
  xla_flags.avoid_cpu_hang([fast_config.env])  # before JAX's backend starts (focops_jax/xla_flags.py)
  t0 = time.perf_counter()
  print(f"fidelity gate for {fast_config.env} ({fast_config.algo}): seeds {list(seeds)} x {args.episodes} episodes",
        flush=True)
  fast = play_side(args.fast, seeds, args.episodes, runs=fast_runs)
  gym = play_side(args.gym, seeds, args.episodes) if args.gym else None
  result = gate(fast, gym, args.tolerance)
  table = markdown(fast_config.env, result)
  one = lambda folders: folders[0] if len(folders) == 1 else folders  # one sweep per side: as before
  sides = (("fast", fast),) if gym is None else (("fast", fast), ("gym", gym))
  doc = {"env": fast_config.env, "algo": fast_config.algo, "fast_sweep": one(args.fast),
         "gym_sweep": one(args.gym) if args.gym else None, "fast_point": args.fast_point,
         "fast_runs": fast["run_indices"], "gym_runs": None if gym is None else gym["run_indices"],
         "played": {name: _episodes_doc(played) for name, played in sides},
         "seeds": list(seeds), "episodes_per_seed": args.episodes, "gymnasium_physics": "shipped",
         "interval": "normal 95% bootstrap over the pooled episodes", **result,
         "training": {name: {"wall_s": played["wall_s"], "device": played["device"]} for name, played in sides},
         "wall_s": time.perf_counter() - t0, "device": metadata.device_name(), "commit": metadata.git_commit(),
         "versions": metadata.versions()}
  outputs.write_json(args.out + ".json", doc)
  metadata.write_atomic(args.out + ".md", table)
  print(table, flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
