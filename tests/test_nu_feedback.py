"""experiments.nu_feedback's measures of ν's feedback: oscillation bias / amplitude / period on series with a
known answer, the per-task physics flag and the folder tags the study shares with the fidelity gate."""

import csv
import gzip
import math

import numpy as np
import pytest

from experiments import nu_feedback


def test_oscillation_recovers_a_sinusoids_bias_amplitude_and_period():
  samples = np.arange(1, 2001) * 2048.0
  period, amplitude, bias, b = 204_800.0, 12.0, -3.0, 80.0  # the second half spans 10 periods
  cost = b + bias + amplitude * np.sin(2 * np.pi * samples / period)
  got = nu_feedback.oscillation(samples, cost, b, window=1)
  assert got["bias"] == pytest.approx(bias, abs=0.1)
  assert got["amplitude"] == pytest.approx(amplitude, rel=0.01)
  assert got["period_samples"] == pytest.approx(period, rel=0.02)
  # Smoothing over a tenth of a period keeps the period and damps the amplitude by sinc(window / period).
  smoothed = nu_feedback.oscillation(samples, cost, b, window=10)
  assert smoothed["period_samples"] == pytest.approx(period, rel=0.02)
  assert smoothed["amplitude"] == pytest.approx(amplitude * np.sinc(10 * 2048 / period), rel=0.02)


def test_oscillation_of_a_flat_series_has_no_period_and_smooth_skips_nan():
  samples = np.arange(1, 101) * 2048.0
  flat = nu_feedback.oscillation(samples, np.full(100, 5.0), 4.0, window=3)
  assert flat["bias"] == pytest.approx(1.0) and flat["amplitude"] == pytest.approx(0.0)
  assert math.isnan(flat["period_samples"])
  np.testing.assert_allclose(nu_feedback.smooth(np.array([1.0, np.nan, 3.0, np.nan]), 2), [1.0, 1.0, 3.0, 3.0])
  assert np.isnan(nu_feedback.smooth(np.array([np.nan, np.nan, 2.0]), 1)[:2]).all()
  empty = nu_feedback.oscillation(samples, np.full(100, np.nan), 4.0, window=3)
  assert empty["crossings"] == 0 and math.isnan(empty["amplitude"])


def test_physics_is_given_per_task_or_for_all_and_tags_follow_it():
  envs = ["hopper-speed", "ant-speed"]
  assert nu_feedback.physics_by_env(envs, ["gym"]) == {"hopper-speed": "gym", "ant-speed": "gym"}
  # ENV=PROFILE wins over a PROFILE for all, in whatever order they come.
  assert nu_feedback.physics_by_env(envs, ["ant-speed=candidate", "fast"]) == {
      "hopper-speed": "fast", "ant-speed": "candidate"}
  with pytest.raises(ValueError, match="unknown profile 'quick'"):
    nu_feedback.physics_by_env(envs, ["quick"])
  with pytest.raises(ValueError, match="names a task not in --envs"):
    nu_feedback.physics_by_env(envs, ["walker2d-speed=fast"])
  assert nu_feedback.spec_tag("finished_episodes", "fast") == "fast"  # the fidelity gate's sweep, shared
  assert nu_feedback.spec_tag("reference", "candidate") == "fast-candidate-reference"
  assert nu_feedback.spec_tag("finished_episodes", "candidate2") == "fast-candidate2"  # the gate's folder name
  assert nu_feedback.spec_tag("discounted_steps", "gym") == "default-discounted_steps"
  assert nu_feedback.spec_tag("reference", "fast", base="fast-newton1") == "fast-newton1-reference"


@pytest.mark.parametrize("name, opener", [("results.csv.gz", gzip.open), ("results.csv", open)])  # now, older
def test_summarize_protocol_reads_every_run_and_intervals_its_measures(tmp_path, name, opener):
  columns = ["run", "samples", "episode_discounted_cost", "episode_return", "episodes_finished", "jc_hat", "nu"]
  with opener(tmp_path / name, "wt", newline="") as f:
    writer = csv.writer(f)
    writer.writerow(columns)
    for run, level in ((0, 70.0), (1, 90.0)):
      for i in range(1, 241):  # the second half: 3 periods
        cost = level + 5.0 * math.sin(2 * math.pi * i / 40)
        writer.writerow([run, i * 2048, cost, 1000 + run, 2, cost, 0.1])
  summary = nu_feedback.summarize_protocol(str(tmp_path), threshold=80.0, window=1)
  assert [r["run"] for r in summary["per_run"]] == [0, 1]
  assert [r["bias"] for r in summary["per_run"]] == pytest.approx([-10.0, 10.0], abs=0.3)
  assert summary["bias"]["mean"] == pytest.approx(0.0, abs=0.3) and summary["bias"]["runs"] == 2
  assert summary["amplitude"]["mean"] == pytest.approx(5.0, rel=0.02)
  assert summary["period_samples"]["mean"] == pytest.approx(40 * 2048, rel=0.03)
  ret = summary["return_last100"]
  assert ret["mean"] == pytest.approx(1000.5) and ret["ci_low"] < 1000.5 < ret["ci_high"]
  table = nu_feedback.markdown({"hopper-speed": {"reference": summary}}, {"hopper-speed": 80.0},
                               {"hopper-speed": "fast"})
  assert "| hopper-speed (fast) | reference | 1000.5 [" in table


def test_layouts_run_each_estimator_protocol_once_per_layout_and_the_reference_once():
  runs = nu_feedback.runs_of(["finished_episodes", "discounted_steps", "reference"],
                             [nu_feedback.PAPER_LAYOUT, nu_feedback.parse_layout("256x8")])
  assert [(key, suffix) for key, _, suffix, _ in runs] == [
      ("finished_episodes", ""), ("finished_episodes 256x8", "-256x8"), ("discounted_steps", ""),
      ("discounted_steps 256x8", "-256x8"), ("reference", "")]
  overrides = {key: o for key, _, _, o in runs}
  assert overrides["discounted_steps 256x8"] == {"jc_estimator": "discounted_steps", "num_envs": 256,
                                                 "unroll_length": 8}
  assert overrides["reference"]["num_envs"] == 1
  for bad in ("256", "0x8", "axb"):
    with pytest.raises(ValueError, match="expected"):
      nu_feedback.parse_layout(bad)


@pytest.mark.parametrize("protocol, estimator", [("finished_episodes", "finished_episodes"),
                                                 ("discounted_steps", "discounted_steps"),
                                                 ("reference", "finished_episodes")])
def test_each_protocol_runs_its_estimator_whatever_the_default(protocol, estimator):
  from focops_jax.config import paper_config

  config = paper_config("hopper-speed", **nu_feedback.PROTOCOLS[protocol])
  assert config.jc_estimator == estimator
