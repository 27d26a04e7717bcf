"""Run folders at the command line (probe env): `--resume` reads the run's own config and may extend a finished
run; nothing a user made is overwritten without `--force`, and a refused command creates nothing."""

import csv
import json
import shutil

import numpy as np
import pytest

from focops_jax import checkpoint, cli

BATCH = 2 * 16
FLAGS = ["--env", "probe-speed", "--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16",
         "--num-epochs", "1", "--progress-every", "2", "--checkpoint-every", "2", "--no-plot"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
  """A finished 4-iteration run (checkpoints at 2 and 4); tests work on copies of it."""
  out = tmp_path_factory.mktemp("finished") / "run"
  assert cli.main(["train", *FLAGS, "--total-samples", str(4 * BATCH), "--out", str(out)]) == 0
  return out


def _copy(run, tmp_path):
  shutil.copytree(run, tmp_path / "run")
  return tmp_path / "run"


def _rows(run):
  with open(run / "metrics.csv") as f:
    return list(csv.DictReader(f))


def _snapshot(folder):
  """Every file under `folder` with its bytes."""
  return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_resume_with_only_more_samples_extends_a_finished_run(finished_run, tmp_path, capsys):
  run = _copy(finished_run, tmp_path)
  before = _rows(run)
  # Only --out, --resume and the new budget: the env, batch layout and every other setting come from the run.
  assert cli.main(["train", "--out", str(run), "--resume", "--total-samples", str(6 * BATCH)]) == 0
  printed = capsys.readouterr().out
  assert "from its checkpoint at iteration 4 of 6, extended from 4 iterations" in printed
  rows = _rows(run)
  assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4, 5, 6]
  assert [int(r["samples"]) for r in rows] == [BATCH * i for i in range(1, 7)]
  assert rows[:4] == before  # the first four iterations are the run's own
  # The learning rates: the old run's anneal up to its end, then that of a 6-iteration run (documented in
  # docs/reliability.md): 3e-4 * (1 - (i - 1) / 6) from iteration 5 on.
  lr = np.array([float(r["policy_lr"]) for r in rows])
  np.testing.assert_allclose(lr[:4], 3e-4 * (1 - np.arange(4) / 4), rtol=1e-6)
  np.testing.assert_allclose(lr[4:], 3e-4 * (1 - np.arange(4, 6) / 6), rtol=1e-6)
  summary = json.loads((run / "summary.json").read_text())
  assert summary["resumed_from_iteration"] == 4 and summary["samples"] == 6 * BATCH
  assert checkpoint.newest_step(str(run / "checkpoints")) == 6
  assert "total_samples = 192" in (run / "config.toml").read_text()
  # Resumed again with nothing given: the extended run is finished, nothing is recomputed.
  assert cli.main(["train", "--out", str(run), "--resume"]) == 0
  assert [int(r["iteration"]) for r in _rows(run)] == list(range(1, 7))


def test_a_refused_resume_names_each_differing_field_and_changes_nothing(finished_run, tmp_path, capsys):
  run = _copy(finished_run, tmp_path)
  files = _snapshot(run)
  argv = ["train", "--out", str(run), "--resume"]
  assert cli.main(argv + ["--lam", "2", "--num-envs", "4", "--algo", "ppo"]) == cli.EXIT_BAD_INPUT
  err = capsys.readouterr().err
  assert f"--resume: {run} was run with other settings than given here: " in err
  assert "algo 'focops' -> 'ppo'" in err and "num_envs 2 -> 4" in err and "lam 1.5 -> 2.0" in err
  assert "only --total-samples may grow" in err and "another --out" in err
  assert cli.main(argv + ["--total-samples", str(2 * BATCH)]) == cli.EXIT_BAD_INPUT  # never shortened
  assert f"total_samples {4 * BATCH} -> {2 * BATCH}" in capsys.readouterr().err
  assert cli.main(argv + ["--preset", "fast"]) == cli.EXIT_BAD_INPUT
  assert "preset paper -> fast" in capsys.readouterr().err
  assert _snapshot(run) == files
  # The run's own values given again are no difference.
  assert cli.main(argv + ["--lam", "1.5", "--env", "probe-speed", "--num-envs", "2"]) == 0


def test_a_new_run_over_a_finished_one_is_refused_unless_forced(finished_run, tmp_path, capsys):
  run = _copy(finished_run, tmp_path)
  files = _snapshot(run)
  argv = ["train", *FLAGS, "--total-samples", str(2 * BATCH), "--out", str(run), "--checkpoint-every", "0"]
  assert cli.main(argv) == cli.EXIT_BAD_INPUT  # no checkpoints would be written, and still: refused
  assert "already holds a run (config.json, config.toml" in capsys.readouterr().err
  assert _snapshot(run) == files  # nothing written over
  (run / "notes.txt").write_text("mine")
  assert cli.main(argv + ["--force"]) == 0
  assert "--force: the earlier run's files" in capsys.readouterr().err
  assert [int(r["iteration"]) for r in _rows(run)] == [1, 2]
  assert not (run / "checkpoints").exists()  # the old run's went with it: none is taken for this run's
  assert (run / "notes.txt").read_text() == "mine"  # files that are not a run's stay
  [earlier] = run.glob("superseded-*")  # set aside, not deleted
  assert _snapshot(earlier) == files


def test_a_refused_command_creates_no_folder(finished_run, tmp_path, capsys):
  missing = tmp_path / "missing" / "run"
  assert cli.main(["train", "--out", str(missing), "--resume"]) == cli.EXIT_BAD_INPUT
  assert cli.main(["train", *FLAGS, "--out", str(missing), "--lam", "-1"]) == cli.EXIT_BAD_INPUT
  assert cli.main(["sweep", "--out", str(missing), "--resume"]) == cli.EXIT_BAD_INPUT
  assert cli.main(["sweep", "--env", "probe-speed", "--out", str(finished_run)]) == cli.EXIT_BAD_INPUT
  err = capsys.readouterr().err
  assert f"--resume: {missing} does not exist" in err and f"--out: {finished_run} already holds a run" in err
  assert not (tmp_path / "missing").exists()


def test_export_writes_over_nothing_without_force(finished_run, tmp_path, capsys):
  target = tmp_path / "policy.npz"
  target.write_bytes(b"someone's file")
  assert cli.main(["export", str(finished_run), str(target)]) == cli.EXIT_BAD_INPUT
  assert f"OUT: {target} exists; pass --force" in capsys.readouterr().err
  assert target.read_bytes() == b"someone's file"
  assert cli.main(["export", str(finished_run), str(target), "--force"]) == 0
  with np.load(target) as arrays:
    assert str(arrays["env"]) == "probe-speed"
  weights = (finished_run / "params.npz").read_bytes()
  assert cli.main(["export", str(finished_run), str(finished_run / "params.npz"), "--force"]) == cli.EXIT_BAD_INPUT
  assert "is a run's own params.npz" in capsys.readouterr().err
  assert (finished_run / "params.npz").read_bytes() == weights
  assert cli.main(["export", str(finished_run), str(tmp_path / "new" / "policy.npz")]) == cli.EXIT_BAD_INPUT
  assert f"OUT: the folder {tmp_path / 'new'} does not exist" in capsys.readouterr().err
  assert not (tmp_path / "new").exists()
