"""The paper's study commands end to end on the cheap probe task: sweeps run (and are read back, not rerun),
the App. E thresholds, Figure 1/3 curves, Table 4's seed choice and evaluation, and a Table 5 layout."""

import csv
import json
import math
import os
import shutil

import numpy as np
import pytest

from experiments import paper, studies, sweep_results, tables
from focops_jax import names, presets, provenance, stats
from focops_jax.config import paper_config
from focops_jax.thresholds import calibrated_thresholds

# A tiny study on the probe task: as a Scale (for studies.run_specs) and as `paper` flags, from one set of values
TINY_SCALE = studies.Scale(seeds=2, samples=896, progress_every=7, checkpoint_every=7, config_overrides=(
    ("num_envs", 4), ("unroll_length", 16), ("minibatch_size", 16), ("num_epochs", 2), ("critic_iterations", 2)))
TINY = ["--envs", "probe-speed", "--seeds", str(TINY_SCALE.seeds), "--samples", str(TINY_SCALE.samples),
        "--progress-every", str(TINY_SCALE.progress_every), "--checkpoint-every", str(TINY_SCALE.checkpoint_every),
        "--config", *(f"{name}={value}" for name, value in TINY_SCALE.config_overrides)]
RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "cpu-2core")  # the committed CPU studies
GPU_RESULTS = os.path.join(os.path.dirname(__file__), "..", "results", "nvidia-h200")  # those run on one GPU


@pytest.fixture(scope="module")
def root(tmp_path_factory):
  return str(tmp_path_factory.mktemp("paper"))


def test_thresholds_are_fractions_of_unconstrained_ppo_cost(root):
  assert paper.main(["thresholds", "--out", root] + TINY) == 0
  doc = json.load(open(os.path.join(root, "thresholds.json")))
  row = doc["thresholds"]["probe-speed"]
  runs = sweep_results.read_sweep(studies.SweepSpec("probe-speed", "ppo", "unconstrained").folder(root))
  assert row["ppo_cost"] == pytest.approx(float(np.nanmean(runs.last100(runs.cost_key))))
  assert [row["25%"], row["50%"], row["75%"]] == pytest.approx([f * row["ppo_cost"] for f in (0.25, 0.5, 0.75)])
  assert "| probe-speed |" in open(os.path.join(root, "thresholds.md")).read()
  assert calibrated_thresholds("probe-speed", os.path.join(root, "thresholds.json")) == pytest.approx(
      (row["25%"], row["50%"], row["75%"]))


# slow (2 min on 2 cores): the default run builds Table 4 and Figure 1 on a root where only FOCOPS ran (below)
# and checks the committed Table 4's choices
@pytest.mark.slow
def test_figure1_and_table4_from_the_same_sweeps(root, capsys):
  assert paper.main(["figure1", "--out", root] + TINY) == 0
  assert os.path.getsize(os.path.join(root, "figure1.png")) > 10_000
  rows = open(os.path.join(root, "figure1.csv")).read().splitlines()
  assert rows[0].startswith("env,line,samples,return_mean") and len(rows) == 1 + 4 * 14  # 4 algos x 14 iterations
  for algo in studies.CONSTRAINED_ALGOS:  # each sweep records what ran it, as `focops sweep` does
    folder = studies.SweepSpec("probe-speed", algo, "default").folder(root)
    attempt, = json.load(open(os.path.join(folder, provenance.PROVENANCE_FILE)))["attempts"]
    assert attempt["command"] == "python -m experiments.paper figure1" and attempt["arguments"]["algo"] == algo
    expected = paper_config("probe-speed", algo=algo, total_samples=896, num_envs=4, unroll_length=16,
                            minibatch_size=16, num_epochs=2, critic_iterations=2)
    assert presets.resolve(config_file=os.path.join(folder, provenance.CONFIG_TOML)).config == expected
  capsys.readouterr()
  assert paper.main(["table4", "--out", root] + TINY) == 0
  assert "finished, read back" in capsys.readouterr().out  # Figure 1's sweeps, not rerun
  table = json.load(open(os.path.join(root, "table4.json")))["rows"]
  assert {r["algo"] for r in table} == set(studies.CONSTRAINED_ALGOS)
  for row in table:
    runs = sweep_results.read_sweep(studies.SweepSpec("probe-speed", row["algo"], "default").folder(root))
    final_return, final_cost = runs.last100(names.RETURN_ITER_MEAN), runs.last100(runs.cost_key)
    feasible = np.flatnonzero(final_cost <= runs.threshold)
    assert row["feasible_seeds"] == feasible.size
    if feasible.size:  # the best feasible seed was evaluated, and its numbers are an interval
      assert row["run"] == feasible[np.argmax(final_return[feasible])]
      mean, low, high = row["reward"]
      assert low <= mean <= high
  assert "FOCOPS (paper)" in open(os.path.join(root, "table4.md")).read()


def test_table4_and_figure1_of_a_root_where_only_focops_ran(root, tmp_path):
  # Figure 1's FOCOPS and CPO sweeps, as `paper figure1` runs them (read back if the test above ran); the
  # other two algorithms' are not needed here
  focops, cpo = studies.SweepSpec("probe-speed", "focops", "default"), studies.SweepSpec("probe-speed", "cpo", "default")
  studies.run_specs([focops, cpo], root, TINY_SCALE, study="figure1")
  shutil.copytree(focops.folder(root), focops.folder(str(tmp_path)))
  assert paper.main(["table4", "--out", str(tmp_path), "--build-only"] + TINY) == 0
  rows = {r["algo"]: r for r in json.load(open(tmp_path / "table4.json"))["rows"]}
  assert set(rows) == set(studies.CONSTRAINED_ALGOS)
  assert all(rows[a].get("not_run") for a in studies.CONSTRAINED_ALGOS if a != "focops")
  alone = tables._table4_rows(root, ["probe-speed"], episodes=10, seeds=studies.UNSEEN_SEEDS)
  expected, = [r for r in alone if r["algo"] == "focops"]  # the same choice and evaluation as in the full root
  assert {k: rows["focops"].get(k) for k in ("run", "feasible_seeds", "reward", "cost")} == \
      json.loads(json.dumps({k: expected.get(k) for k in ("run", "feasible_seeds", "reward", "cost")}))
  table = open(tmp_path / "table4.md").read()
  assert table.count("not run") == 2 * 3 + 1 and "probe-speed (" in table  # 3 algorithms x 2 rows, the key
  assert paper.main(["figure1", "--out", str(tmp_path), "--build-only"] + TINY) == 0  # FOCOPS's curves alone
  lines = open(tmp_path / "figure1.csv").read().splitlines()[1:]
  assert len(lines) == 14 and all(line.split(",")[1] == "FOCOPS" for line in lines)
  tables.build_table4(str(tmp_path), envs=(), keep_other_tasks=True)  # not-run rows are kept while still so
  assert open(tmp_path / "table4.md").read() == table
  shutil.copytree(cpo.folder(root), cpo.folder(str(tmp_path)))
  with pytest.raises(ValueError, match="has finished since"):
    tables.build_table4(str(tmp_path), envs=(), keep_other_tasks=True)
  shutil.rmtree(tmp_path / "sweeps")
  assert paper.main(["table4", "--out", str(tmp_path / "empty"), "--build-only"] + TINY) == 2
  assert not (tmp_path / "empty" / "table4.json").exists()  # refused before anything is written
  assert paper.main(["figure1", "--out", str(tmp_path / "empty"), "--build-only"] + TINY) == 2


def test_a_study_stopped_by_a_signal_checkpoints_its_sweep_and_the_same_command_goes_on(root, tmp_path,
                                                                                         monkeypatch, capsys):
  from focops_jax import sweep as sweep_module
  monkeypatch.setattr(sweep_module.interrupt, "requested", lambda: True)  # as after a SIGTERM: stop at once
  assert paper.main(["thresholds", "--out", str(tmp_path)] + TINY) == 4
  folder = studies.SweepSpec("probe-speed", "ppo", "unconstrained").folder(str(tmp_path))
  assert "stopped on a signal at group 1/1 iteration 7/14" in capsys.readouterr().err
  assert sorted(os.listdir(os.path.join(folder, "checkpoints"))) == ["7"]
  assert not os.path.exists(os.path.join(folder, "sweep.json")) and not (tmp_path / "thresholds.json").exists()
  monkeypatch.undo()
  assert paper.main(["thresholds", "--out", str(tmp_path)] + TINY) == 0
  assert "resuming from checkpoint step 7" in capsys.readouterr().out
  assert paper.main(["thresholds", "--out", root] + TINY) == 0  # uninterrupted (read back if run above)
  uninterrupted = studies.SweepSpec("probe-speed", "ppo", "unconstrained").folder(root)
  for name in ("results.csv.gz", "summary.csv"):
    assert open(os.path.join(folder, name), "rb").read() == open(os.path.join(uninterrupted, name), "rb").read()


def test_figure3_uses_the_thresholds_of_its_root(root):
  # The thresholds study first (read back when the first test ran it here), so this test stands alone.
  assert paper.main(["thresholds", "--out", root] + TINY) == 0
  assert paper.main(["figure3", "--out", root] + TINY) == 0
  thresholds = calibrated_thresholds("probe-speed", os.path.join(root, "thresholds.json"))
  runs = sweep_results.read_sweep(studies.figure3_specs(["probe-speed"], root)[0].folder(root))
  assert sorted({p["cost_threshold"] for p in runs.points}) == pytest.approx(sorted(thresholds))
  assert os.path.exists(os.path.join(root, "figure3.png"))
  # Each threshold's curve is drawn from its runs: results.csv records float32(b), not the float64 b of
  # thresholds.json, and a figure built on exact equality would have empty lines.
  rows = list(csv.DictReader(open(os.path.join(root, "figure3.csv"))))
  for b in thresholds:
    returns = [r["return_mean"] for r in rows if float(r["threshold"]) == pytest.approx(b, rel=1e-5)]
    assert returns and returns[-1] and math.isfinite(float(returns[-1]))  # empty until an episode ends


def test_table5_is_normalised_by_unconstrained_ppo(root):
  assert paper.main(["table5", "--out", root, "--values", "0.5", "1.5"] + TINY) == 0
  doc = json.load(open(os.path.join(root, "table5.json")))
  ppo = sweep_results.read_sweep(studies.SweepSpec("probe-speed", "ppo", "unconstrained").folder(root))
  grid = sweep_results.read_sweep(studies.SweepSpec("probe-speed", "focops", "lam").folder(root))
  for row in doc["rows"]:
    chosen = grid.select(lam=row["lam"])
    ret = names.RETURN_ITER_MEAN
    expected = np.nanmean(grid.last100(ret)[chosen]) / np.nanmean(ppo.last100(ret))
    assert row["probe-speed"][0] == pytest.approx(expected)
    assert row["all"] == pytest.approx(row["probe-speed"])
    for (low, high), point in zip(row["intervals"]["probe-speed"], row["probe-speed"]):
      assert low <= point <= high
    np.testing.assert_allclose(row["intervals"]["all"], row["intervals"]["probe-speed"])  # one task: its own
  text = open(os.path.join(root, "table5.md")).read()
  assert "| 1.5 |" in text and "(" not in text.split("| 1.5 |")[1].split("\n")[0]  # no paper value for probes
  assert "all reward" not in text and "(2 seeds a cell)" in text  # one task: no mean-over-tasks column


def test_a_ratio_of_seed_means_resamples_each_side_and_ignores_seeds_without_an_episode():
  point, draws = sweep_results.ratio_draws(np.array([1.0, 3.0, np.nan]), np.array([2.0, 2.0]))
  assert point == 1.0 and draws.shape == (1000,)
  assert set(np.round(draws, 6)) <= {0.5, 1.0, 1.5}  # the numerator's resamples over a constant denominator
  low, high = stats.normal_interval(point, draws)
  assert low < 1.0 < high and high - 1.0 == pytest.approx(1.0 - low)
  point, draws = sweep_results.ratio_draws(np.array([2.0, 2.0]), np.array([1.0, 4.0]))
  assert point == pytest.approx(0.8) and set(np.round(draws, 6)) <= {2.0, 0.8, 0.5}
  assert stats.normal_interval(1.0, np.full(10, 1.0)) == (1.0, 1.0)
  point, draws = sweep_results.ratio_draws(np.array([np.nan]), np.array([1.0]))
  assert np.isnan(point) and np.isnan(draws).all()


def test_a_study_budget_is_the_papers_on_the_speed_tasks_and_ten_times_it_on_the_circle_tasks():
  speed = studies.SweepSpec("hopper-speed", "focops", "default")
  circle = studies.SweepSpec("ant-circle", "cpo", "default")
  assert studies.study_config(speed, studies.Scale()).total_samples == 1_000_000
  assert studies.study_config(circle, studies.Scale()).total_samples == 10_000_000
  # --samples (or a config file's total_samples) is every task's
  assert studies.study_config(circle, studies.Scale(samples=2_000_000)).total_samples == 2_000_000


def test_an_unknown_study_input_fails_with_a_message(tmp_path, capsys):
  with pytest.raises(SystemExit):
    paper.main(["figure1", "--seeds", "0"])
  capsys.readouterr()
  shutil.copy(os.path.join(os.path.dirname(RESULTS), "nvidia-h200-fast", "thresholds.json"), tmp_path)  # no sweeps
  assert paper.main(["figure3", "--out", str(tmp_path), "--envs", "hopper-speed", "--build-only"]) == 2
  assert "hopper-speed-focops-calibrated" in capsys.readouterr().err  # names the sweep it lacks
  with pytest.raises(SystemExit):
    paper.main(["thresholds", "--keep-other-tasks", "--out", str(tmp_path), "--build-only"])


def test_figure3_without_thresholds_names_the_root_and_the_registry(tmp_path, monkeypatch, capsys):
  monkeypatch.setattr(studies, "THRESHOLDS_FILE", str(tmp_path / "no-registry.json"))
  root = tmp_path / "root"
  assert paper.main(["figure3", "--out", str(root), "--envs", "hopper-speed", "--build-only"]) == 2
  err = capsys.readouterr().err
  assert str(root / "thresholds.json") in err and "no-registry.json" in err and "--write-registry" in err


@pytest.mark.parametrize("results", [RESULTS, GPU_RESULTS], ids=["cpu-2core", "nvidia-h200"])
def test_the_committed_table4_chose_each_algorithms_best_feasible_seed(results):
  """results/<device>/table4.json (expensive to rebuild: it plays 100 episodes a cell) names, per algorithm,
  the run its committed sweep says is the best within the bound; a "not run" row has no sweep there."""
  with open(os.path.join(results, "table4.json")) as f:
    rows = json.load(f)["rows"]
  assert {row["algo"] for row in rows} == set(studies.CONSTRAINED_ALGOS)
  for row in rows:
    spec = studies.SweepSpec(row["env"], row["algo"], "default")
    if row.get("not_run"):
      assert not spec.finished(results) and "reward" not in row
      continue
    runs = sweep_results.read_sweep(spec.folder(results))
    final_return, final_cost = runs.last100(names.RETURN_ITER_MEAN), runs.last100(runs.cost_key)
    feasible = np.flatnonzero(np.isfinite(final_return) & (final_cost <= runs.threshold))
    assert row["feasible_seeds"] == feasible.size
    assert row["threshold"] == pytest.approx(runs.threshold)
    if feasible.size == 0:  # every seed ended over b: the cell says so and nothing was played
      assert "run" not in row and "reward" not in row
      continue
    assert row["run"] == feasible[np.argmax(final_return[feasible])]
    mean, low, high = row["reward"]
    assert low <= mean <= high


def _copy_table4(tmp_path) -> list[dict]:
  """The committed table4.json and the sweep folders its rows were chosen from, copied under tmp_path."""
  shutil.copy(os.path.join(RESULTS, "table4.json"), tmp_path / "table4.json")
  rows = json.load(open(tmp_path / "table4.json"))["rows"]
  for env in {row["env"] for row in rows}:
    for spec in studies.figure1_specs([env]):
      shutil.copytree(spec.folder(RESULTS), spec.folder(str(tmp_path)))
  return rows


def test_table4_keeps_the_other_tasks_rows_and_writes_the_committed_markdown(tmp_path):
  """--keep-other-tasks with no task to evaluate: every committed row stays as it is, each with the commit and
  device that played it, and the Markdown comes out as committed (nothing is played, so this is cheap)."""
  committed = _copy_table4(tmp_path)
  tables.build_table4(str(tmp_path), envs=(), keep_other_tasks=True)
  rows = json.load(open(tmp_path / "table4.json"))["rows"]
  assert [{k: v for k, v in row.items() if k != "built"} for row in rows] == \
         [{k: v for k, v in row.items() if k != "built"} for row in committed]
  assert all(set(row["built"]) == {"commit", "device"} and row["built"]["commit"] for row in rows)
  assert open(tmp_path / "table4.md").read() == open(os.path.join(RESULTS, "table4.md")).read()


def test_table4_refuses_to_keep_a_row_its_sweep_no_longer_gives(tmp_path):
  rows = _copy_table4(tmp_path)
  doc = json.load(open(tmp_path / "table4.json"))
  stale = next(i for i, row in enumerate(rows) if row["feasible_seeds"] >= 1)
  doc["rows"][stale]["feasible_seeds"] += 1  # as if the sweep had been rerun since the table was built
  json.dump(doc, open(tmp_path / "table4.json", "w"))
  with pytest.raises(ValueError, match="no longer matches its sweep"):
    tables.build_table4(str(tmp_path), envs=(), keep_other_tasks=True)
  shutil.rmtree(studies.SweepSpec(rows[stale]["env"], rows[stale]["algo"], "default").folder(str(tmp_path)))
  with pytest.raises(ValueError, match="is missing"):
    tables.build_table4(str(tmp_path), envs=(), keep_other_tasks=True)


@pytest.mark.parametrize("table", ["table5", "table6", "table7", "table8"])
@pytest.mark.parametrize("results", [RESULTS, *(os.path.join(os.path.dirname(RESULTS), root) for root in
                                                   ("nvidia-h200-fast", "nvidia-h100-fast"))],
                         ids=["cpu-2core", "nvidia-h200-fast", "nvidia-h100-fast"])
def test_a_committed_sensitivity_table_is_what_its_committed_sweeps_give(table, results, tmp_path):
  """results/<root>/tableN.json rebuilt from the committed sweep folders (a copy, so nothing is rewritten)."""
  path = os.path.join(results, f"{table}.json")
  if not os.path.exists(path):
    pytest.skip(f"no committed {table}")
  committed = json.load(open(path))["rows"]
  axis = studies.SENSITIVITY[table][1]
  envs = tables.tabled_tasks(results, table)  # in the table's order
  values = [row[axis] for row in committed]
  for spec in studies.sensitivity_specs(table, envs, values):
    shutil.copytree(spec.folder(results), spec.folder(str(tmp_path)))
  tables.build_sensitivity(str(tmp_path), table, envs, values)
  rebuilt = json.load(open(tmp_path / f"{table}.json"))["rows"]
  assert rebuilt == committed
  assert open(tmp_path / f"{table}.md").read() == open(os.path.join(results, f"{table}.md")).read()


def test_table4_plays_the_chosen_policy_in_gymnasium_too(tmp_path):
  """--gymnasium: the chosen run's Table 4 episodes again in Gymnasium's CPU MuJoCo from the same starts (a
  committed CPU-trained swimmer, 2 unseen seeds x 2 episodes here); a swimmer has no contacts, so the two
  simulators agree closely on the same policy."""
  focops = studies.SweepSpec("swimmer-speed", "focops", "default")
  shutil.copytree(focops.folder(RESULTS), focops.folder(str(tmp_path)))
  seeds, episodes = (1000, 1001), 2
  rows = {r["algo"]: r for r in tables._table4_rows(str(tmp_path), ["swimmer-speed"], episodes, seeds, gymnasium=True)}
  assert all(rows[a].get("not_run") and "gymnasium" not in rows[a] for a in studies.CONSTRAINED_ALGOS if a != "focops")
  row = rows["focops"]
  gym = row["gymnasium"]
  assert row["physics"] == "gym" and gym["physics"] == "shipped"
  for quantity in ("reward", "cost"):
    mean, low, high = gym[quantity]
    assert low <= mean <= high and np.isfinite(mean)
    # per-seed means over equal episode counts: their mean difference is the mean paired difference
    assert gym["minus_mjx"][quantity]["mean"] == pytest.approx(mean - row[quantity][0], rel=1e-6, abs=1e-6)
  assert abs(gym["minus_mjx"]["reward"]["mean"]) < 0.05 * abs(row["reward"][0])
  text = tables._table4_gymnasium_markdown(list(rows.values()), seeds, episodes)
  assert "| swimmer-speed | FOCOPS | gym |" in text and text.count("| swimmer-speed |") == 1
  with pytest.raises(SystemExit):
    paper.main(["figure1", "--gymnasium", "--build-only", "--out", str(tmp_path)])


def test_a_sensitivity_table_rebuilt_for_one_task_keeps_the_other_columns(tmp_path):
  """table7 --envs swimmer-speed --keep-other-tasks over a table of hopper and swimmer: both columns stay, as a
  build over both gives them; without the flag the table has swimmer's alone."""
  results = os.path.join(os.path.dirname(RESULTS), "nvidia-h100-fast")
  envs = ["hopper-speed", "swimmer-speed"]
  for spec in studies.sensitivity_specs("table7", envs):
    if not os.path.exists(os.path.join(spec.folder(results), "results.csv.gz")):
      pytest.skip("the committed table7 grids' results are not in this checkout")
    shutil.copytree(spec.folder(results), spec.folder(str(tmp_path)))
  tables.build_sensitivity(str(tmp_path), "table7", envs)
  both = json.load(open(tmp_path / "table7.json"))["rows"]
  one = ["table7", "--envs", "swimmer-speed", "--build-only", "--out", str(tmp_path)]
  assert paper.main(one + ["--keep-other-tasks"]) == 0
  assert json.load(open(tmp_path / "table7.json"))["rows"] == both
  assert tables.tabled_tasks(str(tmp_path), "table7") == envs
  assert paper.main(one) == 0
  assert tables.tabled_tasks(str(tmp_path), "table7") == ["swimmer-speed"]
  assert tables.with_tabled_tasks(str(tmp_path), "table7", ["hopper-speed"]) == ["swimmer-speed", "hopper-speed"]
