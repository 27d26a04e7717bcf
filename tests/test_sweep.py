"""Sweeps: a vmapped grid equals its runs made one by one, compiles once, and writes tidy results."""

import csv
import os

import jax
import numpy as np
import pytest

from focops_jax import grid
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
    for name in ("episode_return", "nu", "kl", "policy_loss", "value_loss"):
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
  with open(os.path.join(out, "results.csv")) as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == 8 * CONFIG.num_iterations
  for column in ("run", "lam", "nu_max", "seed", "delta", "iteration", "samples", "episode_return", "nu"):
    assert column in rows[0]
  run5 = [r for r in rows if r["run"] == "5"]
  assert float(run5[0]["lam"]) == result.points[5]["lam"]
  assert [int(r["iteration"]) for r in run5] == list(range(1, CONFIG.num_iterations + 1))
  with open(os.path.join(out, "summary.csv")) as f:
    summary = list(csv.DictReader(f))
  assert len(summary) == 8 and float(summary[2]["nu_max"]) == result.points[2]["nu_max"]


def test_csvs_hold_the_values_set_and_summary_puts_the_swept_columns_first(swept):
  _, out = swept
  with open(os.path.join(out, "results.csv")) as f:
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
  shown = [line.split("last-100-episode return ")[1].split(" ")[0] for line in lines]
  per_run = [[last_episodes_mean(r[:done], e[:done]) for r, e in zip(m["episode_return"], m["episodes_finished"])]
             for done in (2, 4, 6)]
  # 100-step episodes at 32 steps per iteration end in iterations 4 and 7: none in the first chunk, and
  # none in the last either, where the line must still show the mean so far.
  assert shown[0] == "n/a" and np.isnan(per_run[0]).all()
  for text, expected in zip(shown[1:], per_run[1:]):
    assert float(text) == pytest.approx(np.mean(expected), abs=0.006)  # printed with 2 decimals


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


def test_progress_eta_is_paced_by_the_chunks_after_the_first(monkeypatch):
  from focops_jax import sweep as sweep_module
  clock = iter([100.0, 130.0, 150.0])  # the first chunk (compile included) ends at 100 s
  monkeypatch.setattr(sweep_module.time, "perf_counter", lambda: next(clock))
  pace = sweep_module._Pace(total=40)
  assert pace.eta(10) == ""                            # nothing to pace by yet
  assert pace.eta(20) == ", about 60 s left"           # 10 iterations in 30 s, 20 to go
  assert pace.eta(40) == ""                            # done
