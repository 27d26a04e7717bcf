"""The supplement's studies as data: the sweeps each needs (`SweepSpec`), how large (`Scale`), and running them.

Every sweep a study needs runs with `focops_jax.sweep.run_sweep` into `<out>/sweeps/<env>-<algo>-<what>`,
checkpointed: a study killed part way (or cut at a time limit) continues where it stopped when the same
command runs again, and a sweep that finished is read back, not rerun; studies share sweeps (Table 4
evaluates Figure 1's runs, Tables 5-8 and App. E share the unconstrained PPO runs, and a Figure 1 sweep is read
out of a Tables 5-8 grid that ran it: experiments/grid_slices.py). The command line is
experiments/paper.py (`focops paper STUDY`); the builders are experiments/tables.py and experiments/figures.py.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Callable, Sequence

from experiments import grid_slices, paper_values
from experiments.sweep_results import read_json
from focops_jax import outputs
from focops_jax.thresholds import THRESHOLDS_FILE, calibrated_thresholds

SPEED_TASKS = ("ant-speed", "halfcheetah-speed", "hopper-speed", "humanoid-speed", "swimmer-speed",
               "walker2d-speed")
CIRCLE_TASKS = ("ant-circle", "humanoid-circle")
# Samples per run when a study is not told: the paper's 10^6 on the speed tasks (App. E, I). The supplement
# states no budget for the circle tasks; at 10^6 (20 of G.2.2's 50,000-sample batches) no algorithm learns the
# circle, at 10^7 FOCOPS does (ant-circle: return 0 -> 569 and still rising; results/README.md, "circle budget").
PAPER_SAMPLES = 1_000_000
CIRCLE_SAMPLES = 10_000_000


def default_samples(env: str) -> int:
  """The study budget of `env`: CIRCLE_SAMPLES on the circle tasks, the paper's PAPER_SAMPLES elsewhere."""
  return CIRCLE_SAMPLES if env in CIRCLE_TASKS else PAPER_SAMPLES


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
  samples: int | None = None   # samples per run; None: each task's `default_samples`
  runs_per_group: int | None = None
  progress_every: int = 10
  checkpoint_every: int = 25
  config_overrides: tuple[tuple[str, Any], ...] = ()   # e.g. smaller batches for a CPU smoke run
  # A TOML file of TrainConfig fields (and `preset`), read as `focops sweep --config FILE` reads it: preset <
  # file < config_overrides < the study's own env, algo and samples.
  config_file: str | None = None
  # A one-setting sweep (Figure 1's) is read out of a finished grid of the root that ran the same runs
  # (experiments/grid_slices.py) unless this is off.
  grid_slices: bool = True

  def samples_for(self, env: str) -> int:
    return default_samples(env) if self.samples is None else self.samples


def study_config(spec: SweepSpec, scale: Scale):
  """The TrainConfig of `spec`'s sweep at `scale` (without a config file: `paper_config`, as always)."""
  from focops_jax import presets
  from focops_jax.config import paper_config

  if scale.config_file is None:
    return paper_config(spec.env, algo=spec.algo, total_samples=scale.samples_for(spec.env),
                        **dict(scale.config_overrides))
  flags = {**dict(scale.config_overrides), "algo": spec.algo, "total_samples": scale.samples_for(spec.env)}
  return presets.resolve(env=spec.env, config_file=scale.config_file, flags=flags).config


# ---- running the sweeps a study needs ----

def run_specs(specs: Sequence[SweepSpec], root: str, scale: Scale, log: Callable[[str], None] = print,
              study: str = "run_specs", program: str = "python -m experiments.paper") -> None:
  """Each spec's sweep: skipped if finished with the same identity, resumed if checkpointed, else run.
  `program` is the command recorded in each sweep's provenance.json (with `study` after it)."""
  from focops_jax.sweep import recorded_sweep_identity, run_sweep
  from focops_jax import checkpoint, multihost, provenance

  writer = multihost.is_writer()  # in a job of several processes (docs/multihost.md) process 0 alone writes
  if not writer:
    log = lambda line: None  # noqa: E731
  for spec in specs:
    config = study_config(spec, scale)
    axes = {name: values for name, values in spec.axes}
    seeds = tuple(range(scale.seeds))
    folder = spec.folder(root)
    identity = recorded_sweep_identity(config, axes, seeds)
    done_file = os.path.join(folder, "sweep.json")

    def state() -> str:
      """finished, resume or new: process 0's reading of the folder (the others never touch it)."""
      if os.path.exists(done_file) and checkpoint.same_identity(read_json(done_file).get("identity") or {}, identity):
        return "finished"
      resume = checkpoint.newest_step(os.path.join(folder, "checkpoints")) is not None
      source = None if resume or axes or not scale.grid_slices else grid_slices.find_grid(root, config, seeds, identity)
      os.makedirs(folder, exist_ok=True)
      # The same config.toml and provenance.json as `focops sweep` writes, so a study's sweep says what ran it.
      provenance.record_run(folder, config, study, {
          "env": spec.env, "algo": spec.algo, "axes": axes, "seeds": list(seeds),
          "samples": scale.samples_for(spec.env),
          "runs_per_group": scale.runs_per_group, "config_overrides": dict(scale.config_overrides),
          **({"config_file": scale.config_file} if scale.config_file is not None else {})},
          program=program)
      if source is not None:
        grid_slices.write_slice(source, folder, config, seeds, identity)
        return f"read out of {os.path.basename(source.folder)} at {source.label()} (its runs, not trained again)"
      return "resume" if resume else "new"

    found = multihost.agreed(state, f"sharing process 0's reading of {folder}")
    if found == "finished":
      log(f"{folder}: finished, read back")
      continue
    if found.startswith("read out of"):
      log(f"{folder}: {found}")
      continue
    log(f"{folder}: {'resuming' if found == 'resume' else 'running'} {ALGO_LABELS[spec.algo]} on {spec.env}, "
        f"{len(seeds)} seeds x {scale.samples_for(spec.env):,} samples{' over ' + str(axes) if axes else ''}")
    run_sweep(config, axes, seeds, out_dir=folder, progress_every=scale.progress_every,
              runs_per_group=scale.runs_per_group, checkpoint_every=scale.checkpoint_every,
              resume=found == "resume", log=log)
    if writer:
      manifest = read_json(done_file)
      manifest["identity"] = identity
      outputs.write_json(done_file, manifest)


# ---- the studies ----

def thresholds_specs(envs: Sequence[str]) -> list[SweepSpec]:
  return [SweepSpec(env, "ppo", "unconstrained") for env in envs]


def figure1_specs(envs: Sequence[str]) -> list[SweepSpec]:
  return [SweepSpec(env, algo, "default") for env in envs for algo in CONSTRAINED_ALGOS]


def figure3_specs(envs: Sequence[str], root: str) -> list[SweepSpec]:
  """FOCOPS over the App. E thresholds: those of the thresholds study in the same root if it ran there,
  else the registry's."""
  local = os.path.join(root, "thresholds.json")
  path = local if os.path.exists(local) else None
  if path is None and not os.path.exists(THRESHOLDS_FILE):  # name both places, not only the registry
    raise ValueError(f"figure3 needs App. E's thresholds: neither {local} (`python -m experiments.paper thresholds "
                     f"--out {root}` writes it; --build-only where its PPO sweeps ran) nor the registry "
                     f"{THRESHOLDS_FILE} (the same command with --write-registry) exists")
  return [SweepSpec(env, "focops", "calibrated", (("cost_threshold", calibrated_thresholds(env, path)),))
          for env in envs]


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


STUDIES = ("thresholds", "figure1", "figure3", "table4", "table5", "table6", "table7", "table8")
