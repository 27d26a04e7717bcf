"""Sweeps: a vmapped grid equals its runs made one by one, compiles once, and writes tidy results."""

import csv
import gzip
import math
import os
import re
import shutil

import jax
import numpy as np
import pytest

from focops_jax import grid, names, progress, sweep_files
from focops_jax.cli import SweepArgs, sweep_plan
from focops_jax.config import TrainConfig
from focops_jax.sweep import last_episodes_mean, run_sweep
from focops_jax.train import make_train

CONFIG = TrainConfig(env="probe-speed", num_envs=4, unroll_length=32, minibatch_size=32, num_epochs=2,
                     total_samples=128 * 6)
AXES = {"lam": (0.5, 2.0), "nu_max": (0.0, float("inf"))}
SEEDS = (0, 3)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
  out = tmp_path_factory.mktemp("sweep")
  result = run_sweep(CONFIG, AXES, SEEDS, out_dir=str(out), progress_every=2, log=PROGRESS.append)
  return result, out


PROGRESS: list[str] = []


def test_grid_compiles_once_and_covers_the_cartesian_product(swept):
  result, _ = swept
  assert result.traces == 1
  assert len(result.points) == 2 * 2 * 2
  assert {(p["lam"], p["nu_max"], p["seed"]) for p in result.points} == {
      (l, n, s) for l in AXES["lam"] for n in AXES["nu_max"] for s in SEEDS}
  assert result.metrics["samples"].shape == (8, CONFIG.num_iterations)


def test_grid_runs_equal_the_same_runs_made_one_by_one(swept):
  result, _ = swept
  trainer = make_train(CONFIG)
  base = trainer.hparams()
  for run in (0, 3, 5):
    hp = grid.stack_hparams(base, [result.points[run]])
    hp = jax.tree.map(lambda x: x[0], hp)
    _, single = trainer.train(None, hp)
    for name in (names.RETURN_ITER_MEAN, "nu", "kl", "policy_loss", "value_loss"):
      np.testing.assert_allclose(result.metrics[name][run], np.asarray(single[name]), rtol=2e-4, atol=2e-5,
                                 err_msg=f"run {run} {name}")


def test_grid_points_differ_where_their_hyperparameters_do(swept):
  result, _ = swept
  # nu_max = 0 pins nu at 0; nu_max = inf lets it grow (the probe starts above its threshold? it may not):
  nu = result.metrics["nu"]
  pinned = [i for i, p in enumerate(result.points) if p["nu_max"] == 0.0]
  assert np.all(nu[pinned] == 0.0)
  # different seeds give different trajectories
  a, b = result.points.index({"lam": 0.5, "nu_max": 0.0, "seed": 0}), result.points.index(
      {"lam": 0.5, "nu_max": 0.0, "seed": 3})
  assert not np.allclose(result.metrics["policy_loss"][a], result.metrics["policy_loss"][b])


def test_tidy_csv_has_a_row_per_run_and_iteration_with_every_hyperparameter(swept):
  result, out = swept
  assert sorted(p for p in os.listdir(out) if p.startswith("results")) == ["results.csv.gz"]
  with sweep_files.open_results(out) as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == 8 * CONFIG.num_iterations
  for column in ("run", "lam", "nu_max", "seed", "delta", "iteration", "samples", names.RETURN_ITER_MEAN,
                 names.COST_DISCOUNTED_ITER_MEAN, names.COST_UNDISCOUNTED_ITER_MEAN, "nu"):
    assert column in rows[0]
  run5 = [r for r in rows if r["run"] == "5"]
  assert float(run5[0]["lam"]) == result.points[5]["lam"]
  assert [int(r["iteration"]) for r in run5] == list(range(1, CONFIG.num_iterations + 1))
  with open(os.path.join(out, "summary.csv")) as f:
    summary = list(csv.DictReader(f))
  assert len(summary) == 8 and float(summary[2]["nu_max"]) == result.points[2]["nu_max"]


def test_csvs_hold_the_values_set_and_summary_puts_the_swept_columns_first(swept):
  _, out = swept
  with sweep_files.open_results(out) as f:
    row = next(csv.DictReader(f))
  with open(os.path.join(out, "summary.csv")) as f:
    header, first = list(csv.reader(f))[:2]
  summary = dict(zip(header, first))
  for values in (row, summary):  # the float32 HParams as the decimals set, not 0.99000001 / 0.00030000001
    assert (values["gamma"], values["policy_lr"], values["l2_coef"], values["lam"]) == ("0.99", "0.0003", "0.001",
                                                                                        "0.5")
  assert header[:4] == ["run", "lam", "nu_max", "seed"]


def test_progress_reports_the_summary_statistic_of_the_iterations_so_far(swept):
  result, _ = swept
  lines = [line for line in PROGRESS if line.startswith("group 1/1 iter ")]
  assert [line.split(":")[0] for line in lines] == [f"group 1/1 iter {i}/6" for i in (2, 4, 6)]
  m = result.metrics
  shown = [line.split(f"{names.RETURN_LAST100} ")[1].split(" ")[0] for line in lines]
  per_run = [[last_episodes_mean(r[:done], e[:done]) for r, e in zip(m[names.RETURN_ITER_MEAN], m["episodes_finished"])]
             for done in (2, 4, 6)]
  # 100-step episodes at 32 steps per iteration end in iterations 4 and 7: none in the first chunk, and
  # none in the last either, where the line must still show the mean so far.
  assert shown[0] == "n/a" and np.isnan(per_run[0]).all()
  for text, expected in zip(shown[1:], per_run[1:]):
    assert float(text) == pytest.approx(np.mean(expected), abs=0.006)  # printed with 2 decimals


def test_results_are_gzip_and_the_same_rows_give_the_same_bytes(swept, tmp_path):
  """No time or name in the gzip header: a rewrite of the same rows (a resumed sweep's) is byte-identical."""
  result, out = swept
  written = (out / sweep_files.RESULTS).read_bytes()
  assert written[:2] == b"\x1f\x8b"  # gzip's magic
  with gzip.open(out / sweep_files.RESULTS, "rt", newline="") as f:
    assert next(csv.reader(f))[:3] == ["run", "env", "algo"]
  again = [tmp_path / "a.csv.gz", tmp_path / "b.csv.gz"]
  for path in again:
    sweep_files.write_tidy_csv(str(path), CONFIG, result.points, result.hparams, result.metrics)
  assert again[0].read_bytes() == again[1].read_bytes() == written


def test_a_results_table_grown_chunk_by_chunk_is_byte_identical_to_one_written_at_once(swept, tmp_path):
  """Each chunk appends only its rows (group by group, iteration by iteration): however the rows came in,
  the same bytes; and the same rows as the one-block table, in another order."""
  result, _ = swept
  m = result.metrics
  groups = [{k: v[:5] for k, v in m.items()}, {k: v[5:] for k, v in m.items()}]  # 8 runs as 5 + 3
  once = tmp_path / "once.csv.gz"
  sweep_files.write_tidy_csv(str(once), CONFIG, result.points, result.hparams, groups)
  grown = sweep_files.ResultsTable(str(tmp_path / "grown.csv.gz"), CONFIG, result.points, result.hparams)
  for done in (1, 4, 6):
    grown.extend([{k: v[:, :done] for k, v in groups[0].items()}])
  for done in (2, 3, 6):
    grown.extend([groups[0], {k: v[:, :done] for k, v in groups[1].items()}])
  assert (tmp_path / "grown.csv.gz").read_bytes() == once.read_bytes()
  lines = gzip.decompress(once.read_bytes()).decode().splitlines()
  assert lines[1].split(",")[0] == "0" and lines[2].split(",")[0] == "1"  # iteration 1 of every run first
  whole = gzip.decompress((swept[1] / sweep_files.RESULTS).read_bytes()).decode().splitlines()
  assert lines[0] == whole[0] and sorted(lines[1:]) == sorted(whole[1:])
  with pytest.raises(ValueError, match="grew after"):
    grown.extend([{k: np.concatenate([v, v[:, -1:]], axis=1) for k, v in groups[0].items()}, groups[1]])


def test_a_folder_of_an_older_version_with_a_plain_results_csv_reads_the_same(swept, tmp_path):
  from experiments.sweep_results import read_sweep

  _, out = swept
  legacy = tmp_path / "legacy"
  legacy.mkdir()
  shutil.copy(out / "sweep.json", legacy / "sweep.json")
  (legacy / sweep_files.LEGACY_RESULTS).write_bytes(gzip.decompress((out / sweep_files.RESULTS).read_bytes()))
  now, before = read_sweep(str(out)), read_sweep(str(legacy))
  assert now.points == before.points and sorted(now.metrics) == sorted(before.metrics)
  for name in now.metrics:
    np.testing.assert_array_equal(now.metrics[name], before.metrics[name], err_msg=name)


def test_a_folder_without_results_is_refused_with_the_folder_named(tmp_path):
  with pytest.raises(FileNotFoundError, match=re.escape(f"{tmp_path} holds no results.csv.gz")):
    sweep_files.open_results(str(tmp_path))


def test_last_episodes_mean_weights_iterations_by_their_episode_counts():
  values = np.array([100.0, 1.0, 2.0, np.nan])
  episodes = np.array([50, 60, 40, 0])
  assert last_episodes_mean(values, episodes, count=100) == pytest.approx((1 * 60 + 2 * 40) / 100)
  assert last_episodes_mean(values, episodes, count=101) == pytest.approx((100 * 50 + 60 + 80) / 150)
  assert np.isnan(last_episodes_mean(values[3:], episodes[3:]))


@pytest.mark.parametrize("flags, message", [
    (dict(lam="0,-1"), "--lam: '0' must be > 0"),
    (dict(nu_max="abc"), "--nu-max: 'abc' is not a number"),
    (dict(nu_max="-inf"), "--nu-max"),
    (dict(delta="0.01,,0.02"), "--delta"),
    (dict(seeds="-2"), "--seeds"),
    (dict(total_samples="many"), "--total-samples"),
    (dict(axis=("bogus=1",)), "--axis"),
    (dict(env="no-such-env"), "unknown env"),
    (dict(num_envs=3, minibatch_size=100), "must divide"),
])
def test_bad_sweep_flags_fail_with_the_flag_named(flags, message):
  with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("*", r"\*")):
    sweep_plan(SweepArgs(**flags))


def test_sweep_plan_parses_a_paper_style_grid():
  config, axes, seeds = sweep_plan(SweepArgs(env="hopper-speed", lam="0.1,1.5", nu_max="1,inf", seeds="3",
                                             total_samples="1e6"))
  assert axes == {"lam": (0.1, 1.5), "nu_max": (1.0, float("inf"))}
  assert seeds == (0, 1, 2) and config.total_samples == 1_000_000


def test_progress_names_its_statistics_and_gives_the_time_left_from_the_first_chunk_on(swept):
  """The program is compiled before the first chunk runs, so that chunk is already timed: the time left shows
  from the first line on (it used to wait for a second, then a third chunk), and no longer once done."""
  lines = [line for line in PROGRESS if line.startswith("group 1/1 iter ")]
  assert all(f"{names.RETURN_LAST100} " in line and "cost_discounted_last100 " in line and
             "(mean [min, max] over runs)" in line for line in lines)
  assert "left" in lines[0] and "left" in lines[1] and "left" not in lines[-1]


def test_summary_csv_names_its_statistics_as_the_progress_does(swept):
  """summary.csv's last-100-episode columns are the progress lines' names (and both costs, each named by its
  discounting); each is the statistic of results.csv.gz's per-iteration column of the same stem."""
  result, out = swept
  with open(os.path.join(out, "summary.csv")) as f:
    summary = list(csv.DictReader(f))
  m = result.metrics
  for stem in ("return", "cost_discounted", "cost_undiscounted"):
    column = [float(r[f"{stem}_last100"]) for r in summary]
    expected = [last_episodes_mean(v, e) for v, e in zip(m[f"{stem}_iter_mean"], m["episodes_finished"])]
    np.testing.assert_allclose(column, expected, rtol=1e-6)
  assert not {"last100_return", "last100_cost"} & set(summary[0])


def test_time_left_is_paced_from_the_clock_start():
  assert progress.seconds_left(40, 10, None, 100.0) is None                # no clock yet
  assert progress.seconds_left(40, 10, (10, 100.0), 130.0) is None         # nothing timed since it started
  assert progress.seconds_left(40, 20, (10, 100.0), 130.0) == pytest.approx(60.0)  # 10 in 30 s, 20 to go
  assert progress.seconds_left(40, 40, (10, 100.0), 150.0) == 0.0
  pace = progress.Pace(total=1000)
  pace.start(200, now=10.0)                                                # the compile chunk is behind it
  assert pace.left(600, now=30.0) == pytest.approx(20.0)                    # 400 in 20 s, 400 to go
  assert [progress.format_seconds(s) for s in (None, 42.4, 185, 3720)] == ["?", "42 s", "3 min 05 s", "1 h 02 min"]
  rates = progress.Rate(done=100)                                          # a resumed run starts at 100
  assert math.isnan(rates.tick(300, now=5.0))                              # nothing timed before the first tick
  assert rates.tick(700, now=7.0) == pytest.approx(200.0)                  # 400 in 2 s
  assert math.isnan(rates.tick(900, now=7.0))                              # no time passed
