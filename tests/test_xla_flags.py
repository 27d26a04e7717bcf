"""The humanoid tasks' XLA CPU workaround (focops_jax/xla_flags.py): when it is set, and the user's say."""

import json
import os
import subprocess
import sys

from focops_jax import xla_flags

FLAG = xla_flags.CPU_SCHEDULER_FLAG


def test_set_for_a_humanoid_task_only_and_once():
  environ = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"}
  assert not xla_flags.avoid_cpu_hang(["hopper-speed", "ant-circle", "probe-speed"], environ)
  assert environ == {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"}
  assert xla_flags.avoid_cpu_hang(["hopper-speed", "humanoid-speed"], environ)
  assert environ["XLA_FLAGS"] == f"--xla_cpu_multi_thread_eigen=false {FLAG}=false"
  assert not xla_flags.avoid_cpu_hang(["humanoid-circle"], environ)  # named now: not added twice
  empty = {}
  assert xla_flags.avoid_cpu_hang(["humanoid-circle"], empty) and empty["XLA_FLAGS"] == f"{FLAG}=false"


def test_a_user_setting_of_the_flag_wins():
  for value in ("true", "false"):
    environ = {"XLA_FLAGS": f"--xla_dump_to=/tmp/x {FLAG}={value}"}
    assert not xla_flags.avoid_cpu_hang(["humanoid-speed"], environ)
    assert environ["XLA_FLAGS"] == f"--xla_dump_to=/tmp/x {FLAG}={value}"
  environ = {"XLA_FLAGS": f"{FLAG}_other=1"}  # a flag that merely starts with the same text is another flag
  assert xla_flags.avoid_cpu_hang(["humanoid-speed"], environ)


def _fresh_python(code: str) -> subprocess.CompletedProcess:
  env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
  return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)


def test_the_sweep_plan_sets_it_before_jax_starts_and_xla_accepts_it(tmp_path):
  # A fresh interpreter: XLA reads XLA_FLAGS once, when its backend starts.
  code = ("import json, os; from focops_jax.sweep_cli import SweepArgs, validate_sweep\n"
          "from jax._src import xla_bridge\n"
          f"for env, out in (('hopper-speed', {str(tmp_path / 'a')!r}), ('humanoid-speed', {str(tmp_path / 'b')!r})):\n"
          "  validate_sweep(SweepArgs(env=env, out=out))\n"
          "  print(json.dumps([env, os.environ.get('XLA_FLAGS'), xla_bridge.backends_are_initialized()]))\n"
          "import jax; print(float(jax.jit(lambda x: x * 2)(1.5)))")
  lines = _fresh_python(code).stdout.splitlines()
  assert json.loads(lines[0]) == ["hopper-speed", None, False]
  assert json.loads(lines[1]) == ["humanoid-speed", f"{FLAG}=false", False]
  assert lines[2] == "3.0"  # XLA took the flag (an unknown one aborts the process)


def test_too_late_it_warns_and_leaves_xla_flags_alone():
  code = ("import os, jax; jax.devices(); from focops_jax import xla_flags\n"
          "print(xla_flags.avoid_cpu_hang(['humanoid-speed']), os.environ.get('XLA_FLAGS'))")
  done = _fresh_python(code)
  assert done.stdout.split() == ["False", "None"]
  assert "backend started before" in done.stderr and f"XLA_FLAGS={FLAG}=false" in done.stderr


def test_a_resumed_humanoid_sweep_sets_it_before_the_checkpoint_starts_jax(tmp_path):
  # Reading a checkpoint starts JAX's backend (orbax), so --resume must take the task from config.toml first.
  folder = tmp_path / "sweep"
  (folder / "checkpoints").mkdir(parents=True)
  code = ("import os; from focops_jax import presets; from focops_jax.sweep_cli import SweepArgs, validate_sweep\n"
          "from jax._src import xla_bridge\n"
          f"folder = {str(folder)!r}\n"
          "open(os.path.join(folder, presets.RUN_CONFIG_FILE), 'w').write("
          "presets.dump_toml(presets.preset_config('paper', 'humanoid-speed')))\n"
          "try:\n"
          "  validate_sweep(SweepArgs(out=folder, resume=True))\n"
          "except ValueError as error:\n"
          "  print('refused:', 'checkpoint' in str(error))\n"
          "print(os.environ.get('XLA_FLAGS'))")
  done = _fresh_python(code)
  assert done.stdout.splitlines() == ["refused: True", f"{FLAG}=false"]  # no checkpoint there, flag set first
  assert "backend started before" not in done.stderr
