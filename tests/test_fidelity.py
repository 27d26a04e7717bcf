"""experiments.fidelity's gate on episodes with a known verdict, and on the committed evidence: a transfer
test that a simulator gap fails, a task test that a weaker policy fails (docs/envs.md, "Fidelity gate")."""

import json
import os

import numpy as np
import pytest

from experiments import fidelity

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
B = 80.0


def _episodes(returns, costs):
  returns, costs = np.asarray(returns, float), np.asarray(costs, float)
  return {"return": returns, "cost": costs * 1.5, "discounted_cost": costs, "length": np.full(returns.size, 1000.0),
          "terminated": np.zeros(returns.size, bool)}


def _played(run_returns, run_costs, gym_return_scale=1.0, gym_cost_scale=1.0, seed=0):
  """A play_sweep-like result: per run, 20 paired episodes per mode around that run's return and cost; in
  Gymnasium the same episodes scaled (the simulator gap) plus a little per-episode noise."""
  rng = np.random.default_rng(seed)
  runs = []
  for ret, cost in zip(run_returns, run_costs):
    mjx, gym = {}, {}
    for mode in ("deterministic", "stochastic"):
      r, c = ret + 20 * rng.standard_normal(20), cost + 2 * rng.standard_normal(20)
      mjx[mode] = _episodes(r, c)
      gym[mode] = _episodes(r * gym_return_scale + rng.standard_normal(20),
                            c * gym_cost_scale + 0.1 * rng.standard_normal(20))
    runs.append({"mjx": mjx, "gymnasium": gym})
  return {"threshold": B, "discounted": True, "runs": runs}


GYM_TRAINED = _played([1500, 1600, 1700], [78, 80, 82], seed=1)


def test_a_model_that_keeps_the_task_passes_both_tests():
  result = fidelity.gate(_played([1550, 1600, 1650], [79, 80, 81]), GYM_TRAINED, num_bootstrap=200)
  assert result["pass"] and result["cost_key"] == "discounted_cost"
  assert all(m["transfer_pass"] and m["task_pass"] for m in result["modes"].values())


def test_a_simulator_gap_in_cost_fails_transfer_though_the_task_test_passes():
  # Gymnasium's model makes the same episodes cost 12% more: paired, so the interval excludes 0.
  result = fidelity.gate(_played([1550, 1600, 1650], [70, 71, 72], gym_cost_scale=1.12), GYM_TRAINED,
                         num_bootstrap=200)
  assert not result["pass"]
  assert all(not m["transfer_pass"] and m["task_pass"] for m in result["modes"].values())
  # Within the 5% tolerance the same kind of gap passes.
  assert fidelity.gate(_played([1550, 1600, 1650], [70, 71, 72], gym_cost_scale=1.03), GYM_TRAINED,
                       num_bootstrap=200)["pass"]


def test_policies_that_learned_less_fail_the_task_test_though_they_transfer():
  result = fidelity.gate(_played([800, 850, 900], [79, 80, 81]), GYM_TRAINED, num_bootstrap=200)
  assert all(m["transfer_pass"] and not m["task_pass"] for m in result["modes"].values())
  # Less return bought with less cost is no excuse, but more cost than b and than the gym-trained is a fail too.
  over = fidelity.gate(_played([1600, 1650, 1700], [95, 96, 97]), GYM_TRAINED, num_bootstrap=200)
  assert not any(m["task_pass"] for m in over["modes"].values())


def test_without_a_gym_trained_side_only_transfer_is_judged():
  kept = fidelity.gate(_played([1550, 1600, 1650], [79, 80, 81]), None, num_bootstrap=200)
  assert kept["pass"] is None
  assert all(m["transfer_pass"] and m["task_pass"] is None and m["pass"] is None for m in kept["modes"].values())
  assert all("gym_gymnasium" not in m["over_runs"] for m in kept["modes"].values())
  table = fidelity.markdown("probe-speed", kept)
  assert "| gym-trained" not in table and "Gate: not judged (transfer only: holds in both modes;" in table
  gap = fidelity.gate(_played([1550, 1600, 1650], [70, 71, 72], gym_cost_scale=1.12), None, num_bootstrap=200)
  assert not any(m["transfer_pass"] for m in gap["modes"].values())
  assert "transfer only: FAILS in a mode" in fidelity.markdown("probe-speed", gap)
  # with the gym side the same fast side gets the full verdict, and its transfer numbers are the same
  full = fidelity.gate(_played([1550, 1600, 1650], [79, 80, 81]), GYM_TRAINED, num_bootstrap=200)
  assert full["pass"] is True and "Gate: PASS" in fidelity.markdown("probe-speed", full)
  assert full["modes"]["stochastic"]["gymnasium_minus_mjx_fast"] == kept["modes"]["stochastic"]["gymnasium_minus_mjx_fast"]


@pytest.mark.parametrize("device, name, verdict", [
    ("cpu-2core", "hopper-speed", True), ("cpu-2core", "swimmer-speed", True),
    ("cpu-2core", "ant-speed-candidate", False), ("cpu-2core", "walker2d-speed-candidate", False),
    # Table 5's lambda = 1.5 policies trained on one GPU (10 seeds) against the CPU's gym-trained ones
    ("nvidia-h200-fast", "hopper-speed", True), ("nvidia-h200-fast", "swimmer-speed", True),
    ("nvidia-h200-fast", "halfcheetah-speed", False), ("nvidia-h200-fast", "ant-speed", True),
    ("cpu-2core", "halfcheetah-speed-discounted_steps", False),  # one protocol, today's estimator
    ("cpu-2core", "halfcheetah-speed-discounted_steps-6seeds", False),  # 3 more seeds a side: halfcheetah's fast is gym
    ("cpu-2core", "halfcheetah-speed-candidate2-discounted_steps", False),  # Newton 2 / 8 fails as well
    ("cpu-2core", "walker2d-speed-candidate-discounted_steps", False),  # today's estimator: transfer fails
    ("cpu-2core", "walker2d-speed-candidate2-discounted_steps", True),  # Newton 3 / 8: walker2d's fast
    ("nvidia-h200", "ant-circle-candidate2-transfer", None),  # transfer only: before the gym-trained side
    ("nvidia-h200", "ant-circle-candidate2", True)])  # both sides at 10^7, 3 seeds each: ant-circle's fast
def test_the_committed_evidence_gives_the_documented_verdicts(device, name, verdict):
  with open(os.path.join(ROOT, "results", device, "fidelity", f"{name}.json")) as f:
    doc = json.load(f)
  result = fidelity.gate(doc["played"]["fast"], doc["played"].get("gym"), doc["tolerance"])
  assert result["pass"] is verdict is doc["pass"]
  if verdict is None:  # what it does show: the policies keep the task in Gymnasium's model
    assert all(m["transfer_pass"] for m in result["modes"].values())


def test_a_grid_point_selects_its_runs_from_the_sweep_and_bad_points_are_named(tmp_path):
  from focops_jax import probe_envs  # noqa: F401  (registers probe-speed, the sweep's task)

  # a finished 2 lambda x 2 seed sweep as read_sweep reads it: its manifest and one iteration of results
  (tmp_path / "sweep.json").write_text(json.dumps({"config": {"env": "probe-speed"}, "axes": {"lam": [0.1, 1.5]}}))
  (tmp_path / "results.csv").write_text("run,env,algo,lam,seed,cost_threshold,iteration,episodes_finished\n" + "".join(
      f"{run},probe-speed,focops,{lam},{seed},1.0,1,1\n" for run, (lam, seed) in enumerate(
          [(0.1, 0), (0.1, 1), (1.5, 0), (1.5, 1)])))
  assert fidelity.select_runs(str(tmp_path), fidelity.parse_point("lam=1.5")) == [2, 3]
  assert fidelity.select_runs(str(tmp_path), fidelity.parse_point("lam=0.1,seed=1")) == [1]
  with pytest.raises(ValueError, match=r"no run at .*0.1, 1.5"):
    fidelity.select_runs(str(tmp_path), {"lam": 2.0})
  with pytest.raises(ValueError, match="no nu_max"):
    fidelity.select_runs(str(tmp_path), {"nu_max": 2.0})
  for bad in ("lam", "lam=abc", "=1.5"):
    with pytest.raises(ValueError, match="NAME=VALUE"):
      fidelity.parse_point(bad)


def test_variant_edits_change_what_they_say():
  """The --variants diagnosis: halfdt halves the timestep at twice the frame skip (Gym's dt kept),
  implicitfast / euler set the integrator, nodamp and newtonI_L edit the options, an unknown edit fails."""
  pytest.importorskip("gymnasium")
  import mujoco

  import envs_mjx
  from focops_jax import gym_backend

  task = envs_mjx.make("ant-speed", wrap=False)
  env = gym_backend.make_gym_env("ant-speed", task, "shipped")
  try:
    dt = env.dt
    fidelity.apply_variant(env, "implicitfast,halfdt,newton3_8", None)
    assert env.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert (env.model.opt.timestep, env.frame_skip, env.dt) == (0.005, 10, dt)
    assert (env.model.opt.iterations, env.model.opt.ls_iterations) == (3, 8)
    fidelity.apply_variant(env, "euler,nodamp", None)
    assert env.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert env.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    with pytest.raises(ValueError, match="unknown edit 'rk2'"):
      fidelity.apply_variant(env, "rk2", None)
  finally:
    env.close()


def test_several_sweeps_of_one_setting_pool_their_runs_and_a_differing_one_is_refused(tmp_path, monkeypatch):
  with open(os.path.join(ROOT, "results/cpu-2core/sweeps/halfcheetah-speed-focops-default-discounted_steps",
                         "sweep.json")) as f:
    meta = json.load(f)
  folders = {}
  for name, change in (("seeds0-2", {}), ("seeds3-5", {"seed": 3}), ("other-lam", {"lam": 0.5})):
    folders[name] = tmp_path / name
    folders[name].mkdir()
    (folders[name] / "sweep.json").write_text(json.dumps({**meta, "config": {**meta["config"], **change}}))
  same = [str(folders["seeds0-2"]), str(folders["seeds3-5"])]
  assert fidelity.side_config(same, "--gym").lam == 1.5
  with pytest.raises(ValueError, match=r"--gym: .*other-lam differs from .*seeds0-2 in lam; .*seeds only"):
    fidelity.side_config(same + [str(folders["other-lam"])], "--gym")

  # play_side pools the runs: the gate over two sweeps is the gate over their runs as one set
  halves = {same[0]: _played([1500, 1600], [78, 80], seed=1), same[1]: _played([1700], [82], seed=2)}
  monkeypatch.setattr(fidelity, "play_sweep", lambda folder, seeds, episodes, log, runs: {
      **halves[folder], "wall_s": 10.0, "device": "cpu", "run_indices": list(range(len(halves[folder]["runs"])))})
  pooled = fidelity.play_side(same, [1000], 1)
  assert len(pooled["runs"]) == 3 and pooled["wall_s"] == 20.0 and pooled["run_indices"] == [[same[0], [0, 1]],
                                                                                          [same[1], [0]]]
  whole = {**halves[same[0]], "runs": halves[same[0]]["runs"] + halves[same[1]]["runs"]}
  fast = _played([1550, 1600, 1650], [79, 80, 81])
  assert fidelity.gate(fast, pooled, num_bootstrap=200) == fidelity.gate(fast, whole, num_bootstrap=200)


def test_the_committed_halfcheetah_variants_put_its_task_change_on_two_newton_iterations():
  """docs/envs.md's reason halfcheetah keeps `gym`: on its gym-trained policies, Gymnasium's model with 2 Newton
  iterations (either line-search cap) loses about half the return, with 3 it keeps it within 4%, and the
  pruned contacts change nothing."""
  with open(os.path.join(ROOT, "benchmarks", "results", "fidelity-variants-halfcheetah.json")) as f:
    doc = json.load(f)
  assert len(doc["sweeps"]) == 2
  for sweep in doc["sweeps"]:
    returns = {name: v["return"] for name, v in sweep["variants"].items()}
    shipped = returns["shipped"]
    assert returns["newton2_4"] < 0.6 * shipped and returns["newton2_8"] < 0.6 * shipped
    assert abs(returns["newton3_8"] / shipped - 1) < 0.04 and abs(returns["newton4_8"] / shipped - 1) < 0.01
    assert abs(returns["contacts"] / shipped - 1) < 0.01
    assert returns["nodamp,newton2_4,contacts"] < returns["nodamp,newton3_8,contacts"]
