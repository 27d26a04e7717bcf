"""Reliability, in process: checkpoints restore bit for bit and refuse what does not fit, the non-finite guard
freezes and reports a failing run (alone in a vmapped grid), bad inputs fail early naming the field, and the
same config and seed give the same bits twice. The kill-and-resume tests are in test_reliability_kill.py."""

import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import checkpoint, cli, envs, presets, probe_envs
from focops_jax.config import TrainConfig
from focops_jax.train import NONFINITE_QUANTITIES, make_train, nonfinite_quantities

NAN_FROM_STEP = 3 * 16 + 5  # inside iteration 4 of a 16-step unroll


class NanObservationProbe(probe_envs._ProbeEnv):
  """probe-speed's point mass whose *observations* turn NaN from env step `nan_from_step` on (the dynamics,
  reward and cost stay finite). Episodes are long enough that no reset happens in a test."""

  observation_size = 1
  action_size = 1

  def __init__(self, nan_from_step: int = NAN_FROM_STEP, **kwargs):
    super().__init__(cost_threshold=kwargs.pop("cost_threshold", 25.0), **kwargs)
    self.nan_from_step = nan_from_step

  def reset(self, rng):
    v = jax.random.uniform(rng, (1,), jnp.float32, -0.1, 0.1)
    return self._state(v, 0.0, 0.0, 0.0, {"v": v, "t": jnp.zeros((), jnp.int32)})

  def step(self, state, action):
    v = 0.5 * state.info["v"] + 0.5 * jnp.clip(action, -1.0, 1.0)
    t = state.info["t"] + 1
    obs = jnp.where(t >= self.nan_from_step, jnp.nan, v)
    return self._state(obs, v[0], jnp.abs(v[0]), 0.0, {"v": v, "t": t})


envs.register_env("probe-nan-obs", lambda **kw: probe_envs._wrap(NanObservationProbe(**kw), episode_length=1000),
                  replace=True)

TINY = dict(num_envs=2, unroll_length=16, minibatch_size=16, num_epochs=2)
TINY_FLAGS = ["--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16", "--num-epochs", "2"]


def _raw(leaf):
  return np.asarray(jax.random.key_data(leaf) if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key) else leaf)


def assert_trees_identical(a, b):
  leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
  assert jax.tree.structure(a) == jax.tree.structure(b) and len(leaves_a) == len(leaves_b)
  for path, x, y in zip(jax.tree_util.tree_flatten_with_path(a)[0], leaves_a, leaves_b):
    assert x.dtype == y.dtype, path[0]
    np.testing.assert_array_equal(_raw(x), _raw(y), err_msg=jax.tree_util.keystr(path[0]))


# ---- checkpoints ----

@pytest.fixture(scope="module")
def speed_trainer():
  return make_train(TrainConfig(env="probe-speed", total_samples=32 * 8, **TINY))


def test_checkpoint_round_trip_is_bit_exact_and_training_continues_identically(speed_trainer, tmp_path):
  trainer, hp = speed_trainer, speed_trainer.hparams()
  state, _ = trainer.run(trainer.init(None, hp), hp, num_iterations=2)
  checkpoints = checkpoint.Checkpointer(str(tmp_path / "checkpoints"))
  history = {"nu": np.array([0.0, 0.5], np.float32), "samples": np.array([32, 64], np.int32)}
  identity = {"kind": "train", "config": trainer.config}
  checkpoints.save(2, state, history, {"kind": "train", "identity": identity, "iteration": 2})
  restored = checkpoints.restore(jax.eval_shape(trainer.init, None, hp), identity)
  assert restored.step == 2 and restored.meta["iteration"] == 2
  assert_trees_identical(restored.state, state)
  for name, values in history.items():
    assert restored.history[name].dtype == values.dtype
    np.testing.assert_array_equal(restored.history[name], values)
  # The same program from the restored state gives the same bits as from the original.
  continued, metrics = trainer.run(state, hp, num_iterations=2)
  resumed, resumed_metrics = trainer.run(restored.state, hp, num_iterations=2)
  assert_trees_identical(resumed, continued)
  assert_trees_identical(resumed_metrics, metrics)
  checkpoints.close()


def test_typed_prng_keys_survive_a_checkpoint(tmp_path):
  tree = {"key": jax.random.split(jax.random.key(7), 3), "raw": jax.random.PRNGKey(1), "x": jnp.arange(3.0)}
  checkpoints = checkpoint.Checkpointer(str(tmp_path))
  checkpoints.save(1, tree, {}, {"kind": "train", "identity": {}})
  restored = checkpoints.restore(jax.eval_shape(lambda: tree), {"kind": "train"})
  assert jax.dtypes.issubdtype(restored.state["key"].dtype, jax.dtypes.prng_key)
  assert restored.state["raw"].dtype == jnp.uint32
  assert_trees_identical(restored.state, tree)
  np.testing.assert_array_equal(jax.random.uniform(restored.state["key"][1]), jax.random.uniform(tree["key"][1]))


def test_a_save_killed_half_way_is_never_taken_for_a_checkpoint(tmp_path):
  tree = {"x": jnp.arange(4.0)}
  directory = tmp_path / "checkpoints"
  checkpoints = checkpoint.Checkpointer(str(directory))
  for step in (2, 4):
    checkpoints.save(step, {"x": tree["x"] + step}, {}, {"kind": "train", "identity": {}})
  checkpoints.close()
  # What a SIGKILL during orbax's save of step 6 leaves behind (its temporary folder, partly written),
  # and a step folder whose contents were lost (unreadable).
  partial = directory / "6.orbax-checkpoint-tmp"
  (partial / "state.orbax-checkpoint-tmp").mkdir(parents=True)
  (partial / "_CHECKPOINT_METADATA").write_text("{")
  assert checkpoint.newest_step(str(directory)) == 4
  checkpoints = checkpoint.Checkpointer(str(directory))
  assert checkpoints.steps() == [2, 4]
  np.testing.assert_array_equal(checkpoints.restore(jax.eval_shape(lambda: tree), {"kind": "train"}).state["x"],
                                np.arange(4.0) + 4)
  for item in (directory / "4" / "state").iterdir():  # damage the newest: the one before is used
    if item.is_dir():
      for sub in item.rglob("*"):
        if sub.is_file():
          sub.write_bytes(b"garbage")
  messages = []
  restored = checkpoints.restore_newest(jax.eval_shape(lambda: tree), {"kind": "train"}, log=messages.append)
  assert restored.step == 2 and "cannot be read" in messages[0]
  assert any(name.startswith("unreadable-checkpoint-4") for name in os.listdir(tmp_path))  # set aside, kept
  checkpoints.save(4, tree, {}, {"kind": "train", "identity": {}})  # the step can be written again
  checkpoints.save(6, tree, {}, {"kind": "train", "identity": {}})
  assert checkpoints.steps() == [4, 6] and not partial.exists()  # the writer cleared the leftover
  checkpoints.close()


def test_a_checkpoint_of_another_config_version_or_layout_is_refused(speed_trainer, tmp_path):
  trainer, hp = speed_trainer, speed_trainer.hparams()
  state = trainer.init(None, hp)
  checkpoints = checkpoint.Checkpointer(str(tmp_path))
  identity = {"kind": "train", "config": trainer.config}
  checkpoints.save(1, state, {}, {"kind": "train", "identity": identity, "iteration": 1})
  template = jax.eval_shape(trainer.init, None, hp)
  other = {"kind": "train", "config": trainer.config.replace(lam=2.0, num_envs=4)}
  with pytest.raises(checkpoint.CheckpointMismatch, match=r"config\.lam: checkpoint 1\.5, this run 2\.0") as error:
    checkpoints.restore(template, other)
  assert "config.num_envs: checkpoint 2, this run 4" in str(error.value)
  with pytest.raises(checkpoint.CheckpointMismatch, match="not a 'sweep' one"):
    checkpoints.restore(template, {"kind": "sweep", "config": trainer.config})
  with pytest.raises(checkpoint.CheckpointMismatch, match="another layout"):  # e.g. other code's state
    checkpoints.restore({"x": jax.ShapeDtypeStruct((3,), jnp.float32)}, identity)
  checkpoints.save(2, state, {}, {"kind": "train", "identity": identity, "iteration": 2, "format_version": 0})
  with pytest.raises(checkpoint.CheckpointMismatch, match="format version 0, this code reads version 1"):
    checkpoints.restore(template, identity)
  checkpoints.close()


# ---- non-finite guard ----

def test_guard_freezes_a_run_at_its_last_finite_state(speed_trainer):
  trainer, hp = speed_trainer, speed_trainer.hparams()
  healthy, first = trainer.run(trainer.init(None, hp), hp, num_iterations=2)
  # From iteration 3 on an absurd learning rate (a traced hyperparameter: the same compiled program).
  diverging = hp.replace(policy_lr=jnp.float32(1e30))
  state, second = trainer.run(healthy, diverging, num_iterations=2)
  state, third = trainer.run(state, diverging, num_iterations=2)
  metrics = {k: np.concatenate([first[k], second[k], third[k]]) for k in first}
  mask = metrics["nonfinite"]
  np.testing.assert_array_equal(mask[:2], 0)
  assert np.all(mask[2:] == mask[2]) and {"params", "loss"} & set(nonfinite_quantities(mask[2]))
  assert int(state.guard.nonfinite) == mask[2] and int(state.guard.failed_iteration) == 3
  # Frozen: the state is the one after iteration 2, bit for bit (bar the guard's verdict).
  assert_trees_identical(state.replace(guard=healthy.guard), healthy)
  assert int(state.iteration) == 2
  assert np.all(np.isfinite(metrics["policy_loss"][:2])) and np.all(np.isnan(metrics["policy_loss"][2:]))
  assert np.all(metrics["epochs"][2:] == 0) and np.all(np.isnan(metrics["nu"][2:]))
  np.testing.assert_array_equal(metrics["samples"], 32 * np.array([1, 2, 2, 2, 2, 2]))
  assert len(NONFINITE_QUANTITIES) == 5


def test_train_command_reports_a_nonfinite_run_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
  out = tmp_path / "run"
  code = cli.main(["train", "--env", "probe-nan-obs", "--out", str(out), *TINY_FLAGS, "--total-samples",
                   str(32 * 8), "--progress-every", "1", "--checkpoint-every", "2", "--no-plot"])
  err = capsys.readouterr().err
  assert code == cli.EXIT_NONFINITE
  assert "non-finite" in err and "observations" in err and "at iteration 4" in err
  assert "last good checkpoint" in err and "(iteration 2)" in err
  failure = json.loads((out / "failure.json").read_text())
  assert failure["iteration"] == 4 and "observations" in failure["quantities"]
  assert failure["last_good_checkpoint_iteration"] == 2
  assert not (out / "params.npz").exists() and not (out / "summary.json").exists()
  with open(out / "metrics.csv") as f:
    rows = list(csv.DictReader(f))
  assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
  assert [int(r["nonfinite"]) != 0 for r in rows] == [False, False, False, True]
  assert checkpoint.newest_step(str(out / "checkpoints")) == 2
  arrays, history, meta = checkpoint.Checkpointer(str(out / "checkpoints"), read_only=True).read()
  assert meta["iteration"] == 2 and all(np.all(np.isfinite(a)) for a in arrays.values() if a.dtype.kind == "f")
  assert history["samples"].tolist() == [32, 64]


# ---- bad inputs: each fails before any compile, naming the field and what is allowed ----

def _checkpointed_run(tmp_path):
  """A run folder with its config.toml and a checkpoint, as `focops train --num-envs 2 ...` would leave
  (written directly)."""
  config = cli.config_from_args(cli.TrainArgs(env="probe-speed", overrides=cli.TrainOverrides(
      num_envs=2, unroll_length=16, minibatch_size=16, num_epochs=2, total_samples=32 * 4)))
  checkpoints = checkpoint.Checkpointer(str(tmp_path / "run" / "checkpoints"))
  checkpoints.save(2, {"x": jnp.zeros(2)}, {}, {"kind": "train", "identity": cli.train_identity(config),
                                                "iteration": 2})
  checkpoints.close()
  (tmp_path / "run" / presets.RUN_CONFIG_FILE).write_text(presets.dump_toml(config, "paper"))
  return str(tmp_path / "run")


BASE = ["train", "--env", "probe-speed", *TINY_FLAGS, "--total-samples", str(32 * 4)]


@pytest.mark.parametrize("case, argv, message", [
    ("config value", BASE + ["--lam", "-1"], "TrainConfig.lam (temperature lambda) must be > 0, got -1.0"),
    ("config value nan", BASE + ["--nu-max", "nan"], "TrainConfig.nu_max must be >= 0"),
    ("config combination", BASE + ["--minibatch-size", "7"], "minibatch_size=7 must divide"),
    ("env name", ["train", "--env", "hopper-sped"],
     "unknown env 'hopper-sped' (did you mean 'hopper-speed'?); known: "),
    ("algo name", BASE + ["--algo", "ppo-lagrangian"],
     "TrainConfig.algo: unknown algo 'ppo-lagrangian' (did you mean 'ppo_lagrangian'?); known: "),
    ("progress flag", BASE + ["--progress-every", "0"], "--progress-every: expected an integer >= 1, got 0"),
    ("checkpoint flag", BASE + ["--checkpoint-every", "-5"], "--checkpoint-every: expected an integer >= 0"),
    ("resume without checkpoints", BASE + ["--resume", "--checkpoint-every", "0"], "--checkpoint-every must be > 0"),
    ("out is a file", BASE + ["--out", "{file}"], "--out: {file} exists and is not a folder"),
    ("out under a file", BASE + ["--out", "{file}/sub"], "--out: cannot write to {file}/sub"),
    ("resume a missing folder", BASE + ["--out", "{empty}", "--resume"], "--resume: {empty} does not exist"),
    ("resume another config", BASE + ["--out", "{run}", "--resume", "--lam", "2"],
     "--resume: {run} was run with other settings than given here: lam 1.5 -> 2.0. Leave these out"),
    ("overwrite a checkpointed run", BASE + ["--out", "{run}"], "--out: {run} already holds a run (config.toml, "
     "checkpoints); pass --resume to continue it, --force to start anew"),
    ("resume and force", BASE + ["--out", "{run}", "--resume", "--force"], "pass one of them"),
    ("sweep list", ["sweep", "--env", "probe-speed", "--lam", "0,-1"], "--lam: '0' must be > 0"),
    ("sweep number", ["sweep", "--env", "probe-speed", "--nu-max", "abc"], "--nu-max: 'abc' is not a number"),
    ("sweep group size", ["sweep", "--env", "probe-speed", "--runs-per-group", "0"], "--runs-per-group: expected"),
    ("sweep progress", ["sweep", "--env", "probe-speed", "--progress-every", "-1"], "--progress-every: expected"),
    ("sweep resume missing", ["sweep", "--env", "probe-speed", "--out", "{empty}", "--resume"],
     "--resume: {empty} does not exist"),
    ("sweep resume a train run", ["sweep", "--env", "probe-speed", "--out", "{run}", "--resume"],
     "this is a 'train' checkpoint, not a 'sweep' one"),
])
def test_bad_input_fails_early_with_the_field_named(case, argv, message, tmp_path, capsys):
  paths = {"file": str(tmp_path / "a-file"), "empty": str(tmp_path / "empty"), "run": None}
  (tmp_path / "a-file").write_text("x")
  if any("{run}" in a for a in argv):
    paths["run"] = _checkpointed_run(tmp_path)
  argv = [a.format(**paths) for a in argv]
  assert cli.main(argv) == cli.EXIT_BAD_INPUT, case
  err = capsys.readouterr().err
  assert message.format(**paths) in err, err
  assert "Traceback" not in err
  assert not os.path.exists(paths["empty"])  # a refused command creates nothing


def test_a_flag_of_the_wrong_type_is_named_by_the_parser(capsys):
  assert cli.main(["train", "--env", "probe-speed", "--num-envs", "abc"]) == cli.EXIT_BAD_INPUT
  captured = capsys.readouterr()
  assert captured.err == "focops train: error: --num-envs: expected an integer, got 'abc'\n" and not captured.out


def test_a_sweep_resume_with_another_grid_lists_the_differences(tmp_path, capsys):
  from focops_jax.sweep import sweep_identity

  config, axes, seeds = cli.sweep_plan(cli.SweepArgs(env="probe-speed", lam="0.5,1", seeds="2", samples="128",
                                                     num_envs=2, unroll_length=16, minibatch_size=16))
  checkpoints = checkpoint.Checkpointer(str(tmp_path / "checkpoints"))
  checkpoints.save(1, {"x": jnp.zeros(1)}, {}, {"kind": "sweep", "identity": sweep_identity(config, axes, seeds),
                                                "runs_per_group": 4, "group": 0, "group_iterations": 1})
  checkpoints.close()
  (tmp_path / presets.RUN_CONFIG_FILE).write_text(presets.dump_toml(config, "paper"))
  argv = ["sweep", "--env", "probe-speed", "--lam", "0.5,2", "--seeds", "3", "--samples", "256", "--num-envs", "2",
          "--unroll-length", "16", "--minibatch-size", "16", "--out", str(tmp_path), "--resume"]
  assert cli.main(argv) == cli.EXIT_BAD_INPUT
  err = capsys.readouterr().err
  assert "total_samples 128 -> 256" in err and "axes.lam [0.5, 1.0] -> [0.5, 2.0]" in err, err
  assert "seeds [0, 1] -> [0, 1, 2]" in err and "--progress-every, --checkpoint-every" in err
  for flag, value in (("--lam", "0.5,1"), ("--seeds", "2"), ("--samples", "128")):
    argv[argv.index(flag) + 1] = value
  assert cli.main(argv + ["--runs-per-group", "2"]) == cli.EXIT_BAD_INPUT
  assert "--runs-per-group: the checkpointed sweep ran 4 runs per group" in capsys.readouterr().err
  # --resume alone reads the sweep's own config and grid: it gets as far as the group size.
  assert cli.main(["sweep", "--out", str(tmp_path), "--resume", "--runs-per-group", "2"]) == cli.EXIT_BAD_INPUT
  assert "--runs-per-group: the checkpointed sweep ran 4 runs per group" in capsys.readouterr().err


# ---- determinism ----

def test_the_same_config_and_seed_give_identical_metrics_twice_on_cpu(speed_trainer):
  def four_chunks(trainer):
    hp = trainer.hparams()
    state, chunks = trainer.init(None, hp), []
    for _ in range(4):
      state, metrics = trainer.run(state, hp, num_iterations=2)
      chunks.append(metrics)
    return state, chunks

  first_state, first = four_chunks(speed_trainer)
  second_state, second = four_chunks(make_train(speed_trainer.config))  # built and compiled anew
  assert_trees_identical(second, first)
  assert_trees_identical(second_state, first_state)
