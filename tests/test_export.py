"""`focops export` and focops_jax/numpy_policy.py: the NumPy policy acts as the trained JAX policy does
(trainer.act, deterministic) to 1e-5, imports without JAX, and bad inputs exit with code 2."""

import json
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

from focops_jax import checkpoint, cli, numpy_policy
from focops_jax.saved_policy import load_saved_policy
from focops_jax.train import make_train

TINY_FLAGS = ["--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16", "--num-epochs", "2"]
MODULE_PATH = numpy_policy.__file__


@pytest.fixture(scope="module")
def probe_run(tmp_path_factory):
  out = tmp_path_factory.mktemp("export") / "run"
  code = cli.main(["train", "--env", "probe-speed", "--out", str(out), *TINY_FLAGS, "--total-samples", str(32 * 4),
                   "--checkpoint-every", "4", "--progress-every", "4", "--no-plot"])
  assert code == 0
  return out


@pytest.fixture(scope="module")
def exported(probe_run):
  path = probe_run / "policy.npz"
  assert cli.main(["export", str(probe_run), str(path)]) == 0
  return path


def _final_state(run):
  """The trained state as the run's last checkpoint holds it, and its trainer."""
  config = load_saved_policy(str(run)).config
  trainer = make_train(config)
  checkpoints = checkpoint.Checkpointer(str(run / "checkpoints"), read_only=True)
  try:
    restored = checkpoints.restore(jax.eval_shape(trainer.init, None, trainer.hparams()), cli.train_identity(config))
  finally:
    checkpoints.close()
  return trainer, restored.state


def test_numpy_policy_matches_the_jax_policy(probe_run, exported):
  trainer, state = _final_state(probe_run)
  policy = numpy_policy.load(str(exported))
  obs = np.linspace(-3.0, 3.0, 101, dtype=np.float32)[:, None]  # beyond +-obs_clip std's: clipping is exercised
  assert np.any(np.abs(policy.normalize(obs)) == trainer.config.obs_clip)
  expected = np.asarray(trainer.act(state, obs, deterministic=True))
  np.testing.assert_allclose(policy.act(obs), expected, rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(policy.act(obs[7]), expected[7], rtol=1e-5, atol=1e-5)  # one observation
  np.testing.assert_allclose(policy.log_std, np.asarray(state.agent.policy_params["params"]["log_std"]))
  with np.load(exported) as arrays:
    assert str(arrays["env"]) == "probe-speed" and str(arrays["algo"]) == "focops"
    assert int(arrays["format_version"]) == numpy_policy.FORMAT_VERSION


def test_stochastic_numpy_actions_are_the_policy_gaussian(exported):
  policy = numpy_policy.load(str(exported))
  obs = np.zeros((20000, 1), np.float32)
  samples = policy.act(obs, deterministic=False, rng=np.random.default_rng(0))
  np.testing.assert_allclose(samples.mean(0), policy.act(obs[0]), atol=0.02)
  np.testing.assert_allclose(samples.std(0), np.exp(policy.log_std), rtol=0.03)
  with pytest.raises(ValueError, match="needs rng"):
    policy.act(obs[0], deterministic=False)


def test_numpy_policy_module_needs_no_jax(exported, tmp_path):
  """The module copied alone into an empty folder acts; and the package's import of it loads no JAX."""
  shutil.copy(MODULE_PATH, tmp_path / "numpy_policy.py")
  program = ("import sys\n"
             "import numpy_policy\n"
             f"print(numpy_policy.load({str(exported)!r}).act([0.1]).tolist())\n"
             "import focops_jax.numpy_policy\n"
             "assert 'jax' not in sys.modules and 'flax' not in sys.modules, 'imported jax'\n")
  done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=60, cwd=tmp_path)
  assert done.returncode == 0, done.stderr
  expected = numpy_policy.load(str(exported)).act(np.array([0.1], np.float32))
  np.testing.assert_allclose(json.loads(done.stdout.strip()), expected, rtol=1e-6)


def test_export_from_a_checkpoint_equals_the_params_file(probe_run, exported, tmp_path):
  out = tmp_path / "from-checkpoint.npz"
  assert cli.main(["export", str(probe_run / "checkpoints"), str(out)]) == 0
  with np.load(exported) as a, np.load(out) as b:
    for name in a.files:
      if a[name].dtype.kind == "f":
        np.testing.assert_allclose(b[name], a[name], rtol=1e-6, err_msg=name)


def test_numpy_policy_refuses_inconsistent_arrays(exported):
  with np.load(exported) as npz:
    arrays = {name: npz[name] for name in npz.files}
  with pytest.raises(ValueError, match="do not chain"):
    numpy_policy.NumpyPolicy.from_arrays({**arrays, "hidden_1_kernel": arrays["hidden_1_kernel"][:3]})
  with pytest.raises(ValueError, match="format version 9"):
    numpy_policy.NumpyPolicy.from_arrays({**arrays, "format_version": np.asarray(9)})


@pytest.mark.parametrize("case, argv, message", [
    ("missing run", ["{missing}", "{tmp}/p.npz"], "RUN: {missing} does not exist"),
    ("not an npz", ["{run}", "{tmp}/p.txt"], "OUT: expected a path ending in .npz"),
    ("out is a folder", ["{run}", "{tmp}/folder.npz"], "OUT: {tmp}/folder.npz is a folder"),
    ("out under a file", ["{run}", "{tmp}/file/p.npz"], "OUT: {tmp}/file exists and is not a folder"),
])
def test_bad_export_input_fails_with_exit_code_2(case, argv, message, probe_run, tmp_path, capsys):
  (tmp_path / "folder.npz").mkdir()
  (tmp_path / "file").write_text("x")
  paths = {"missing": str(tmp_path / "nope"), "tmp": str(tmp_path), "run": str(probe_run)}
  assert cli.main(["export", *[a.format(**paths) for a in argv]]) == cli.EXIT_BAD_INPUT, case
  err = capsys.readouterr().err
  assert message.format(**paths) in err and "Traceback" not in err, err
