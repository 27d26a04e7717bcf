"""Kill -9 (or SIGTERM / Ctrl-C) and resume: `focops train` and `focops sweep` are SIGKILLed mid-run in a
subprocess (or stopped by a signal, checkpointing where they stop), resumed with --resume, and must end with
exactly the files (metrics, params, results rows, final checkpoint) of an uninterrupted run of the same command
in another subprocess.

The three processes of a test share a persistent XLA compilation cache (a fresh one per test), so the
program is compiled once; that two separate compiles give the same bits is test_reliability.py's
determinism test."""

import csv
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from focops_jax import checkpoint, sweep_files

RUNNER = ("import sys; from focops_jax import probe_envs; from focops_jax.cli import main; "
          "sys.exit(main(sys.argv[1:]))")
TIMEOUT_S = 300


def _env(tmp_path):
  env = dict(os.environ)
  env.update(JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax-cache"), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
             JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0", JAX_PLATFORMS="cpu")
  return env


def _run(argv, tmp_path, name):
  with open(tmp_path / f"{name}.stderr", "w") as err:
    done = subprocess.run([sys.executable, "-c", RUNNER, *argv], stdout=subprocess.PIPE, stderr=err, text=True,
                          env=_env(tmp_path), timeout=TIMEOUT_S)
  return done.returncode, done.stdout, (tmp_path / f"{name}.stderr").read_text()


def _signal_when(argv, tmp_path, trigger, signum=signal.SIGTERM):
  """Start the command, send it `signum` as soon as a line of its output satisfies `trigger`, let it end.
  Returns (exit code, stdout, stderr); stderr goes to a file so a chatty stderr cannot fill a pipe meanwhile."""
  lines = []
  with open(tmp_path / "signalled.stderr", "w") as err:
    proc = subprocess.Popen([sys.executable, "-c", RUNNER, *argv], stdout=subprocess.PIPE, stderr=err, text=True,
                            env=_env(tmp_path))
    try:
      for line in proc.stdout:
        lines.append(line)
        if trigger(line):
          proc.send_signal(signum)
          break
      lines.append(proc.communicate(timeout=TIMEOUT_S)[0])
    finally:
      if proc.poll() is None:
        proc.kill()
  return proc.returncode, "".join(lines), (tmp_path / "signalled.stderr").read_text()


def _kill_when(argv, tmp_path, trigger):
  """Start the command, SIGKILL it as soon as a line of its output satisfies `trigger`."""
  code, out, err = _signal_when(argv, tmp_path, trigger, signal.SIGKILL)
  assert code == -signal.SIGKILL, f"the run ended before it could be killed:\n{out}{err}"


def _assert_same_final_checkpoint(dir_a, dir_b):
  arrays_a, history_a, meta_a = checkpoint.Checkpointer(dir_a, read_only=True).read()
  arrays_b, history_b, meta_b = checkpoint.Checkpointer(dir_b, read_only=True).read()
  assert meta_a["step"] == meta_b["step"] and meta_a["state_layout"] == meta_b["state_layout"]
  assert arrays_a.keys() == arrays_b.keys()
  for path in arrays_a:
    assert arrays_a[path].dtype == arrays_b[path].dtype, path
    np.testing.assert_array_equal(arrays_a[path], arrays_b[path], err_msg=path)
  flat = lambda h: {f"{k}/{n}": v for k, group in h.items() for n, v in (group.items() if isinstance(group, dict)
                                                                          else [("", group)])}
  flat_a, flat_b = flat(history_a), flat(history_b)
  assert flat_a.keys() == flat_b.keys()
  for name in flat_a:
    np.testing.assert_array_equal(flat_a[name], flat_b[name], err_msg=name)


def test_train_killed_mid_run_resumes_to_the_bits_of_an_uninterrupted_run(tmp_path):
  iterations = 40
  flags = ["train", "--env", "probe-speed", "--num-envs", "4", "--unroll-length", "16", "--minibatch-size", "16",
           "--num-epochs", "2", "--total-samples", str(64 * iterations), "--progress-every", "1",
           "--checkpoint-every", "3", "--no-plot"]
  killed, reference = tmp_path / "killed", tmp_path / "reference"
  is_progress = lambda line: line.split()[:1] and line.split()[0].isdigit()
  _kill_when(flags + ["--out", str(killed)], tmp_path, lambda line: is_progress(line) and int(line.split()[0]) >= 8)
  assert not (killed / "summary.json").exists() and not (killed / "params.npz").exists()
  newest = checkpoint.newest_step(str(killed / "checkpoints"))
  assert newest is not None and 3 <= newest < iterations
  _, history_at_kill, meta_at_kill = checkpoint.Checkpointer(str(killed / "checkpoints"), read_only=True).read(newest)

  code, out, err = _run(flags + ["--out", str(killed), "--resume"], tmp_path, "resumed")
  assert code == 0, err
  assert f"from its checkpoint at iteration {newest} of {iterations}" in out
  code, _, err = _run(flags + ["--out", str(reference)], tmp_path, "reference")
  assert code == 0, err

  for name in ("metrics.csv", "metrics.json"):
    assert (killed / name).read_bytes() == (reference / name).read_bytes(), name
  with np.load(killed / "params.npz") as resumed_params, np.load(reference / "params.npz") as reference_params:
    assert sorted(resumed_params.files) == sorted(reference_params.files)
    for name in resumed_params.files:
      np.testing.assert_array_equal(resumed_params[name], reference_params[name], err_msg=name)
  _assert_same_final_checkpoint(str(killed / "checkpoints"), str(reference / "checkpoints"))
  # Determinism across runs: what the killed run had done is what the uninterrupted one did.
  reference_metrics = json.loads((reference / "metrics.json").read_text())
  for name, values in history_at_kill.items():
    np.testing.assert_array_equal(np.asarray(values, np.float64), np.asarray(reference_metrics[name][:newest]),
                                  err_msg=name)
  summary = json.loads((killed / "summary.json").read_text())
  assert summary["resumed_from_iteration"] == newest and summary["samples"] == 64 * iterations
  # Wall time: the resumed process's own, and with the killed one's up to its checkpoint (kept in it).
  killed_s = meta_at_kill["elapsed_s"]
  assert 0 < killed_s and summary["wall_s_all_segments"] == pytest.approx(killed_s + summary["wall_s"])
  reference_summary = json.loads((reference / "summary.json").read_text())
  assert reference_summary["wall_s_all_segments"] == reference_summary["wall_s"]


def test_sweep_killed_mid_run_resumes_to_exactly_the_rows_of_an_uninterrupted_sweep(tmp_path):
  iterations = 12
  # Four runs in groups of three: group 1 = two healthy runs and one whose learning rate makes it diverge
  # (frozen by the guard while the others go on), group 2 = the other diverging run (+ padding).
  flags = ["sweep", "--env", "probe-speed", "--axis", "policy_lr=0.0003,1e30", "--seeds", "2", "--samples",
           str(32 * iterations), "--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16",
           "--runs-per-group", "3", "--progress-every", "1", "--checkpoint-every", "2"]
  killed, reference = tmp_path / "killed", tmp_path / "reference"
  _kill_when(flags + ["--out", str(killed)], tmp_path, lambda line: line.startswith("group 2/2 iter 4/"))
  newest = checkpoint.newest_step(str(killed / "checkpoints"))
  assert newest is not None and iterations <= newest < 2 * iterations  # inside group 2
  assert not (killed / "summary.csv").exists()
  killed_s = checkpoint.Checkpointer(str(killed / "checkpoints"), read_only=True).read_meta(newest)["elapsed_s"]

  code, out, err = _run(flags + ["--out", str(killed), "--resume"], tmp_path, "resumed")
  assert code == 3, err
  assert f"resuming from checkpoint step {newest}: group 2/2" in out
  code, _, reference_err = _run(flags + ["--out", str(reference)], tmp_path, "reference")
  assert code == 3, reference_err
  failures = lambda text: sorted(line for line in text.splitlines() if "became non-finite" in line)
  assert failures(err) == failures(reference_err) and len(failures(err)) == 2
  assert "run 2 (policy_lr=1e+30, seed=0)" in err and "run 3 (policy_lr=1e+30, seed=1)" in err

  for name in ("results.csv.gz", "summary.csv"):
    assert (killed / name).read_bytes() == (reference / name).read_bytes(), name
  manifest = json.loads((killed / "sweep.json").read_text())
  assert manifest["resumed_from_step"] == newest and 0 < killed_s
  assert manifest["wall_s_all_segments"] == pytest.approx(killed_s + manifest["wall_s"])
  reference_manifest = json.loads((reference / "sweep.json").read_text())
  assert reference_manifest["wall_s_all_segments"] == reference_manifest["wall_s"]
  _assert_same_final_checkpoint(str(killed / "checkpoints"), str(reference / "checkpoints"))
  with sweep_files.open_results(killed) as f:
    rows = list(csv.DictReader(f))
  assert sorted((int(r["run"]), int(r["iteration"])) for r in rows) == [
      (run, it) for run in range(4) for it in range(1, iterations + 1)]  # no duplicates, none missing
  healthy = [r for r in rows if r["run"] in ("0", "1")]
  assert all(r["nonfinite"] == "0" and np.isfinite(float(r["policy_loss"])) for r in healthy)
  assert all(r["nonfinite"] != "0" for r in rows if r["run"] in ("2", "3") and r["iteration"] == str(iterations))
  with open(killed / "summary.csv") as f:
    status = [r["status"] for r in csv.DictReader(f)]
  assert status[:2] == ["ok", "ok"] and all(s.startswith("nonfinite at iteration") for s in status[2:])


@pytest.mark.parametrize("signum", [signal.SIGTERM, pytest.param(signal.SIGINT, marks=pytest.mark.slow)])  # one signal by default
def test_train_stopped_by_a_signal_checkpoints_where_it_stopped_and_resumes_to_the_same_bits(tmp_path, signum):
  iterations = 30
  flags = ["train", "--env", "probe-speed", "--num-envs", "4", "--unroll-length", "16", "--minibatch-size", "16",
           "--num-epochs", "2", "--total-samples", str(64 * iterations), "--progress-every", "1",
           "--checkpoint-every", "100", "--no-plot"]  # no regular checkpoint before the end
  stopped, reference = tmp_path / "stopped", tmp_path / "reference"
  is_progress = lambda line: line.split()[:1] and line.split()[0].isdigit()
  code, out, err = _signal_when(flags + ["--out", str(stopped)], tmp_path,
                                lambda line: is_progress(line) and int(line.split()[0]) >= 3, signum)
  assert code == 4, f"{out}\n{err}"
  assert f"{signal.Signals(signum).name}: stopping after the compiled chunk in flight" in err
  at = int(err.split("stopped on a signal at iteration ")[1].split()[0])
  assert 3 <= at < iterations and "--resume continues from it" in err
  assert checkpoint.newest_step(str(stopped / "checkpoints")) == at  # saved at the stop, not before
  assert len(json.loads((stopped / "metrics.json").read_text())["samples"]) == at
  assert not (stopped / "summary.json").exists()

  code, out, err = _run(flags + ["--out", str(stopped), "--resume"], tmp_path, "resumed")
  assert code == 0, err
  assert f"from its checkpoint at iteration {at} of {iterations}" in out
  code, _, err = _run(flags + ["--out", str(reference)], tmp_path, "reference")
  assert code == 0, err
  assert (stopped / "metrics.csv").read_bytes() == (reference / "metrics.csv").read_bytes()
  _assert_same_final_checkpoint(str(stopped / "checkpoints"), str(reference / "checkpoints"))


# slow (63 s): a sweep stopped by a signal is the default run's test_paper study-stop test; a killed sweep's resume is above
@pytest.mark.slow
def test_sweep_stopped_by_sigterm_checkpoints_in_its_group_and_resumes_to_the_same_rows(tmp_path):
  iterations = 10
  flags = ["sweep", "--env", "probe-speed", "--seeds", "3", "--samples", str(32 * iterations), "--num-envs", "2",
           "--unroll-length", "16", "--minibatch-size", "16", "--runs-per-group", "2", "--progress-every", "1",
           "--checkpoint-every", "100"]
  stopped, reference = tmp_path / "stopped", tmp_path / "reference"
  code, out, err = _signal_when(flags + ["--out", str(stopped)], tmp_path,
                                lambda line: line.startswith("group 1/2 iter 2/"))
  assert code == 4, f"{out}\n{err}"
  at = int(err.split("stopped on a signal at group 1/2 iteration ")[1].split("/")[0])
  assert 2 <= at < iterations and "--resume continues" in err
  assert checkpoint.newest_step(str(stopped / "checkpoints")) == at
  assert not (stopped / "sweep.json").exists() and (stopped / "results.csv.gz").exists()

  code, out, err = _run(flags + ["--out", str(stopped), "--resume"], tmp_path, "resumed")
  assert code == 0, err
  assert f"resuming from checkpoint step {at}: group 1/2 at iteration {at}/{iterations}" in out
  code, _, err = _run(flags + ["--out", str(reference)], tmp_path, "reference")
  assert code == 0, err
  for name in ("results.csv.gz", "summary.csv"):
    assert (stopped / name).read_bytes() == (reference / name).read_bytes(), name
  _assert_same_final_checkpoint(str(stopped / "checkpoints"), str(reference / "checkpoints"))
