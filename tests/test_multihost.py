"""`focops sweep` as 2 processes of one job (jax.distributed on localhost, JAX's CPU collectives: gloo), each
with 1 CPU device, equals the same grid in one process with 2 devices, file for file; when one process is
killed the other stops at its next chunk with a clear message, and a `--resume` in one process reaches the
results of the uninterrupted sweep.

Why the reference has 2 devices: the 2-process mesh has 2 devices, so each device steps the same vmapped
program (3 runs) as in the one-process sweep over 2 devices, and results.csv.gz is identical byte for byte.
(On 1 device the program is vmapped over all 6 runs; XLA may then round differently: tests/test_sweep_devices.py.)
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from focops_jax import checkpoint, multihost, names, sweep_files

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# 8 iterations of 4 envs x 32 steps: the 100-step episodes end (iterations 4 and 7), so returns are compared.
FLAGS = ["--env", "probe-speed", "--total-samples", str(4 * 32 * 8), "--num-envs", "4", "--unroll-length", "32",
         "--minibatch-size", "32", "--lam", "0.5,1.5,3.0", "--seeds", "2", "--progress-every", "2",
         "--checkpoint-every", "2"]
FILES = ("results.csv.gz", "summary.csv")


def _port() -> int:
  with socket.socket() as s:
    s.bind(("localhost", 0))
    return s.getsockname()[1]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
  root = tmp_path_factory.mktemp("multihost")
  (root / "config.toml").write_text("num_epochs = 2\n")
  return root


def _env(workdir, devices: int) -> dict:
  # One compile cache for the module: the killed job and the resume reuse the programs compiled before.
  return dict(os.environ, PYTHONPATH=ROOT, JAX_PLATFORMS="cpu",
              XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
              FOCOPS_COMPILE_CACHE=str(workdir / "xla-cache"), FOCOPS_COMPILE_CACHE_MIN_SECS="0")


def _argv(workdir, out, *extra) -> list:
  return [sys.executable, "-m", "focops_jax.cli", "sweep", *FLAGS, "--config", str(workdir / "config.toml"),
          "--out", str(out), *extra]


def _one_process(workdir, out, *extra) -> subprocess.CompletedProcess:
  done = subprocess.run(_argv(workdir, out, *extra), env=_env(workdir, 2), cwd=ROOT, capture_output=True, text=True,
                        timeout=600)
  assert done.returncode == 0, done.stderr[-3000:]
  return done


def _start(workdir, out, port, process_id, **popen) -> subprocess.Popen:
  argv = _argv(workdir, out, "--coordinator", f"localhost:{port}", "--num-processes", "2",
               "--process-id", str(process_id))
  return subprocess.Popen(argv, env=_env(workdir, 1), cwd=ROOT, text=True, **popen)


def _log(workdir, name):
  return open(workdir / name, "w")


@pytest.fixture(scope="module")
def reference(workdir):
  out = workdir / "reference"
  _one_process(workdir, out)
  return out


def _same_folder(a, b):
  for name in FILES:
    assert (a / name).read_bytes() == (b / name).read_bytes(), name
  with np.load(a / "policies" / "group_000.npz") as x, np.load(b / "policies" / "group_000.npz") as y:
    assert sorted(x.files) == sorted(y.files)
    for key in x.files:
      np.testing.assert_array_equal(x[key], y[key], err_msg=key)


def test_two_processes_write_the_folder_of_a_one_process_sweep(workdir, reference):
  out, port = workdir / "two", _port()
  with _log(workdir, "two-1.log") as log1:
    other = _start(workdir, out, port, 1, stdout=log1, stderr=subprocess.STDOUT)
    main = _start(workdir, out, port, 0, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    stdout, stderr = main.communicate(timeout=600)
    assert other.wait(timeout=120) == 0, (workdir / "two-1.log").read_text()[-3000:]
  assert main.returncode == 0, stderr[-3000:]
  assert "over 2 processes" in stdout and "group 1/1 iter 8/8" in stdout
  _same_folder(out, reference)
  assert sorted(os.listdir(out)) == sorted(os.listdir(reference))
  manifest = json.loads((out / "sweep.json").read_text())
  assert manifest["num_processes"] == 2 and manifest["num_devices"] == 2 and manifest["runs_per_group"] == 6
  assert "group 1/1" not in (workdir / "two-1.log").read_text()  # process 0 alone reports


# slow (52 s, two processes): the default run keeps the two-process sweep against the one-process one
@pytest.mark.slow
def test_a_killed_process_stops_the_other_and_a_resume_on_one_process_ends_the_same(workdir, reference):
  out, port = workdir / "killed", _port()
  with _log(workdir, "killed-1.log") as log1, _log(workdir, "killed-0.err") as err0:
    victim = _start(workdir, out, port, 1, stdout=log1, stderr=subprocess.STDOUT)
    survivor = _start(workdir, out, port, 0, stdout=subprocess.PIPE, stderr=err0)
    lines = []
    for line in survivor.stdout:  # iteration 4 reported: the checkpoint at 2 is complete
      lines.append(line)
      if "iter 4/8" in line:
        break
    assert lines and "iter 4/8" in lines[-1], "".join(lines)
    victim.send_signal(signal.SIGKILL)
    killed_at = time.monotonic()
    lines += survivor.stdout.readlines()
    code = survivor.wait(timeout=300)
    waited = time.monotonic() - killed_at
    victim.wait(timeout=60)
  message = (workdir / "killed-0.err").read_text()
  assert code == multihost.EXIT_PEER_LOST, (code, message[-3000:])
  assert waited < 60, waited  # the next collective fails at once: no heartbeat timeout to wait out
  assert "another process of the job has died" in message and "--resume" in message, message[-3000:]
  assert "newest complete checkpoint is step" in message
  assert not (out / "sweep.json").exists()
  newest = checkpoint.newest_step(str(out / "checkpoints"))
  assert newest is not None and 2 <= newest < 8
  assert f"newest complete checkpoint is step {newest} " in message
  # Resumed as one process (2 devices): the folder of the uninterrupted sweep.
  done = _one_process(workdir, out, "--resume")
  assert f"resuming from checkpoint step {newest}" in done.stdout
  _same_folder(out, reference)


def test_launch_is_read_from_the_flags_then_focops_then_torchrun_variables():
  assert multihost.launch_from(environ={}) is None  # the default: one process, nothing contacted
  launch = multihost.launch_from(None, "h:1", 2, 1, environ={})
  assert (launch.coordinator, launch.num_processes, launch.process_id, launch.auto) == ("h:1", 2, 1, False)
  env = {"FOCOPS_DISTRIBUTED": "env", "FOCOPS_COORDINATOR": "a:5", "FOCOPS_NUM_PROCESSES": "4",
         "FOCOPS_PROCESS_ID": "0", "FOCOPS_HEARTBEAT_TIMEOUT": "20"}
  launch = multihost.launch_from(environ=env)
  assert (launch.coordinator, launch.num_processes, launch.process_id, launch.heartbeat_timeout_s) == ("a:5", 4, 0, 20)
  torchrun = {"MASTER_ADDR": "m", "MASTER_PORT": "29500", "WORLD_SIZE": "3", "RANK": "2"}
  launch = multihost.launch_from("env", environ=torchrun)
  assert (launch.coordinator, launch.num_processes, launch.process_id) == ("m:29500", 3, 2)
  assert multihost.launch_from(environ=torchrun) is None  # torchrun's variables alone do not turn it on
  assert multihost.launch_from("auto", environ={}).auto
  for args, env, message in [(("env",), {}, "missing --coordinator"), ((None, "h", 2, 0), {}, "HOST:PORT"),
                             ((None, "h:1", 2, 2), {}, "--process-id"), (("cluster",), {}, "--distributed"),
                             (("off", "h:1"), {}, "need --distributed env"),
                             (("env",), {**torchrun, "RANK": "x"}, "RANK")]:
    with pytest.raises(ValueError, match=message):
      multihost.launch_from(*args, environ=env)


@pytest.mark.slow
def test_a_group_the_processes_cannot_split_is_padded_on_resume(workdir):
  """Started as 1 process (1 device) with 3 runs per group, stopped by SIGTERM, resumed as 2 processes:
  each group is stepped as 4 runs (one copy of its last, dropped). The per-device program then differs
  (2 runs, not 3), so allclose to the uninterrupted sweep rather than identical."""
  import csv

  reference, moved = workdir / "pad-reference", workdir / "pad-moved"
  env = _env(workdir, 1)
  done = subprocess.run(_argv(workdir, reference, "--runs-per-group", "3"), env=env, cwd=ROOT, capture_output=True,
                        text=True, timeout=600)
  assert done.returncode == 0, done.stderr[-3000:]
  first = subprocess.Popen(_argv(workdir, moved, "--runs-per-group", "3"), env=env, cwd=ROOT, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
  for line in first.stdout:
    if "group 1/2 iter 4/8" in line:
      first.send_signal(signal.SIGTERM)
      break
  first.stdout.read()
  assert first.wait(timeout=300) == 4  # interrupt.EXIT_STOPPED, with a checkpoint
  port = _port()
  with _log(workdir, "pad-1.log") as log1:
    other = subprocess.Popen(_argv(workdir, moved, "--resume", "--coordinator", f"localhost:{port}",
                                   "--num-processes", "2", "--process-id", "1"),
                             env=env, cwd=ROOT, text=True, stdout=log1, stderr=subprocess.STDOUT)
    main = subprocess.run(_argv(workdir, moved, "--resume", "--coordinator", f"localhost:{port}",
                                "--num-processes", "2", "--process-id", "0"),
                          env=env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert other.wait(timeout=120) == 0
  assert main.returncode == 0, main.stderr[-3000:]
  assert "each group stepped as 4 runs" in main.stdout

  def read(folder):
    with sweep_files.open_results(folder) as f:
      return list(csv.DictReader(f))

  a, b = read(reference), read(moved)
  assert [(r["run"], r["iteration"]) for r in a] == [(r["run"], r["iteration"]) for r in b] and len(a) == 6 * 8
  for name in (names.RETURN_ITER_MEAN, "nu", "policy_loss", "value_loss", "kl"):
    np.testing.assert_allclose([float(r[name]) for r in b], [float(r[name]) for r in a], rtol=1e-5, atol=1e-6,
                               err_msg=name)


STUDY = ["-m", "experiments.paper", "thresholds", "--envs", "probe-speed", "--seeds", "2", "--samples",
         str(4 * 32 * 8), "--progress-every", "4", "--set", "num_envs=4", "unroll_length=32", "minibatch_size=32",
         "num_epochs=2"]


@pytest.mark.slow  # about 2 minutes on 2 cores; the sweep tests above cover the same machinery by default
def test_a_study_runs_as_two_processes_and_builds_what_one_process_builds(workdir):
  """`experiments.paper` (`focops paper`) as 2 processes: the sweep folder and the study's table are the
  one-process study's (on 2 devices, as above); process 1 writes nothing and builds nothing."""
  one, two, port = workdir / "study-one", workdir / "study-two", _port()
  done = subprocess.run([sys.executable, *STUDY, "--out", str(one)], env=_env(workdir, 2), cwd=ROOT,
                        capture_output=True, text=True, timeout=600)
  assert done.returncode == 0, done.stderr[-3000:]
  argv = lambda pid: [sys.executable, *STUDY, "--out", str(two), "--coordinator", f"localhost:{port}",
                      "--num-processes", "2", "--process-id", str(pid)]
  with _log(workdir, "study-1.log") as log1:
    other = subprocess.Popen(argv(1), env=_env(workdir, 1), cwd=ROOT, text=True, stdout=log1, stderr=subprocess.STDOUT)
    main = subprocess.run(argv(0), env=_env(workdir, 1), cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert other.wait(timeout=120) == 0, (workdir / "study-1.log").read_text()[-3000:]
  assert main.returncode == 0, main.stderr[-3000:]
  assert "thresholds: written under" in main.stdout
  assert "written under" not in (workdir / "study-1.log").read_text()
  [sweep] = os.listdir(one / "sweeps")
  for name in FILES:
    assert (two / "sweeps" / sweep / name).read_bytes() == (one / "sweeps" / sweep / name).read_bytes(), name
  tables = sorted(p for p in os.listdir(one) if p.endswith((".csv", ".json", ".md")))
  assert tables and tables == sorted(p for p in os.listdir(two) if p.endswith((".csv", ".json", ".md")))
  for name in tables:
    if name.endswith(".csv"):
      assert (two / name).read_text() == (one / name).read_text(), name
