"""The `focops` command in a fresh interpreter (nothing imported beforehand): probe envs are found by name."""

import os
import subprocess
import sys


def test_train_on_a_probe_env_from_a_fresh_interpreter(tmp_path):
  out = tmp_path / "run"
  done = subprocess.run(
      [sys.executable, "-m", "focops_jax.cli", "train", "--env", "probe-speed", "--total-samples", "128",
       "--num-envs", "4", "--unroll-length", "16", "--minibatch-size", "16", "--num-epochs", "1",
       "--checkpoint-every", "0", "--no-plot", "--out", str(out)],
      capture_output=True, text=True, timeout=300, cwd=os.path.dirname(os.path.dirname(__file__)))
  assert done.returncode == 0, done.stderr[-2000:]
  assert (out / "metrics.csv").exists() and (out / "params.npz").exists()
  assert "Failed to import" not in done.stdout + done.stderr  # mujoco.mjx's notices of its optional warp backend
