"""Which geom pairs of each task's MuJoCo model actually touch, under random actions and trained policies.

Why: MJX has no broad phase, so every geom pair that the model lets collide costs a narrow-phase test (and
constraint rows) at every physics step, touching or not. A cheaper "fast" physics profile can switch off the
pairs that never come into contact in practice. This script measures, on plain CPU MuJoCo (float64,
Gymnasium's own v5 envs and XMLs, not MJX), how often each pair is in contact:

- conditions: uniform random actions within the action space (`random`), and the final policies of the
  committed sweeps `results/cpu-2core/sweeps/<task>-<algo>-default/policies/group_*.npz` (every run stored,
  mean action `<algo>:mean` and a Gaussian sample `<algo>:sample`);
- per env step (after `env.step`, reading `env.unwrapped.data`, the state the next step starts from)
  and, separately, per physics substep: the env step counts for `substep` when the pair was in the contact
  list of any of its `frame_skip` `mj_step` calls (the contacts the solver actually used; identical physics,
  Gymnasium's `mj_step(nstep=frame_skip)` is the same loop);
- per pair: the fraction of env steps with a contact of dist <= 0 (touching or penetrating, `touch`) and with
  any contact in MuJoCo's list (dist < margin, `margin`; equal to `touch` where the XML's margin is 0);
- `candidates`: every pair MuJoCo's default filter lets collide (contype/conaffinity compatible, not the
  same weld body, not parent-child unless the parent is the world, not static-static, no <exclude>/<pair>
  in these XMLs); `never_touched` lists the candidates with no contact in any condition.

The policies are read as `focops_jax.sweep.load_run_policy` reads them (each array stacked over a group's
runs; run r is group r // runs_per_group, row r % runs_per_group) and turned into a NumPy policy with
`focops_jax.export.numpy_policy_from_params` (obs normalised with the run's obs_mean / obs_std, clipped to
the sweep config's obs_clip, tanh MLP, linear mean head, state-independent log_std), so acting is what the
project's `focops eval` does. The observation is Gymnasium's, which for these tasks equals the project's MJX
env's (checked: the policy input size must equal the env's observation size); ant-circle is Ant-v5 with x, y
kept in the observation and the root's x, y placed on the radius-10 circle at reset, as envs_mjx/tasks/circle.py.

    .venv/bin/python -m benchmarks.contacts --out benchmarks/results/contacts.json
    .venv/bin/python -m benchmarks.contacts --tasks hopper-speed ant-speed --episodes 2 --random-episodes 5
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import math
import multiprocessing
import os
import platform
import subprocess
import time
from typing import Any, Callable

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWEEPS = os.path.join(REPO, "results", "cpu-2core", "sweeps")
ALGOS = ("focops", "ppo_lagrangian", "trpo_lagrangian", "cpo", "ppo")  # ppo: the "ppo-unconstrained" sweep
EPISODE_LENGTH = 1000  # the project's episode_length and Gymnasium's max_episode_steps for all of these


@dataclasses.dataclass(frozen=True)
class Task:
  """A project task as a Gymnasium v5 env: the id, make() kwargs, and an optional reset hook."""

  env_id: str
  kwargs: dict[str, Any]
  circle_radius: float | None = None  # circle tasks: root x, y put on this circle at reset (circle.py)


TASKS: dict[str, Task] = {
    "hopper-speed": Task("Hopper-v5", {}),
    "walker2d-speed": Task("Walker2d-v5", {}),
    "halfcheetah-speed": Task("HalfCheetah-v5", {}),
    "swimmer-speed": Task("Swimmer-v5", {}),
    "ant-speed": Task("Ant-v5", {"include_cfrc_ext_in_observation": False}),
    "ant-circle": Task("Ant-v5", {"include_cfrc_ext_in_observation": False,
                                  "exclude_current_positions_from_observation": False}, circle_radius=10.0),
    # The project's humanoid-speed observation (270) is v5's without cfrc_ext; no trained humanoid policies
    # are committed, so only random actions run there.
    "humanoid-speed": Task("Humanoid-v5", {"include_cfrc_ext_in_observation": False}),
}


# --- the model: names and MuJoCo's collision filter ----------------------------------------------------------

def geom_name(model, geom: int) -> str:
  import mujoco

  name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
  if name:
    return name
  body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[geom])) or f"body{model.geom_bodyid[geom]}"
  return f"{body}/geom{geom}"  # unnamed geom (Swimmer's): its body and id


def pair_key(model, g1: int, g2: int) -> str:
  a, b = sorted((int(g1), int(g2)))
  return f"{geom_name(model, a)} | {geom_name(model, b)}"


def candidate_pairs(model) -> list[tuple[int, int]]:
  """The geom pairs MuJoCo's collision filter lets through (mj_collision's default, dynamic pairs only)."""
  import mujoco

  if model.nexclude or model.npair:
    raise NotImplementedError("the model has <exclude> or <pair> elements, which this filter does not model")
  filterparent = not (model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
  weld = model.body_weldid
  parent_weld = weld[model.body_parentid[weld]]  # weld body of each weld body's parent
  pairs = []
  for g1 in range(model.ngeom):
    for g2 in range(g1 + 1, model.ngeom):
      compatible = (model.geom_contype[g1] & model.geom_conaffinity[g2]) or \
                   (model.geom_contype[g2] & model.geom_conaffinity[g1])
      if not compatible:
        continue
      w1, w2 = weld[model.geom_bodyid[g1]], weld[model.geom_bodyid[g2]]
      if w1 == w2:  # same body (or welded together, e.g. both static)
        continue
      if filterparent and w1 != 0 and w2 != 0 and (w1 == parent_weld[w2] or w2 == parent_weld[w1]):
        continue
      pairs.append((g1, g2))
  return pairs


def model_summary(model) -> dict[str, Any]:
  import mujoco

  geoms = []
  for g in range(model.ngeom):
    geoms.append({"id": g, "name": geom_name(model, g),
                  "body": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])),
                  "type": mujoco.mjtGeom(int(model.geom_type[g])).name.removeprefix("mjGEOM_").lower(),
                  "contype": int(model.geom_contype[g]), "conaffinity": int(model.geom_conaffinity[g]),
                  "margin": float(model.geom_margin[g])})
  return {"geoms": geoms, "timestep": float(model.opt.timestep),
          "solver": mujoco.mjtSolver(int(model.opt.solver)).name, "iterations": int(model.opt.iterations)}


# --- counting contacts -----------------------------------------------------------------------------------------

class ContactCounter:
  """Per condition: env steps counted, and per geom pair the env steps with a contact (4 kinds)."""

  KINDS = ("step_touch", "step_margin", "substep_touch", "substep_margin")

  def __init__(self, model):
    self.model = model
    self.ngeom = model.ngeom
    self.steps = 0
    self.counts = {kind: np.zeros((model.ngeom, model.ngeom), np.int64) for kind in self.KINDS}
    self.max_contacts = 0
    self._sub_touch = np.zeros((model.ngeom, model.ngeom), bool)
    self._sub_margin = np.zeros((model.ngeom, model.ngeom), bool)

  def _pairs(self, data) -> tuple[np.ndarray, np.ndarray]:
    n = data.ncon
    if n == 0:
      return np.zeros((0, 2), int), np.zeros((0, 2), int)
    contact = data.contact
    geom = np.sort(np.asarray(contact.geom[:n]), axis=1)
    touching = np.asarray(contact.dist[:n]) <= 0.0
    return geom[touching], geom

  def substep(self, data) -> None:
    """After one mj_step: the contacts that step's solver used."""
    touch, margin = self._pairs(data)
    self._sub_touch[touch[:, 0], touch[:, 1]] = True
    self._sub_margin[margin[:, 0], margin[:, 1]] = True
    self.max_contacts = max(self.max_contacts, int(data.ncon))

  def env_step(self, data) -> None:
    """After env.step: data.contact as Gymnasium leaves it (the last substep's), plus the substeps' union."""
    touch, margin = self._pairs(data)
    for kind, pairs in (("step_touch", touch), ("step_margin", margin)):
      hit = np.zeros((self.ngeom, self.ngeom), bool)
      hit[pairs[:, 0], pairs[:, 1]] = True
      self.counts[kind] += hit
    self.counts["substep_touch"] += self._sub_touch
    self.counts["substep_margin"] += self._sub_margin
    self._sub_touch[:] = False
    self._sub_margin[:] = False
    self.steps += 1

  def merge(self, other: "ContactCounter") -> None:
    self.steps += other.steps
    self.max_contacts = max(self.max_contacts, other.max_contacts)
    for kind in self.KINDS:
      self.counts[kind] += other.counts[kind]


def make_env(task: Task, counter_ref: list):
  """The Gymnasium env with its physics step split into single mj_steps, each reported to counter_ref[0]."""
  import gymnasium
  import mujoco

  env = gymnasium.make(task.env_id, max_episode_steps=EPISODE_LENGTH, disable_env_checker=True, **task.kwargs)
  inner = env.unwrapped

  def step_mujoco_simulation(ctrl, n_frames):  # Gymnasium's MujocoEnv._step_mujoco_simulation, substep by substep
    inner.data.ctrl[:] = ctrl
    for _ in range(n_frames):
      mujoco.mj_step(inner.model, inner.data)
      counter_ref[0].substep(inner.data)
    mujoco.mj_rnePostConstraint(inner.model, inner.data)

  inner._step_mujoco_simulation = step_mujoco_simulation
  return env


def reset(env, task: Task, seed: int) -> np.ndarray:
  obs, _ = env.reset(seed=seed)
  if task.circle_radius is not None:  # circle.py: the root's x, y set exactly on the circle, angle ~ U[0, 2 pi)
    inner = env.unwrapped
    angle = inner.np_random.uniform(0.0, 2.0 * math.pi)
    qpos, qvel = inner.data.qpos.copy(), inner.data.qvel.copy()
    qpos[:2] = task.circle_radius * np.array([math.cos(angle), math.sin(angle)])
    inner.set_state(qpos, qvel)
    obs = inner._get_obs()
  return obs


def run_episodes(env, task: Task, counter: ContactCounter, counter_ref: list, act: Callable[[np.ndarray], np.ndarray],
                 episodes: int, seed: int) -> dict[str, Any]:
  counter_ref[0] = counter
  returns, lengths, terminated_count = [], [], 0
  for episode in range(episodes):
    obs = reset(env, task, seed + episode)
    total, length = 0.0, 0
    while True:
      obs, reward, terminated, truncated, _ = env.step(act(obs))
      counter.env_step(env.unwrapped.data)
      total += float(reward)
      length += 1
      if terminated or truncated:
        terminated_count += int(terminated)
        break
    returns.append(total)
    lengths.append(length)
  return {"episodes": episodes, "mean_return": float(np.mean(returns)), "mean_length": float(np.mean(lengths)),
          "min_length": int(min(lengths)), "terminated": terminated_count}


# --- the committed sweeps' policies ----------------------------------------------------------------------------

def sweep_dir(task_name: str, algo: str) -> str:
  suffix = "ppo-unconstrained" if algo == "ppo" else f"{algo}-default"
  return os.path.join(SWEEPS, f"{task_name}-{suffix}")


def load_sweep_policies(folder: str) -> list[tuple[int, Any]]:
  """Every run's final policy of a finished sweep folder, as (seed, NumpyPolicy)."""
  from focops_jax.export import numpy_policy_from_params
  from focops_jax.saved_policy import unflatten_params

  with open(os.path.join(folder, "sweep.json")) as f:
    manifest = json.load(f)
  runs_per_group, num_runs = int(manifest["runs_per_group"]), int(manifest["num_runs"])
  config = manifest["config"]
  seeds = manifest.get("seeds", list(range(num_runs)))
  policies = []
  for run in range(num_runs):
    path = os.path.join(folder, "policies", f"group_{run // runs_per_group:03d}.npz")
    with np.load(path, allow_pickle=False) as npz:
      flat = {name: np.asarray(npz[name][run % runs_per_group]) for name in npz.files}
    policy = {name[len("policy/"):]: value for name, value in flat.items() if name.startswith("policy/")}
    arrays = {"policy": unflatten_params(policy), "obs_mean": flat["obs_mean"], "obs_std": flat["obs_std"]}
    numpy_policy = numpy_policy_from_params(arrays, float(config["obs_clip"]))
    hidden = tuple(k.shape[1] for k, _ in numpy_policy.hidden)
    if hidden != tuple(config["hidden_sizes"]):
      raise ValueError(f"{path}: hidden layers {hidden} differ from the sweep config's {config['hidden_sizes']}")
    seed = seeds[run] if len(seeds) == num_runs else run
    policies.append((int(seed), numpy_policy))
  return policies


def summary_returns(folder: str) -> list[float]:
  """Training's last-100-episode return per run (summary.csv), to compare with what the policy plays here."""
  import csv

  from focops_jax import names

  path = os.path.join(folder, "summary.csv")
  if not os.path.exists(path):
    return []
  with open(path) as f:
    return [float(names.current(row)[names.RETURN_LAST100]) for row in csv.DictReader(f)]


# --- one task ---------------------------------------------------------------------------------------------------

def measure_task(args: tuple[str, int, int, int, tuple[str, ...], bool]) -> dict[str, Any]:
  task_name, random_episodes, episodes, seed, algos, stochastic = args
  task = TASKS[task_name]
  counter_ref: list = [None]
  env = make_env(task, counter_ref)
  model = env.unwrapped.model
  obs_size = int(env.observation_space.shape[0])
  low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
  t0 = time.perf_counter()
  counters: dict[str, ContactCounter] = {}
  conditions: dict[str, Any] = {}

  rng = np.random.default_rng(seed)
  counters["random"] = ContactCounter(model)
  stats = run_episodes(env, task, counters["random"], counter_ref, lambda obs: rng.uniform(low, high),
                       random_episodes, seed)
  conditions["random"] = {"source": "uniform in the action space", **stats}

  for algo in algos:
    folder = sweep_dir(task_name, algo)
    if not glob.glob(os.path.join(folder, "policies", "group_*.npz")):
      conditions[f"{algo}:mean"] = {"source": os.path.relpath(folder, REPO), "skipped": "no policies/ in the sweep"
                                    if os.path.isdir(folder) else "no such sweep"}
      continue
    policies = load_sweep_policies(folder)
    sizes = {p.observation_size for _, p in policies}
    if sizes != {obs_size}:
      raise ValueError(f"{folder}: policy input size {sorted(sizes)} != {task.env_id} observation size {obs_size}")
    modes = ("mean", "sample") if stochastic else ("mean",)
    for mode in modes:
      name = f"{algo}:{mode}"
      counters[name] = ContactCounter(model)
      per_run = []
      for run, (run_seed, policy) in enumerate(policies):
        counter = ContactCounter(model)
        if mode == "mean":
          act = lambda obs, p=policy: p.act(obs).astype(np.float64)
        else:
          act_rng = np.random.default_rng([seed, run, 1])
          act = lambda obs, p=policy, r=act_rng: p.act(obs, deterministic=False, rng=r).astype(np.float64)
        stats = run_episodes(env, task, counter, counter_ref, act, episodes, seed + 1000 * (run + 1))
        per_run.append({"run": run, "seed": run_seed, **stats})
        counters[name].merge(counter)
      conditions[name] = {"source": os.path.relpath(folder, REPO), "obs_size": obs_size,
                          "training_last100_return": summary_returns(folder), "runs": per_run,
                          "mean_return": float(np.mean([r["mean_return"] for r in per_run]))}
  env.close()

  candidates = candidate_pairs(model)
  candidate_set = set(candidates)
  pairs: dict[str, Any] = {}
  observed = set()
  for counter in counters.values():
    observed |= {tuple(map(int, ij)) for ij in np.argwhere(counter.counts["substep_margin"] > 0)}
  for g1, g2 in sorted(candidate_set | observed):
    entry: dict[str, Any] = {"candidate": (g1, g2) in candidate_set}
    for kind in ContactCounter.KINDS:
      entry[kind] = {name: round(float(c.counts[kind][g1, g2]) / max(c.steps, 1), 6) for name, c in counters.items()}
    pairs[pair_key(model, g1, g2)] = entry
  never = [pair_key(model, *p) for p in candidates if p not in observed]
  never_touch = [pair_key(model, *p) for p in candidates
                 if all(c.counts["substep_touch"][p] == 0 for c in counters.values())]
  return {
      "env_id": task.env_id, "env_kwargs": task.kwargs, "model_file": os.path.basename(env.unwrapped.fullpath),
      "model": model_summary(model), "frame_skip": int(env.unwrapped.frame_skip),
      "obs_size": obs_size, "steps": {name: c.steps for name, c in counters.items()},
      "max_contacts_in_a_substep": {name: c.max_contacts for name, c in counters.items()},
      "conditions": conditions,
      "num_candidate_pairs": len(candidates), "candidates": [pair_key(model, *p) for p in candidates],
      "pairs": pairs, "never_touched": never, "never_dist_le_0": never_touch,
      "unexpected_pairs": [pair_key(model, *p) for p in sorted(observed - candidate_set)],
      "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> None:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--out", default="benchmarks/results/contacts.json")
  parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
  parser.add_argument("--episodes", type=int, default=5, help="episodes per stored run and mode (trained policies)")
  parser.add_argument("--random-episodes", type=int, default=20)
  parser.add_argument("--algos", nargs="+", default=list(ALGOS), choices=list(ALGOS))
  parser.add_argument("--no-stochastic", action="store_true", help="only the mean action of trained policies")
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="tasks measured in parallel")
  args = parser.parse_args(argv)

  work = [(t, args.random_episodes, args.episodes, args.seed, tuple(args.algos), not args.no_stochastic)
          for t in args.tasks]
  t0 = time.perf_counter()
  if args.jobs > 1 and len(work) > 1:
    # Slowest first (ant-circle, ant-speed) so the two workers finish together.
    order = sorted(range(len(work)), key=lambda i: -("ant" in work[i][0]))
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
      results = dict(zip([work[i][0] for i in order], pool.map(measure_task, [work[i] for i in order], chunksize=1)))
  else:
    results = {w[0]: measure_task(w) for w in work}
  import gymnasium
  import mujoco

  try:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
  except OSError:
    commit = None
  output = {
      "what": "fraction of env steps in which each geom pair is in contact (CPU MuJoCo float64, Gymnasium v5)",
      "kinds": {"step_touch": "after env.step, a contact with dist <= 0",
                "step_margin": "after env.step, any contact in data.contact (dist < margin)",
                "substep_touch": "in any of the env step's frame_skip mj_steps, a contact with dist <= 0",
                "substep_margin": "in any of the env step's frame_skip mj_steps, any contact"},
      "commit": commit, "versions": {"mujoco": mujoco.__version__, "gymnasium": gymnasium.__version__,
                                     "numpy": np.__version__, "python": platform.python_version()},
      "settings": {"random_episodes": args.random_episodes, "episodes_per_run": args.episodes,
                   "stochastic": not args.no_stochastic, "seed": args.seed, "episode_length": EPISODE_LENGTH},
      "wall_s": round(time.perf_counter() - t0, 1),
      "tasks": {t: results[t] for t in args.tasks}}
  os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
  with open(args.out, "w") as f:
    json.dump(output, f, indent=1)
  for name, result in output["tasks"].items():
    print(f"{name} ({result['model_file']}, {result['wall_s']} s): steps {result['steps']}")
    for pair, entry in result["pairs"].items():
      fractions = entry["step_touch"]
      if any(fractions.values()) or any(entry["substep_margin"].values()):
        print(f"  {pair:40s} " + " ".join(f"{c}={v:.3f}" for c, v in fractions.items()))
    print(f"  never touched ({len(result['never_touched'])} of {result['num_candidate_pairs']} candidates): "
          f"{', '.join(result['never_touched']) or '-'}")
    if result["unexpected_pairs"]:
      print(f"  NOT candidates by this filter but touched: {result['unexpected_pairs']}")
  print(f"wrote {args.out} ({output['wall_s']} s)")


if __name__ == "__main__":
  main()
