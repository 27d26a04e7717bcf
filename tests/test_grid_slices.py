"""A Figure 1 sweep read out of a finished Tables 5-8 grid (experiments/grid_slices.py), on a committed grid:
Table 5's FOCOPS hopper-speed lambda grid (100 runs, policies kept), whose lambda = 1.5 runs are Figure 1's
FOCOPS sweep under the same physics. No training: a study that would train fails the test."""

import csv
import json
import os
import shutil

import numpy as np
import pytest

from experiments import grid_slices, overview
from experiments.studies import Scale, SweepSpec, run_specs, study_config
from experiments.sweep_results import read_sweep
from focops_jax.saved_policy import load_run_policy
from focops_jax.sweep import recorded_sweep_identity

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRID = os.path.join(REPO, "results", "nvidia-h200-fast", "sweeps", "hopper-speed-focops-lam")
FIGURE1_FOCOPS = SweepSpec("hopper-speed", "focops", "default")
FAST = (("physics", "fast"),)


class Trained(Exception):
  pass


@pytest.fixture
def root(tmp_path, monkeypatch):
  """A study root holding a copy of the grid; any sweep that would train raises `Trained`."""
  if not os.path.exists(os.path.join(GRID, "policies", "group_000.npz")):
    pytest.skip("the committed grid's policies are not in this checkout")
  shutil.copytree(GRID, tmp_path / "sweeps" / os.path.basename(GRID))

  def train(*args, **kwargs):
    raise Trained()

  monkeypatch.setattr("focops_jax.sweep.run_sweep", train)
  return str(tmp_path)


def _identity(config, seeds):
  return recorded_sweep_identity(config, {}, seeds)


def _summary(folder):
  with open(os.path.join(folder, "summary.csv")) as f:
    return list(csv.DictReader(f))


def test_figure1_sweep_is_read_out_of_the_grid_not_trained(root):
  run_specs([FIGURE1_FOCOPS], root, Scale(config_overrides=FAST), log=lambda line: None)
  folder = FIGURE1_FOCOPS.folder(root)
  grid = os.path.join(root, "sweeps", os.path.basename(GRID))
  with open(os.path.join(folder, "sweep.json")) as f:
    manifest = json.load(f)
  grid_runs = [int(i) for i in read_sweep(grid).select(lam=1.5)]
  assert manifest["derived_from"] == {"sweep": os.path.basename(GRID), "point": {"lam": 1.5}, "runs": grid_runs}
  assert manifest["axes"] == {} and manifest["seeds"] == list(range(10)) and manifest["num_runs"] == 10
  assert manifest["wall_s_all_segments"] == 0.0  # the grid's sweep.json counts the time
  # The summary is the grid's at lambda = 1.5, value for value (the grid's axis column moves among the rest).
  expected = [row for row in _summary(grid) if float(row["lam"]) == 1.5]
  derived = _summary(folder)
  assert [{k: v for k, v in row.items() if k != "run"} for row in derived] == \
      [{k: row[k] for k in derived[0] if k != "run"} for row in expected]
  sweep = read_sweep(folder)
  assert [p["seed"] for p in sweep.points] == list(range(10))
  np.testing.assert_array_equal(sweep.metrics["nu"], read_sweep(grid).metrics["nu"][grid_runs])
  for run, grid_run in enumerate(grid_runs):
    ours, theirs = load_run_policy(folder, run), load_run_policy(grid, grid_run)
    np.testing.assert_array_equal(ours["obs_mean"], theirs["obs_mean"])
    np.testing.assert_array_equal(ours["policy"]["params"]["log_std"], theirs["policy"]["params"]["log_std"])
  # The study reads it back as finished; the overview lists the grid's entries only.
  run_specs([FIGURE1_FOCOPS], root, Scale(config_overrides=FAST), log=lambda line: None)
  assert all("focops-default" not in entry.folder for entry in overview.collect(root))


def test_only_the_same_runs_are_read_out(root):
  seeds = tuple(range(10))
  config = study_config(FIGURE1_FOCOPS, Scale(config_overrides=FAST))
  found = grid_slices.find_grid(root, config, seeds[:3], _identity(config, seeds[:3]))
  assert found is not None and found.point == {"lam": 1.5} and len(found.runs) == 3  # fewer seeds: a subset
  for other in (config.replace(physics="gym"), config.replace(total_samples=500_000), config.replace(nu_max=3.0),
                config.replace(algo="ppo_lagrangian")):
    assert grid_slices.find_grid(root, other, seeds, _identity(other, seeds)) is None, other
  assert grid_slices.find_grid(root, config, tuple(range(11)), _identity(config, tuple(range(11)))) is None
  os.remove(os.path.join(root, "sweeps", os.path.basename(GRID), "policies", "group_000.npz"))
  assert grid_slices.find_grid(root, config, seeds, _identity(config, seeds)) is None  # Table 4 needs them


def test_no_grid_slices_trains(root):
  with pytest.raises(Trained):
    run_specs([FIGURE1_FOCOPS], root, Scale(config_overrides=FAST, grid_slices=False), log=lambda line: None)


def test_a_grid_over_an_axis_the_config_leaves_unset_is_passed_over(root):
  """Figure 3's grid runs FOCOPS over cost_threshold, which Figure 1's config leaves None (its b comes from the
  thresholds file): a study root holding one (sorted first) still finds the lambda grid."""
  seeds = tuple(range(10))
  config = study_config(FIGURE1_FOCOPS, Scale(config_overrides=FAST))
  assert config.cost_threshold is None
  figure3 = os.path.join(root, "sweeps", "hopper-speed-focops-calibrated")
  shutil.copytree(os.path.join(root, "sweeps", os.path.basename(GRID)), figure3)
  path = os.path.join(figure3, "sweep.json")
  with open(path) as f:
    manifest = json.load(f)
  manifest["axes"] = {"cost_threshold": [10.0, 20.0, 30.0]}
  with open(path, "w") as f:
    json.dump(manifest, f)
  found = grid_slices.find_grid(root, config, seeds, _identity(config, seeds))
  assert found is not None and found.folder.endswith(os.path.basename(GRID)) and found.point == {"lam": 1.5}
