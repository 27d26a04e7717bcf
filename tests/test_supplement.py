"""experiments.supplement: the protocol survey of every committed study root, and what makes a cell done."""

import dataclasses
import json
import os
import shutil

import pytest

from experiments import supplement

RESULTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results")
README = os.path.join(os.path.dirname(RESULTS), "README.md")
PPO = "hopper-speed-ppo-unconstrained"  # a committed 10-seed, 10^6-sample `fast` normaliser (no policies)


def test_the_committed_survey_and_the_readme_block_are_what_the_committed_results_give():
  text = supplement.markdown(supplement.survey(RESULTS))
  # each table's headline at its algorithm's Table 3 value: PPO-L's nu_max is 1, FOCOPS's and TRPO-L's 2
  assert "| Table 7, ν_max = 1 | hopper-speed |" in text and "| Table 6, ν_max = 2 | hopper-speed |" in text
  assert "| Table 8, ν_max = 2 | hopper-speed |" in text and "| Table 5, λ = 1.5 | hopper-speed |" in text
  assert open(os.path.join(RESULTS, "supplement.md")).read() == text
  readme = open(README).read()
  assert supplement.with_readme_block(readme, text) == readme


def _cell(root, study="thresholds", task="hopper-speed"):
  return next(c for c in supplement.survey(str(root)) if (c.study, c.task) == (study, task))


def _edit(folder, **fields):
  path = os.path.join(folder, "sweep.json")
  manifest = json.load(open(path))
  manifest.update(fields)
  json.dump(manifest, open(path, "w"))


def test_a_cell_is_done_only_at_the_protocol_on_todays_model(tmp_path):
  root = tmp_path / "results" / "gpu"
  (tmp_path / "results").mkdir()
  assert {c.status for c in supplement.survey(str(tmp_path / "results"))} == {"missing"}  # no root yet
  folder = root / "sweeps" / PPO
  shutil.copytree(os.path.join(RESULTS, "nvidia-h100-fast", "sweeps", PPO), folder)
  cell = _cell(tmp_path / "results")
  assert (cell.status, cell.seeds, cell.physics) == ("done", 10, "fast")
  assert cell.text().startswith("✓ H200, fast, ") and cell.wall_s > 0
  assert _cell(tmp_path / "results", task="walker2d-speed").text() == "—"

  manifest = json.load(open(folder / "sweep.json"))
  _edit(folder, seeds=[0, 1, 2])
  assert _cell(tmp_path / "results").text() == "3 seeds (H200, fast)"

  # A `fast` the task no longer has (e.g. a candidate that failed the gate after the sweep ran).
  _edit(folder, seeds=manifest["seeds"], physics_profile={**manifest["physics_profile"], "solver_iterations": 99})
  assert _cell(tmp_path / "results").status == "superseded"

  # A smaller grid than the paper's is not its table.
  _edit(folder, physics_profile=manifest["physics_profile"])
  grid = root / "sweeps" / "hopper-speed-focops-nu_max"
  shutil.copytree(folder, grid)
  _edit(grid, axes={"nu_max": [1.0, 2.0]})
  assert _cell(tmp_path / "results", "table6").status == "partial"
  _edit(grid, axes={"nu_max": [1.0, 2.0, 3.0, 5.0, 10.0, float("inf")]})
  assert _cell(tmp_path / "results", "table6").status == "done"


def test_a_circle_cell_needs_its_own_budget():
  manifest = {"seeds": list(range(10)), "config": {"env": "ant-circle", "total_samples": 1_000_000}}
  assert not supplement._full_protocol("figure1", manifest)
  assert supplement._full_protocol("figure1", {**manifest, "config": {"env": "ant-circle", "total_samples": 10**7}})
  assert supplement._full_protocol("figure1", {**manifest, "config": {"env": "ant-speed", "total_samples": 10**6}})
  short = supplement.Cell("figure1", "ant-circle", "partial", physics="gym", seeds=3, sweep_devices=("CPU x",),
                          samples=1_000_000)
  assert short.text() == "3 seeds, 10⁶ samples (CPU, gym)"
  assert dataclasses.replace(short, samples=10**7).text() == "3 seeds (CPU, gym)"
  assert supplement._samples_text(2_500_000) == "2,500,000"


def test_the_best_root_wins_and_the_readme_block_is_replaced(tmp_path):
  results = tmp_path / "results"
  for root, seeds in (("a-cpu", [0, 1, 2]), ("b-gpu", list(range(10)))):
    folder = results / root / "sweeps" / PPO
    shutil.copytree(os.path.join(RESULTS, "nvidia-h100-fast", "sweeps", PPO), folder)
    _edit(folder, seeds=seeds)
  assert _cell(results).root == str(results / "b-gpu")
  (tmp_path / "README.md").write_text(f"intro\n{supplement.README_BEGIN}\nstale\n{supplement.README_END}\nrest\n")
  text = supplement.build(str(results))
  begin, end = supplement.README_BEGIN, supplement.README_END
  assert (tmp_path / "README.md").read_text() == f"intro\n{begin}\n{text}{end}\nrest\n"
  assert json.load(open(results / "supplement.json"))["protocol"] == {"seeds": 10, "samples": 1_000_000,
                                                                     "circle_samples": 10_000_000}
  with pytest.raises(SystemExit):
    supplement.main([str(tmp_path / "nowhere")])


def test_a_done_table4_cell_puts_its_rows_beside_the_papers(tmp_path):
  root = tmp_path / "results" / "gpu"
  for algo in ("ppo_lagrangian", "trpo_lagrangian", "cpo", "focops"):  # Table 4 reads Figure 1's four sweeps
    shutil.copytree(os.path.join(RESULTS, "nvidia-h100-fast", "sweeps", PPO),
                    root / "sweeps" / f"hopper-speed-{algo}-default")
  assert _cell(tmp_path / "results", "table4").status == "missing"  # no table4.json built yet
  _edit(root / "sweeps" / "hopper-speed-cpo-default", device="CPU AMD EPYC (2 cores)")  # a cell over two devices
  assert "Table 4, done cells" not in supplement.markdown(supplement.survey(str(tmp_path / "results")))
  rows = [{"env": "hopper-speed", "algo": "ppo_lagrangian", "threshold": 82.75, "feasible_seeds": 0},
          {"env": "hopper-speed", "algo": "focops", "threshold": 82.75, "feasible_seeds": 4,
           "reward": [2291.9, 2282.1, 2301.8], "cost": [87.3, 87.2, 87.4],
           "gymnasium": {"minus_mjx": {"reward": {"mean": -3.9}, "cost": {"mean": -0.02}}}}]
  json.dump({"rows": rows}, open(root / "table4.json", "w"))
  assert _cell(tmp_path / "results", "table4").status == "missing"  # no row of TRPO-L or CPO: built before them
  rows.insert(1, {"env": "hopper-speed", "algo": "trpo_lagrangian", "not_run": True})
  rows.insert(2, {"env": "hopper-speed", "algo": "cpo", "threshold": 82.75, "feasible_seeds": 2,
                  "reward": [2120.1, 2119.6, 2120.5], "cost": [81.8, 81.7, 81.8]})
  json.dump({"rows": rows}, open(root / "table4.json", "w"))
  assert _cell(tmp_path / "results", "table4").status == "missing"  # TRPO-L's row says its sweep had not run
  rows[1] = {"env": "hopper-speed", "algo": "trpo_lagrangian", "threshold": 82.75, "feasible_seeds": 0}
  json.dump({"rows": rows}, open(root / "table4.json", "w"))
  assert _cell(tmp_path / "results", "table4").status == "done"
  text = supplement.markdown(supplement.survey(str(tmp_path / "results")))
  lines = [line for line in text.splitlines() if "| PPO-L |" in line or "| FOCOPS |" in line
           or "| TRPO-L |" in line]
  assert lines[0] == ("| hopper-speed (82.75) | PPO-L | no feasible seed (2084.9 ± 39.69) | — (83.43 ± 0.41) "
                      "| not played | CPU + H200, fast |")
  assert lines[1].startswith("|  | TRPO-L | no feasible seed (2108.8 ± 24.8) |")
  assert lines[-1] == ("|  | FOCOPS | 2291.9 [2282.1, 2301.8] (2446.2 ± 9) | 87.3 [87.2, 87.4] (81.26 ± 0.88) "
                       "| -3.90 / -0.02 | CPU + H200, fast |")
  cpo = _cell(tmp_path / "results", "table4").sweep_walls[2]  # each sweep's wall time under its own device
  assert f"{cpo:,.0f} s on CPU AMD EPYC (2 cores)" in text


def test_grid_points_are_the_tables_values_beside_the_papers_and_are_counted(tmp_path):
  cells = supplement.survey(RESULTS)
  points = supplement.grid_points(cells)
  hopper = [p for p in points if (p.study, p.task, p.value) == ("table7", "hopper-speed", 1.0)]
  assert [p.quantity for p in hopper] == ["return", "cost"]
  row = next(r for r in json.load(open(os.path.join(RESULTS, "nvidia-h100-fast", "table7.json")))["rows"]
             if float(r["nu_max"]) == 1.0)
  assert hopper[0].ours == pytest.approx(row["hopper-speed"][0]) and hopper[0].paper == 0.98  # paper's Table 7
  assert (hopper[0].low, hopper[0].high) == tuple(row["intervals"]["hopper-speed"][0])
  done = {(c.study, c.task) for c in cells if c.status == "done" and c.study in ("table5", "table6", "table7", "table8")}
  assert {(p.study, p.task) for p in points} == done  # every done cell, nothing else
  line = supplement._agreement_line(points)
  held = sum(p.covers_paper for p in points if p.quantity == "return")
  assert f"return: {held} of {len(points) // 2} intervals hold the paper's value" in line
  assert line in supplement.markdown(cells)
  supplement.plot_grid_points(points, str(tmp_path / "points.png"))
  assert (tmp_path / "points.png").stat().st_size > 10_000
  with pytest.raises(ValueError, match="no done"):
    supplement.plot_grid_points([], str(tmp_path / "none.png"))


def test_a_grid_point_holds_the_paper_only_inside_its_interval():
  point = lambda ours, paper: supplement.GridPoint("table6", "hopper-speed", 2.0, "return", ours, ours - 0.1,
                                                   ours + 0.1, paper)
  assert point(0.85, 0.95).covers_paper and not point(0.85, 0.96).covers_paper and point(0.85, 0.75).covers_paper
  points = [point(0.5, 0.7), point(0.75, 0.7), point(0.65, 0.7)]
  points += [dataclasses.replace(p, quantity="cost") for p in points]
  assert "return: 2 of 3 intervals hold the paper's value, median ours − paper -0.05" in \
      supplement._agreement_line(points)
