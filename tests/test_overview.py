"""experiments.overview: the table over sweep folders reads what the folders say (grid points, start mode,
the PPO normalisation), refuses unfinished sweeps, and the committed overview is what the folders give."""

import csv
import json
import math
import os

import pytest

from experiments import overview
from focops_jax.stats import bootstrap_mean_ci

RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "cpu-2core")
GPU_RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "nvidia-h200")
GPU_FAST_RESULTS = os.path.join(os.path.dirname(GPU_RESULTS), "nvidia-h200-fast")  # Table 5 under fast physics
H100_FAST_RESULTS = os.path.join(os.path.dirname(GPU_RESULTS), "nvidia-h100-fast")  # Tables 6-8 under fast physics


def _sweep(root, name, algo, returns, costs, *, threshold=10.0, stagger=True, axis=None, status="ok", wall=None):
  folder = root / "sweeps" / name
  folder.mkdir(parents=True)
  config = {"env": "probe-speed", "algo": algo}
  if stagger is not None:  # None: a sweep from before the option existed
    config["stagger_episodes"] = stagger
  axes = {axis[0]: sorted(set(axis[1]))} if axis else {}
  manifest = {"config": config, "axes": axes, "wall_s": 12.5, "compile_s": 2.0, "device": "CPU test",
              "commit": "abc1234", **(wall or {})}
  (folder / "sweep.json").write_text(json.dumps(manifest))
  columns = ["run", "env", "algo", "cost_threshold", "seed", "last100_return", "last100_cost", "status"]
  columns += [axis[0]] if axis else []
  with open(folder / "summary.csv", "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=columns)
    writer.writeheader()
    for i, (ret, cost) in enumerate(zip(returns, costs)):
      row = {"run": i, "env": "probe-speed", "algo": algo, "cost_threshold": threshold, "seed": i % 2,
             "last100_return": ret, "last100_cost": cost, "status": status}
      if axis:
        row[axis[0]] = axis[1][i]
      writer.writerow(row)


def test_entries_per_grid_point_normalised_by_the_tasks_ppo(tmp_path):
  _sweep(tmp_path, "ppo", "ppo", [100.0, 120.0], [30.0, 34.0], stagger=None)
  _sweep(tmp_path, "focops", "focops", [50.0, 70.0, 90.0, 110.0], [8.0, 12.0, 9.0, 11.0],
         axis=("lam", [0.5, 0.5, 1.5, 1.5]))
  rows = overview.write_overview(str(tmp_path))
  assert [(r["algo"], r["point"]) for r in rows] == [("ppo", ""), ("focops", "lam=0.5"), ("focops", "lam=1.5")]
  ppo, low_lam, high_lam = rows
  assert ppo["episode_start"] == "together" and low_lam["episode_start"] == "staggered"
  assert low_lam["seeds"] == 2 and low_lam["return"] == pytest.approx(60.0)
  assert (low_lam["return"], low_lam["return_low"], low_lam["return_high"]) == bootstrap_mean_ci([50.0, 70.0])
  assert low_lam["cost_over_b"] == pytest.approx(1.0) and high_lam["cost_over_b"] == pytest.approx(1.0)
  assert high_lam["return_over_ppo"] == pytest.approx(100.0 / 110.0) and ppo["return_over_ppo"] == 1.0
  for name in ("overview.md", "overview.csv", "overview.png"):
    assert (tmp_path / name).stat().st_size > 0
  assert "| probe-speed | focops | `sweeps/focops` | lam=1.5 | staggered | 2 |" in (tmp_path / "overview.md").read_text()


def test_two_ppo_sweeps_of_a_task_leave_the_normalisation_empty(tmp_path):
  _sweep(tmp_path, "ppo-a", "ppo", [100.0], [30.0])
  _sweep(tmp_path, "ppo-b", "ppo", [200.0], [30.0])
  _sweep(tmp_path, "cpo", "cpo", [80.0], [9.0])
  rows = overview.table_rows(overview.collect(str(tmp_path)))
  assert all(math.isnan(r["return_over_ppo"]) for r in rows)  # the PPO sweeps too: neither is the reference


def test_a_resumed_sweeps_wall_time_covers_all_its_processes_or_is_marked_a_lower_bound(tmp_path):
  _sweep(tmp_path, "ppo", "ppo", [100.0], [30.0], wall={"resumed_from_step": None, "wall_s_all_segments": 12.5})
  _sweep(tmp_path, "cpo", "cpo", [80.0], [9.0], wall={"resumed_from_step": 24, "wall_s_all_segments": 40.0})
  _sweep(tmp_path, "focops", "focops", [90.0], [9.0], wall={"resumed_from_step": 24})  # from before the total
  rows = {r["algo"]: r for r in overview.write_overview(str(tmp_path))}
  assert (rows["ppo"]["wall_s"], rows["ppo"]["wall_complete"]) == (12.5, True)
  assert (rows["cpo"]["wall_s"], rows["cpo"]["wall_complete"]) == (40.0, True)
  assert (rows["focops"]["wall_s"], rows["focops"]["wall_complete"]) == (12.5, False)
  lines = {line.split(" | ")[1]: line for line in (tmp_path / "overview.md").read_text().splitlines()
           if line.startswith("| probe-speed")}
  assert "| 40 (2) |" in lines["cpo"] and "| ≥ 12 (2) |" in lines["focops"] and "| 12 (2) |" in lines["ppo"]


def test_a_sweep_resumed_on_another_machine_names_every_device_it_ran_on(tmp_path):
  _sweep(tmp_path, "ppo", "ppo", [100.0], [30.0])
  _sweep(tmp_path, "cpo", "cpo", [80.0], [9.0])
  attempts = [{"device": "CPU AMD EPYC (2 cores)"}, {"device": "NVIDIA H100 80GB HBM3"},
              {"device": "NVIDIA H100 80GB HBM3"}]
  (tmp_path / "sweeps" / "cpo" / "provenance.json").write_text(json.dumps({"attempts": attempts}))
  rows = {r["algo"]: r for r in overview.write_overview(str(tmp_path))}
  assert rows["cpo"]["device"] == "CPU AMD EPYC (2 cores) + NVIDIA H100 80GB HBM3"
  assert rows["ppo"]["device"] == "CPU test"  # no provenance.json: the manifest's


def test_unfinished_sweeps_and_empty_roots_are_refused(tmp_path, capsys):
  assert overview.main([str(tmp_path)]) == 2
  assert "no sweep folders" in capsys.readouterr().err
  _sweep(tmp_path, "cpo", "cpo", [80.0, 90.0], [9.0, 9.5], status="nonfinite")
  assert overview.main([str(tmp_path), "--no-plot"]) == 2
  assert "did not finish" in capsys.readouterr().err
  assert not (tmp_path / "overview.md").exists()


@pytest.mark.parametrize("results", [RESULTS, GPU_RESULTS, GPU_FAST_RESULTS, H100_FAST_RESULTS],
                         ids=["cpu-2core", "nvidia-h200", "nvidia-h200-fast", "nvidia-h100-fast"])
def test_the_committed_overview_is_what_the_committed_sweeps_give(results):
  rows = overview.table_rows(overview.collect(results))
  with open(os.path.join(results, "overview.csv"), newline="") as f:
    committed = list(csv.DictReader(f))
  name = os.path.relpath(results, os.path.join(os.path.dirname(__file__), ".."))
  assert [(r["task"], r["algo"], r["folder"]) for r in committed] == [(r["task"], r["algo"], r["folder"]) for r in rows], \
      f"{name}/overview.* is stale: rerun python -m experiments.overview {name}"
  for old, new in zip(committed, rows):
    assert float(old["return"]) == pytest.approx(new["return"]) and float(old["cost"]) == pytest.approx(new["cost"])
