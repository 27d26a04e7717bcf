"""A trained policy read back from what `focops train` wrote: a run folder, its params.npz, or a checkpoint.

    saved = load_saved_policy("runs/hopper")          # config.json + params.npz (a finished run)
    saved = load_saved_policy("runs/hopper/checkpoints")      # its newest checkpoint (a run still going)
    saved = load_saved_policy("runs/hopper/checkpoints/50")   # that checkpoint
    saved = load_saved_policy("runs/sweep", run=3)            # run 3 of a finished sweep (policies/)
    saved.config, saved.arrays   # TrainConfig; {"policy": flax params, "obs_mean", "obs_std"} as NumPy

`arrays` is exactly `Trainer.policy_params(state)`, so acting with it is what training does:
mean = policy.apply(arrays["policy"], clip((obs - obs_mean) / obs_std, -obs_clip, obs_clip))[0].
Every failure (missing or unreadable files, another kind of checkpoint, parameters that do not fit the
config's env and networks) is a ValueError whose message names the path, for the CLI's exit code 2.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import numpy as np

from focops_jax.config import LATER_FIELDS, TrainConfig

PARAMS_FILE = "params.npz"
CONFIG_FILE = "config.json"
CHECKPOINTS_DIR = "checkpoints"
SWEEP_FILE = "sweep.json"   # a finished sweep's manifest (focops_jax/sweep.py)
POLICIES_DIR = "policies"   # a sweep's final policies, a file per group of runs (as sweep.POLICIES_DIR)


@dataclasses.dataclass(frozen=True)
class SavedPolicy:
  config: TrainConfig
  arrays: dict[str, Any]   # {"policy": nested dict of arrays, "obs_mean": [obs], "obs_std": [obs]}
  run_dir: str             # the run's folder (where results go by default)
  source: str              # the file or checkpoint folder read
  kind: str                # "params", "checkpoint" or "sweep_run"
  step: int | None = None  # the checkpoint's step (iteration)
  run: int | None = None   # the run's index in its sweep (kind "sweep_run"; summary.csv's `run`)

  def describe(self) -> str:
    if self.kind == "sweep_run":
      return f"{self.source} (run {self.run} of the sweep)"
    return self.source if self.kind == "params" else f"{self.source} (checkpoint at iteration {self.step})"


def config_from_json(fields: dict[str, Any], where: str) -> TrainConfig:
  """A TrainConfig from its JSON form (config.json's "config", a checkpoint's identity): lists back to
  tuples, "inf"/"nan" strings back to floats; validated as any TrainConfig."""
  known = {f.name: f for f in dataclasses.fields(TrainConfig)}
  unknown = sorted(set(fields) - set(known))
  if unknown:
    raise ValueError(f"{where}: config fields {unknown} are not TrainConfig fields (written by another version?)")
  # A field added after the run was recorded (or left out of its identity at that value) ran its old value,
  # whatever today's default is.
  values = {name: value for name, value in LATER_FIELDS.items() if name not in fields}
  for name, value in fields.items():
    if isinstance(value, list):
      value = tuple(value)
    elif isinstance(value, str) and "float" in str(known[name].type):
      value = float(value)
    values[name] = value
  try:
    return TrainConfig(**values)
  except (TypeError, ValueError) as error:
    raise ValueError(f"{where}: the run's config is not valid here: {error}") from None


def _read_json(path: str) -> dict[str, Any]:
  try:
    with open(path) as f:
      return json.load(f)
  except OSError as error:
    raise ValueError(f"{path}: cannot be read: {error.strerror or error}") from None
  except json.JSONDecodeError as error:
    raise ValueError(f"{path}: not valid JSON ({error})") from None


def unflatten_params(flat: dict[str, np.ndarray]) -> dict[str, Any]:
  """'/'-joined tree paths (as `outputs.save_params` writes them) back to a nested dict."""
  tree: dict[str, Any] = {}
  for path, value in flat.items():
    node = tree
    *parents, leaf = path.split("/")
    for part in parents:
      node = node.setdefault(part, {})
    node[leaf] = value
  return tree


def manifest_config(run_dir: str) -> TrainConfig:
  """The config in a run folder's config.json (outputs.run_manifest)."""
  path = os.path.join(run_dir, CONFIG_FILE)
  if not os.path.exists(path):
    raise ValueError(f"{run_dir}: no {CONFIG_FILE} (written by `focops train`), so the run's env and networks "
                     "are unknown")
  manifest = _read_json(path)
  if not isinstance(manifest.get("config"), dict):
    raise ValueError(f"{path}: has no \"config\" section; is it a focops train run's config.json?")
  return config_from_json(manifest["config"], path)


def _load_params_file(path: str, run_dir: str) -> SavedPolicy:
  config = manifest_config(run_dir)
  try:
    with np.load(path, allow_pickle=False) as npz:
      flat = {name: np.asarray(npz[name]) for name in npz.files}
  except (OSError, ValueError, EOFError) as error:
    raise ValueError(f"{path}: not a readable .npz file ({type(error).__name__}: {error})") from None
  missing = [name for name in ("obs_mean", "obs_std") if name not in flat]
  policy = {name[len("policy/"):]: value for name, value in flat.items() if name.startswith("policy/")}
  if missing or not policy:
    raise ValueError(f"{path}: not a policy parameter file (needs policy/..., obs_mean, obs_std; has "
                     f"{sorted(flat)[:6]}); `focops train` writes it as params.npz")
  arrays = {"policy": unflatten_params(policy), "obs_mean": flat["obs_mean"], "obs_std": flat["obs_std"]}
  return SavedPolicy(config=config, arrays=arrays, run_dir=run_dir, source=path, kind="params")


def _checkpoint_steps(directory: str) -> list[int]:
  from focops_jax import checkpoint

  checkpoints = checkpoint.Checkpointer(directory, read_only=True)
  try:
    return checkpoints.steps()
  finally:
    checkpoints.close()


def _load_checkpoint(directory: str, step: int | None) -> SavedPolicy:
  from focops_jax import checkpoint, normalization

  checkpoints = checkpoint.Checkpointer(directory, read_only=True)
  try:
    steps = checkpoints.steps()
    if not steps:
      raise ValueError(f"{directory}: holds no complete checkpoint")
    step = steps[-1] if step is None else step
    where = os.path.join(directory, str(step))
    try:
      arrays, _, meta = checkpoints.read(step)
    except checkpoint.NoCheckpoint as error:
      raise ValueError(str(error)) from None
    except Exception as error:  # noqa: BLE001 - damaged files: name the checkpoint, no traceback
      raise ValueError(f"{where}: cannot be read ({type(error).__name__}: {error})") from None
  finally:
    checkpoints.close()
  if meta.get("kind") != "train":
    raise ValueError(f"{where}: a {meta.get('kind')!r} checkpoint, not a single training run's; a finished sweep's "
                     "runs are read from its folder with --run N")
  config = config_from_json(meta.get("identity", {}).get("config", {}), where)
  prefix = "agent/policy_params/"
  policy = {path[len(prefix):]: value for path, value in arrays.items() if path.startswith(prefix)}
  try:
    stats = normalization.RunningStats(count=arrays["obs_stats/count"], mean=arrays["obs_stats/mean"],
                                       sum_sq=arrays["obs_stats/sum_sq"])
  except KeyError as error:
    raise ValueError(f"{where}: no observation statistics ({error}) in the training state") from None
  if not policy:
    raise ValueError(f"{where}: no policy parameters in the training state")
  resolved = {"policy": unflatten_params(policy), "obs_mean": np.asarray(normalization.mean(stats)),
              "obs_std": np.asarray(normalization.std(stats, config.obs_std_floor))}
  run_dir = os.path.dirname(directory) if os.path.basename(directory) == CHECKPOINTS_DIR else directory
  return SavedPolicy(config=config, arrays=resolved, run_dir=run_dir, source=where, kind="checkpoint", step=step)


def is_sweep_folder(path: str) -> bool:
  return os.path.isdir(path) and any(os.path.exists(os.path.join(path, name)) for name in (SWEEP_FILE, POLICIES_DIR))


def load_run_policy(out_dir: str, run: int) -> dict[str, Any]:
  """Run `run`'s final policy from a finished sweep, as `Trainer.policy_params` gives it
  ({"policy": params, "obs_mean", "obs_std"}, NumPy), e.g. for `focops_jax.evaluate`."""
  with open(os.path.join(out_dir, SWEEP_FILE)) as f:
    runs_per_group = int(json.load(f)["runs_per_group"])
  with np.load(group_file(out_dir, run, runs_per_group)) as npz:
    flat = {name: np.asarray(npz[name][run % runs_per_group]) for name in npz.files}
  policy = {name[len("policy/"):]: value for name, value in flat.items() if name.startswith("policy/")}
  return {"policy": unflatten_params(policy), "obs_mean": flat["obs_mean"], "obs_std": flat["obs_std"]}


def group_key(group: int) -> str:
  """A sweep's name for a group of runs: its policies file (policies/<key>.npz) and its checkpoint history."""
  return f"group_{group:03d}"


def group_file(out_dir: str, run: int, runs_per_group: int) -> str:
  return os.path.join(out_dir, POLICIES_DIR, f"{group_key(run // runs_per_group)}.npz")


def _load_sweep_run(folder: str, run: int | None, flag: str) -> SavedPolicy:
  """Run `run` of a finished sweep: the grid's base config with the run's point (its swept values and seed)
  applied, and its final policy from policies/."""
  from focops_jax import grid

  path = os.path.join(folder, SWEEP_FILE)
  if not os.path.exists(path):
    raise ValueError(f"{flag}: {folder} is a sweep that has not finished (no {SWEEP_FILE}); `focops sweep "
                     "--resume` finishes it, then each run's policy can be read")
  manifest = _read_json(path)
  base = config_from_json(manifest["config"], path)
  axes = {name: [float(v) for v in values] for name, values in manifest["axes"].items()}
  points = grid.cartesian(axes, [int(s) for s in manifest["seeds"]])
  if run is None:
    raise ValueError(f"{flag}: {folder} is a sweep of {len(points)} runs: choose one with --run N (0 to "
                     f"{len(points) - 1}; the `run` column of its summary.csv)")
  if not 0 <= run < len(points):
    raise ValueError(f"--run: the sweep in {folder} has runs 0 to {len(points) - 1}, not {run}")
  policies_file = group_file(folder, run, int(manifest["runs_per_group"]))
  if not os.path.exists(policies_file):
    raise ValueError(f"--run {run}: {policies_file} is missing (the sweep's final policies were not kept here)")
  try:
    arrays = load_run_policy(folder, run)
  except (OSError, ValueError, KeyError, IndexError) as error:
    raise ValueError(f"{policies_file}: run {run} cannot be read ({type(error).__name__}: {error})") from None
  try:
    config = base.replace(**points[run])
  except (TypeError, ValueError) as error:
    raise ValueError(f"{path}: run {run}'s settings {points[run]} are not a valid config here: {error}") from None
  return SavedPolicy(config=config, arrays=arrays, run_dir=folder, source=policies_file, kind="sweep_run", run=run)


def load_saved_policy(path: str, flag: str = "RUN", run: int | None = None) -> SavedPolicy:
  """Read a policy from a run folder (its params.npz, else its newest checkpoint), a params .npz file, a
  checkpoints folder (newest), one checkpoint's folder `checkpoints/<step>`, or run `run` of a finished
  sweep's folder."""
  path = os.path.abspath(path)
  if not os.path.exists(path):
    raise ValueError(f"{flag}: {path} does not exist")
  if is_sweep_folder(path):
    return _load_sweep_run(path, run, flag)
  if run is not None:
    raise ValueError(f"--run {run}: {path} is not a sweep's folder (no {SWEEP_FILE}); --run picks a run of a sweep")
  if os.path.isfile(path):
    if not path.endswith(".npz"):
      raise ValueError(f"{flag}: {path} is a file but not an .npz; give a run folder, its {PARAMS_FILE}, or a "
                       "checkpoint folder")
    return _load_params_file(path, os.path.dirname(path))
  if os.path.exists(os.path.join(path, PARAMS_FILE)):
    return _load_params_file(os.path.join(path, PARAMS_FILE), path)
  parent, name = os.path.split(path)
  if name.isdigit() and os.path.isdir(parent) and int(name) in _checkpoint_steps(parent):
    return _load_checkpoint(parent, int(name))
  if os.path.isdir(os.path.join(path, CHECKPOINTS_DIR)) and _checkpoint_steps(os.path.join(path, CHECKPOINTS_DIR)):
    return _load_checkpoint(os.path.join(path, CHECKPOINTS_DIR), None)  # a run that has no params.npz yet
  if _checkpoint_steps(path):
    return _load_checkpoint(path, None)
  raise ValueError(f"{flag}: {path} is neither a run folder (config.json + {PARAMS_FILE} or {CHECKPOINTS_DIR}/), a "
                   f"params .npz, nor a checkpoint folder")


def check_fits(saved: SavedPolicy, networks: Any) -> None:
  """Refuse parameters whose tree or shapes differ from the networks the config builds for its env."""
  import jax

  expected = jax.eval_shape(lambda: networks.init_params(jax.random.PRNGKey(0), 0.0)[0])
  where = f"{saved.describe()}"
  found_paths = {jax.tree_util.keystr(p, simple=True, separator="/"): np.shape(x)
                 for p, x in jax.tree_util.tree_flatten_with_path(saved.arrays["policy"])[0]}
  wanted_paths = {jax.tree_util.keystr(p, simple=True, separator="/"): tuple(x.shape)
                  for p, x in jax.tree_util.tree_flatten_with_path(expected)[0]}
  differences = [f"{name}: {found_paths.get(name, 'missing')} vs {wanted_paths.get(name, 'none expected')}"
                 for name in sorted(set(found_paths) | set(wanted_paths))
                 if found_paths.get(name) != wanted_paths.get(name)]
  obs = (networks.obs_size,)
  for name in ("obs_mean", "obs_std"):
    if np.shape(saved.arrays[name]) != obs:
      differences.append(f"{name}: {np.shape(saved.arrays[name])} vs {obs}")
  if differences:
    raise ValueError(f"{where}: the parameters do not fit {saved.config.env}'s policy (obs {networks.obs_size}, "
                     f"actions {networks.action_size}, hidden {networks.hidden_sizes}); saved vs expected: "
                     + "; ".join(differences[:4]))
