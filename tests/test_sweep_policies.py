"""A sweep's runs are first-class policies (`focops eval SWEEP --run N`, `focops export SWEEP OUT --run N`),
and the cost mode is chosen by flag on train, sweep and eval (`--cost-mode`)."""

import csv
import json

import jax
import numpy as np
import pytest

from focops_jax import cli, saved_policy
from focops_jax.config import TrainConfig
from focops_jax.sweep import load_run_policy

TINY = ["--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16"]


@pytest.fixture(scope="module")
def probe_sweep(tmp_path_factory):
  """4 runs (lam 0.5, 2 x seeds 0, 1) in 2 groups of 2, so run 3 lives in the second group's file."""
  out = tmp_path_factory.mktemp("sweep") / "grid"
  code = cli.main(["sweep", "--env", "probe-speed", "--lam", "0.5,2", "--seeds", "2", "--total-samples", "64",
                   *TINY, "--runs-per-group", "2", "--progress-every", "2", "--out", str(out)])
  assert code == 0 and (out / "policies" / "group_001.npz").exists()
  return out


def _summary_rows(folder):
  with open(folder / "summary.csv") as f:
    return {int(row["run"]): row for row in csv.DictReader(f)}


def test_a_sweep_run_loads_with_its_own_settings_and_final_policy(probe_sweep):
  rows = _summary_rows(probe_sweep)
  for run in range(4):
    saved = saved_policy.load_saved_policy(str(probe_sweep), run=run)
    assert saved.kind == "sweep_run" and saved.run == run
    assert saved.config.lam == pytest.approx(float(rows[run]["lam"]))  # the run's point, not the base config
    assert saved.config.seed == int(float(rows[run]["seed"]))
    expected = load_run_policy(str(probe_sweep), run)
    np.testing.assert_array_equal(saved.arrays["obs_mean"], expected["obs_mean"])
  first, last = (saved_policy.load_saved_policy(str(probe_sweep), run=r).arrays for r in (0, 3))
  assert not all(np.array_equal(a, b) for a, b in zip(jax.tree_util.tree_leaves(first["policy"]),
                                                      jax.tree_util.tree_leaves(last["policy"])))


def test_eval_of_a_sweep_run_writes_its_own_results_file(probe_sweep, capsys):
  assert cli.main(["eval", str(probe_sweep), "--run", "3", "--episodes", "1", "--seeds", "1"]) == 0
  doc = json.loads((probe_sweep / "eval-run3.json").read_text())
  assert doc["sweep_run"] == 3 and doc["source_kind"] == "sweep_run" and doc["source"].endswith("group_001.npz")
  assert "(run 3 of the sweep)" in capsys.readouterr().out


def test_export_of_a_sweep_run_is_that_runs_policy(probe_sweep, tmp_path):
  out = tmp_path / "run2.npz"
  assert cli.main(["export", str(probe_sweep), str(out), "--run", "2"]) == 0
  expected = load_run_policy(str(probe_sweep), 2)
  with np.load(out) as npz:
    np.testing.assert_allclose(npz["obs_mean"], expected["obs_mean"], rtol=0, atol=0)
    np.testing.assert_allclose(npz["obs_std"], expected["obs_std"], rtol=0, atol=0)


@pytest.mark.parametrize("argv, message", [
    (["eval", "{sweep}"], "is a sweep of 4 runs: choose one with --run N (0 to 3"),
    (["eval", "{sweep}", "--run", "4"], "--run: the sweep in {sweep} has runs 0 to 3, not 4"),
    (["export", "{sweep}", "{tmp}/x.npz"], "is a sweep of 4 runs: choose one with --run N"),
    (["eval", "{tmp}", "--run", "0"], "is not a sweep's folder"),
])
def test_a_sweep_without_a_valid_run_is_refused_naming_the_flag(probe_sweep, tmp_path, argv, message, capsys):
  paths = {"sweep": str(probe_sweep), "tmp": str(tmp_path)}
  assert cli.main([a.format(**paths) for a in argv]) == cli.EXIT_BAD_INPUT
  assert message.format(**paths) in capsys.readouterr().err


def test_an_unfinished_sweep_says_how_to_finish_it(probe_sweep, tmp_path, capsys):
  unfinished = tmp_path / "unfinished"
  (unfinished / "policies").mkdir(parents=True)
  assert cli.main(["eval", str(unfinished), "--run", "0"]) == cli.EXIT_BAD_INPUT
  assert "has not finished (no sweep.json)" in capsys.readouterr().err


# ---- --cost-mode ----

def test_safety_gymnasium_cost_mode_bounds_the_undiscounted_cost_by_25():
  paper = TrainConfig(env="hopper-speed")
  safety = TrainConfig(env="hopper-speed", cost_mode="safety_gymnasium")
  assert float(safety.hparams().cost_threshold) == 25.0
  assert float(paper.hparams().cost_threshold) != 25.0
  # CPO's horizon converts to the bound's unit: T steps (undiscounted), not the discounted sum.
  assert float(safety.hparams().cost_horizon) == 1000.0 > float(paper.hparams().cost_horizon)


@pytest.mark.parametrize("argv, message", [
    (["train", "--env", "probe-speed", "--cost-mode", "safety_gymnasium"], "must be 'paper' for 'probe-speed'"),
    (["train", "--env", "ant-circle", "--cost-mode", "safety_gymnasium"], "must be 'paper' for 'ant-circle'"),
    (["train", "--env", "hopper-speed", "--cost-mode", "undiscounted"], "cost_mode must be one of"),
    (["sweep", "--env", "hopper-speed", "--cost-mode", "undiscounted"], "cost_mode must be one of"),
])
def test_a_cost_mode_the_task_has_not_is_refused(argv, message, capsys):
  assert cli.main(argv) == cli.EXIT_BAD_INPUT
  assert message in capsys.readouterr().err


def test_eval_scores_a_paper_run_by_safety_gymnasiums_cost(tmp_path):
  """The plan only (no episode compile): another cost, its own bound and unit; the run's own by default."""
  from focops_jax import outputs, policy_cli
  from focops_jax.config import paper_config
  from focops_jax.train import make_train

  config = paper_config("hopper-speed", num_envs=2, unroll_length=8, minibatch_size=8, total_samples=16,
                        cost_threshold=1.5)  # a bound in the paper's unit: not carried over to the other mode
  networks = make_train(config).networks
  outputs.write_json(str(tmp_path / "config.json"), outputs.run_manifest(config, {}))
  policy = networks.init_params(jax.random.PRNGKey(0), config.init_log_std)[0]  # untrained: only the plan is read
  outputs.save_params(str(tmp_path / "params.npz"), {"policy": policy, "obs_mean": np.zeros(networks.obs_size),
                                                     "obs_std": np.ones(networks.obs_size)})
  own = policy_cli.eval_plan(policy_cli.EvalArgs(path=str(tmp_path)))
  assert own.cost_mode == "paper" and own.threshold == 1.5 and own.trainer.env.threshold_is_discounted
  scored = policy_cli.eval_plan(policy_cli.EvalArgs(path=str(tmp_path), cost_mode="safety_gymnasium"))
  assert scored.cost_mode == "safety_gymnasium" and scored.threshold == 25.0
  assert not scored.trainer.env.threshold_is_discounted
