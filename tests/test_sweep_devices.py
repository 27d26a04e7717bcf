"""The sweep grid spread over several devices (4 forced host CPU devices, in a subprocess because the device
count is fixed when JAX starts) equals the same grid on one device, and resumes on another device count."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = r"""
import json, sys
import jax, numpy as np
from focops_jax import probe_envs
from focops_jax.config import TrainConfig
from focops_jax.sweep import run_sweep

out, num_devices, runs_per_group, stop_after = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
config = TrainConfig(env="probe-speed", total_samples=4 * 16 * 6, num_envs=4, unroll_length=16,
                     minibatch_size=16, num_epochs=2)
kwargs = dict(out_dir=out, progress_every=2, num_devices=num_devices, log=lambda line: None)
if runs_per_group != "none":
  kwargs["runs_per_group"] = int(runs_per_group)
if stop_after != "none":  # a sweep killed after its first checkpoint: raise from the log callback
  class Stop(Exception):
    pass
  seen = []
  def log(line):
    seen.append(line)
    if line.startswith("group 1/") and "iter 4/" in line:  # after the checkpoint at 2
      raise Stop
  kwargs["log"] = log
if "--resume" in sys.argv:
  kwargs["resume"] = True
kwargs["checkpoint_every"] = 2
try:
  result = run_sweep(config, {"lam": (0.5, 1.5, 3.0)}, seeds=(0, 1), **kwargs)
except Exception as error:
  if type(error).__name__ != "Stop":
    raise
  print(json.dumps({"stopped": True}))
  sys.exit(0)
np.savez(out + "/metrics.npz", **result.metrics)
print(json.dumps({"devices": len(jax.devices()), "runs_per_group": result.runs_per_group,
                  "traces": result.traces}))
"""


def _run(tmp_path, name, devices_visible, num_devices, runs_per_group="none", stop_after="none", resume=False):
  out = str(tmp_path / name)
  env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices_visible}",
             JAX_PLATFORMS="cpu")
  argv = [sys.executable, "-c", SCRIPT, out, str(num_devices), str(runs_per_group), stop_after]
  argv += ["--resume"] if resume else []
  done = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=os.path.dirname(os.path.dirname(__file__)),
                        timeout=600)
  assert done.returncode == 0, done.stderr[-3000:]
  info = json.loads(done.stdout.strip().splitlines()[-1])
  metrics = dict(np.load(out + "/metrics.npz")) if not info.get("stopped") else None
  return info, metrics, out


@pytest.mark.slow  # about 2 minutes on 2 cores; tests/test_multihost.py covers a sharded sweep and a resume on another count by default
def test_a_grid_sharded_over_four_devices_equals_it_on_one_and_resumes_on_two(tmp_path):
  one_info, one, _ = _run(tmp_path, "one", devices_visible=4, num_devices=1)
  four_info, four, out = _run(tmp_path, "four", devices_visible=4, num_devices=4)
  assert four_info["devices"] == 4 and four_info["traces"] == 1
  assert four_info["runs_per_group"] == 8  # 6 runs padded to a multiple of 4 devices
  assert one.keys() == four.keys()
  for name in one:
    np.testing.assert_allclose(four[name], one[name], rtol=1e-5, atol=1e-6, err_msg=name)
  # Killed after its first checkpoint on 4 devices, resumed on 2: the same results.
  _run(tmp_path, "moved", devices_visible=4, num_devices=4, stop_after="group1")
  moved_info, moved, _ = _run(tmp_path, "moved", devices_visible=2, num_devices=2, resume=True)
  assert moved_info["runs_per_group"] == 8
  for name in one:
    np.testing.assert_allclose(moved[name], one[name], rtol=1e-5, atol=1e-6, err_msg=name)
