"""The command lines' persistent compilation cache: where it lives, how it is switched off, and that a second
identical `focops train` in a fresh interpreter loads its programs from it instead of compiling them."""

import os
import subprocess
import sys

import pytest

from focops_jax import compile_cache

ROOT = os.path.dirname(os.path.dirname(__file__))


def test_directory_default_override_and_off(monkeypatch, tmp_path):
  monkeypatch.delenv(compile_cache.ENV_VAR, raising=False)
  monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
  assert compile_cache.chosen_dir() == str(tmp_path / "xdg" / "focops-jax" / "xla")
  monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))  # jax's own variable is respected
  assert compile_cache.chosen_dir() == str(tmp_path / "jax")
  monkeypatch.setenv(compile_cache.ENV_VAR, str(tmp_path / "mine"))
  assert compile_cache.chosen_dir() == str(tmp_path / "mine")
  for off in ("off", "", "0", "None"):
    monkeypatch.setenv(compile_cache.ENV_VAR, off)
    assert compile_cache.chosen_dir() is None and compile_cache.enable() is None


def test_a_bad_minimum_compile_time_is_named(monkeypatch, tmp_path):
  monkeypatch.setenv(compile_cache.ENV_VAR, str(tmp_path / "cache"))
  monkeypatch.setenv(compile_cache.MIN_SECS_VAR, "soon")
  with pytest.raises(ValueError, match=compile_cache.MIN_SECS_VAR):
    compile_cache.enable()


def _train(out, cache_dir):
  env = dict(os.environ, **{compile_cache.ENV_VAR: str(cache_dir), compile_cache.MIN_SECS_VAR: "0"})
  done = subprocess.run(
      [sys.executable, "-m", "focops_jax.cli", "train", "--env", "probe-speed", "--total-samples", "128",
       "--num-envs", "4", "--unroll-length", "16", "--minibatch-size", "16", "--num-epochs", "1",
       "--checkpoint-every", "0", "--no-plot", "--out", str(out)],
      capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
  assert done.returncode == 0, done.stderr[-2000:]


def test_a_second_identical_run_reads_the_cache_instead_of_writing(tmp_path):
  cache = tmp_path / "cache"
  _train(tmp_path / "first", cache)
  entries = sorted(os.listdir(cache))
  assert any("train" in name or "run" in name for name in entries), entries  # the training program is kept
  _train(tmp_path / "second", cache)
  assert sorted(os.listdir(cache)) == entries  # every program of the rerun was found: nothing new written
