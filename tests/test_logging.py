"""Logging and provenance: a tiny probe-speed run with --tensorboard (and a stand-in W&B module) writes event
files that read back with every metric's tag at the expected steps and values, a resumed run shows each
point once, the run folder holds provenance.json and a config.toml that reads back to its config, and the
logging flags fail early when they cannot work. One compile (the probe run) for the whole file."""

import contextlib
import csv
import io
import importlib.machinery
import json
import math
import os
import sys
import types

import numpy as np
import pytest

from focops_jax import cli, logging_sinks, names, presets, provenance
from focops_jax.train import METRIC_NAMES

BATCH = 2 * 16
ITERATIONS = 8  # 128 env steps per env: probe-speed's 100-step episodes end in iteration 7
TINY = ["--env", "probe-speed", "--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16",
        "--num-epochs", "2", "--total-samples", str(BATCH * ITERATIONS), "--no-plot"]


class FakeWandb:
  """Records what the W&B sink calls: init's arguments, logged (step, values), finish's exit code."""

  def __init__(self):
    self.inits, self.logged, self.finished = [], [], []
    self.module = types.ModuleType("wandb")
    self.module.__spec__ = importlib.machinery.ModuleSpec("wandb", None)  # find_spec sees it as installed
    self.module.util = types.SimpleNamespace(generate_id=lambda: "fake-run-id")
    self.module.init = self._init

  def _init(self, **kwargs):
    resumed = any(init["id"] == kwargs["id"] for init in self.inits)
    self.inits.append(kwargs)
    return types.SimpleNamespace(log=lambda values, step: self.logged.append((step, dict(values))),
                                 finish=lambda exit_code: self.finished.append(exit_code),
                                 step=max(s for s, _ in self.logged) + 1 if resumed else 0)  # W&B's step counter


@pytest.fixture(scope="module")
def logged_run(tmp_path_factory):
  """The probe run, then a --resume of the finished run (it re-logs the history, computes nothing)."""
  out = tmp_path_factory.mktemp("logged") / "run"
  fake = FakeWandb()
  saved = sys.modules.get("wandb")
  sys.modules["wandb"] = fake.module
  try:
    argv = ["train", *TINY, "--out", str(out), "--progress-every", "4", "--checkpoint-every", "4", "--tensorboard",
            "--wandb", "--wandb-project", "focops-tests", "--wandb-name", "probe"]
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
      first = cli.main(argv)
    first_scalars = logging_sinks.read_tensorboard_scalars(str(out / "tb"))
    first_logged = list(fake.logged)
    resumed = cli.main(argv + ["--resume"])
  finally:
    if saved is None:
      sys.modules.pop("wandb", None)
    else:
      sys.modules["wandb"] = saved
  return types.SimpleNamespace(out=out, codes=(first, resumed), printed=printed.getvalue(), first_scalars=first_scalars,
                               first_logged=first_logged, fake=fake)


def assert_points(actual, expected, what=""):
  """Same steps; values equal to float32 precision (TensorBoard stores float32)."""
  assert [s for s, _ in actual] == [s for s, _ in expected], what
  np.testing.assert_allclose([v for _, v in actual], [v for _, v in expected], rtol=1e-6, err_msg=what)


def _metrics_csv(out):
  with open(out / "metrics.csv") as f:
    return list(csv.DictReader(f))


def test_progress_and_summary_show_the_last_100_episode_means(logged_run):
  from focops_jax.stats import last_episodes_mean

  rows = _metrics_csv(logged_run.out)
  episodes = [float(r["episodes_finished"]) for r in rows]
  expected = {key: last_episodes_mean([float(r[key]) for r in rows], episodes) for key in names.SUMMARIZED}
  final_line = [line for line in logged_run.printed.splitlines() if line.split()[:1] == [str(ITERATIONS)]][0]
  assert float(final_line.split()[2].replace(",", "")) == pytest.approx(expected[names.RETURN_ITER_MEAN], abs=0.05)
  summary = json.loads((logged_run.out / "summary.json").read_text())
  for key in names.SUMMARIZED:
    assert summary[names.last100(key)] == pytest.approx(expected[key])
  assert "last 100 finished episodes" in logged_run.printed.splitlines()[0]


def test_console_summary_and_metrics_name_each_statistic_once(logged_run):
  """One name per number: the console's columns are summary.json's keys (`*_last100`), metrics.csv's
  per-iteration columns are `*_iter_mean` (never the console's names), and each cost says its discounting."""
  header = next(line for line in logged_run.printed.splitlines() if line.split()[:1] == ["iter"]).split()
  assert header[2:4] == ["return_last100", "cost_discounted_last100"]  # probe-speed's b is discounted
  summary = json.loads((logged_run.out / "summary.json").read_text())
  assert set(header[2:4]) <= set(summary) and summary["threshold_statistic"] == "cost_discounted_last100"
  assert {"final_return", "final_cost"}.isdisjoint(summary)
  columns = set(_metrics_csv(logged_run.out)[0])
  assert {"return_iter_mean", "cost_discounted_iter_mean", "cost_undiscounted_iter_mean"} <= columns
  assert not {name for name in columns if name.startswith("episode_") or name.endswith("_last100")}
  assert {"train/return_iter_mean", "train/cost_discounted_iter_mean"} <= set(logged_run.first_scalars)


def test_progress_lines_are_plain_with_the_time_left_when_stdout_is_not_a_terminal(logged_run):
  """Captured output is not a terminal: plain lines (no bar, no escape codes), one per chunk, each with the
  time left, unknown ("?") only after the first chunk, whose compile does not pace the rest."""
  lines = logged_run.printed.splitlines()
  assert "\x1b" not in logged_run.printed and "\r" not in logged_run.printed
  header = next(i for i, line in enumerate(lines) if line.split()[:1] == ["iter"])
  assert lines[header].split()[-2:] == ["samples/s", "eta"]
  chunks = [line for line in lines[header + 1:] if line.split()[:1] in (["4"], ["8"])]
  assert len(chunks) == 2 and "? " in chunks[0] and "first chunk incl. compile" in chunks[0]
  assert chunks[1].rstrip().endswith(" s") and "?" not in chunks[1]


def test_tensorboard_event_files_hold_every_metric_at_its_samples_step(logged_run):
  assert logged_run.codes == (0, 0)
  rows = _metrics_csv(logged_run.out)
  steps = [int(r["samples"]) for r in rows]
  assert steps == [BATCH * (i + 1) for i in range(ITERATIONS)]
  scalars = logged_run.first_scalars
  expected = {f"train/{name}" for name in METRIC_NAMES if name != "samples"} | {"perf/samples_per_sec"}
  assert set(scalars) == expected
  for name in ("nu", "kl", "policy_loss", "value_loss", "epochs", "step_cost", "nonfinite"):
    points = scalars[f"train/{name}"]
    assert [s for s, _ in points] == steps, name
    np.testing.assert_allclose([v for _, v in points], [float(r[name]) for r in rows], rtol=1e-6, err_msg=name)
  # episode statistics only where an episode ended (NaN elsewhere in metrics.csv)
  ret = names.RETURN_ITER_MEAN
  ended = [(int(r["samples"]), float(r[ret])) for r in rows if int(float(r["episodes_finished"])) > 0]
  assert ended and [s for s, _ in scalars[f"train/{ret}"]] == [s for s, _ in ended]
  np.testing.assert_allclose([v for _, v in scalars[f"train/{ret}"]], [v for _, v in ended], rtol=1e-6)
  assert all(math.isnan(float(r[ret])) for r in rows if int(float(r["episodes_finished"])) == 0)
  # throughput once per chunk after the first (which includes the compile)
  assert [s for s, _ in scalars["perf/samples_per_sec"]] == [BATCH * ITERATIONS]


def test_a_resumed_run_shows_each_point_once_in_tensorboard(logged_run):
  files = sorted(os.listdir(logged_run.out / "tb"))
  assert len(files) == 2  # the resume wrote a second file with the restored history
  again = logged_run.first_scalars
  scalars = logging_sinks.read_tensorboard_scalars(str(logged_run.out / "tb"))
  for tag, points in again.items():
    if tag != "perf/samples_per_sec":  # measured per chunk; the resume ran none
      assert scalars[tag] == points, tag


def test_wandb_gets_the_same_scalars_and_a_resume_continues_the_same_run(logged_run):
  fake = logged_run.fake
  first = fake.inits[0]
  assert (first["project"], first["name"], first["id"], first["resume"]) == ("focops-tests", "probe", "fake-run-id",
                                                                           "allow")
  assert first["config"]["env"] == "probe-speed" and first["dir"] == str(logged_run.out)
  assert (logged_run.out / logging_sinks.WANDB_ID_FILE).read_text().strip() == "fake-run-id"
  assert fake.inits[1]["id"] == "fake-run-id" and fake.finished == [0, 0]
  assert fake.logged == logged_run.first_logged  # the resume re-logged nothing W&B already had
  by_step = {}
  for step, values in logged_run.first_logged:
    by_step.setdefault(step, {}).update(values)
  for tag, points in logged_run.first_scalars.items():
    assert_points([(s, by_step[s][tag]) for s, _ in points], points, tag)


def test_the_run_folder_records_its_provenance_and_a_config_file_that_reads_back(logged_run):
  out = logged_run.out
  manifest = json.loads((out / "config.json").read_text())
  assert {"config", "versions", "commit", "device", "backend"} <= set(manifest)
  doc = json.loads((out / provenance.PROVENANCE_FILE).read_text())
  assert len(doc["attempts"]) == 2 and doc["config"] == manifest["config"]
  attempt = doc["attempts"][0]
  assert attempt["command"] == "focops train" and attempt["preset"] == "paper"
  assert attempt["arguments"]["tensorboard"] is True and attempt["arguments"]["overrides"]["num_envs"] == 2
  assert {"jax", "jaxlib", "brax", "mujoco-mjx", "gymnasium", "orbax-checkpoint", "tensorboardX"} <= \
      set(attempt["versions"])
  assert attempt["git_commit"] and attempt["device"] and attempt["backend"] == "cpu" and attempt["devices"]
  assert doc["attempts"][1]["arguments"]["resume"] is True
  config = presets.resolve(config_file=str(out / provenance.CONFIG_TOML)).config
  assert config == cli.config_from_args(cli.TrainArgs(env="probe-speed", overrides=cli.TrainOverrides(
      num_envs=2, unroll_length=16, minibatch_size=16, num_epochs=2, total_samples=BATCH * ITERATIONS)))


# ---- without a compile ----

def _fake_chunk(first, count, offset=0.0):
  """Per-iteration metrics like the trainer's: iterations first..first+count-1."""
  it = np.arange(first, first + count)
  return {"samples": it * BATCH, "nu": it * 0.1 + offset,
          names.RETURN_ITER_MEAN: np.where(it % 2 == 0, it + offset, np.nan),
          "episodes_finished": (it % 2 == 0).astype(np.int32)}


def test_points_logged_after_the_last_checkpoint_of_a_killed_attempt_are_hidden(tmp_path):
  options = logging_sinks.LoggingOptions(tensorboard=True)
  killed = logging_sinks.open_sinks(str(tmp_path), options, {})
  killed.write(_fake_chunk(1, 6, offset=100.0))  # iterations 1-6; its last checkpoint was at 4
  killed.close()
  history = _fake_chunk(1, 4, offset=100.0)
  resumed = logging_sinks.open_sinks(str(tmp_path), options, {}, history=history)
  resumed.write(_fake_chunk(5, 4))              # iterations 5-8 computed again (other values: a new device)
  resumed.close()
  scalars = logging_sinks.read_tensorboard_scalars(str(tmp_path / "tb"))
  assert_points(scalars["train/nu"], [(i * BATCH, i * 0.1 + (100.0 if i <= 4 else 0.0)) for i in range(1, 9)])
  assert [s // BATCH for s, _ in scalars[f"train/{names.RETURN_ITER_MEAN}"]] == [2, 4, 6, 8]
  # a fresh start in the same folder moves the old event files aside
  logging_sinks.open_sinks(str(tmp_path), options, {}).close()
  assert logging_sinks.read_tensorboard_scalars(str(tmp_path / "tb")) == {}
  assert [p for p in os.listdir(tmp_path) if p.startswith("tb-superseded-")]


def test_a_sweep_writes_one_tensorboard_run_per_grid_point(tmp_path):
  from focops_jax.sweep import point_label

  points = [{"lam": 0.5, "seed": 0}, {"lam": 0.5, "seed": 1}]
  chunks = [_fake_chunk(1, 3), _fake_chunk(1, 3, offset=1.0)]
  metrics = {k: np.stack([c[k] for c in chunks]) for k in chunks[0]}
  folders = logging_sinks.write_sweep_tensorboard(str(tmp_path), points, metrics, point_label)
  assert [os.path.basename(f) for f in folders] == ["run-000-lam=0.5_seed=0", "run-001-lam=0.5_seed=1"]
  for run, folder in enumerate(folders):
    assert_points(logging_sinks.read_tensorboard_scalars(folder)["train/nu"],
                  [(i * BATCH, i * 0.1 + run) for i in (1, 2, 3)])


@pytest.mark.parametrize("argv, message", [
    (["--wandb-project", "p"], "--wandb-project / --wandb-name: they name a W&B run; pass --wandb too"),
    (["--wandb"], "--wandb: the wandb package is not installed"),
])
def test_logging_flags_that_cannot_work_are_bad_input(argv, message, tmp_path, capsys, monkeypatch):
  monkeypatch.setitem(sys.modules, "wandb", None)  # find_spec then says: not installed, whether or not it is
  assert cli.main(["train", *TINY, "--out", str(tmp_path / "run"), *argv]) == cli.EXIT_BAD_INPUT
  err = capsys.readouterr().err
  assert message in err and "Traceback" not in err
  assert not (tmp_path / "run").exists()
