"""Presets and config files: a preset round-trips through a TOML file, preset < file < flags, the fast
preset changes only the batch structure, and a bad file fails before anything compiles, naming the key or
field (exit code 2). Nothing here compiles."""

import dataclasses
import math
import re

import pytest

from focops_jax import cli, presets
from focops_jax.config import ALGORITHM_SETTINGS, TrainConfig

CASES = [("probe-speed", "focops"), ("hopper-speed", "cpo"), ("ant-circle", "focops"),
         ("humanoid-circle", "ppo_lagrangian"), ("walker2d-speed", "trpo_lagrangian")]


@pytest.mark.parametrize("preset", presets.PRESET_NAMES)
@pytest.mark.parametrize("env, algo", CASES)
def test_a_preset_round_trips_through_a_config_file(preset, env, algo, tmp_path):
  config = presets.preset_config(preset, env, algo=algo)
  path = tmp_path / "config.toml"
  path.write_text(presets.dump_toml(config, preset))
  resolved = presets.resolve(config_file=str(path))
  assert resolved.config == config and resolved.preset == preset
  assert cli.config_from_args(cli.TrainArgs(config=str(path))) == config  # the CLI's path, no flags


def test_non_default_values_round_trip_too(tmp_path):
  config = presets.preset_config("paper", "probe-speed", nu_max=math.inf, hidden_sizes=(32, 16), cost_threshold=10.0,
                                 eta=0.015, l2_coef=3e-3, value_loss="half_mse", bootstrap_on_truncation=False,
                                 policy_lr=1e-5, seed=12345)
  path = tmp_path / "config.toml"
  path.write_text(presets.dump_toml(config))
  loaded = presets.resolve(config_file=str(path)).config
  assert loaded == config and math.isinf(loaded.nu_max) and loaded.hidden_sizes == (32, 16)
  assert all(type(getattr(loaded, f.name)) is type(getattr(config, f.name)) for f in dataclasses.fields(TrainConfig))


def test_precedence_is_preset_then_config_file_then_explicit_flags(tmp_path):
  path = tmp_path / "mine.toml"
  path.write_text('preset = "fast"\nenv = "ant-speed"\nnum_envs = 4096\nlam = 1.0\ndelta = 0.03\n')
  config = cli.config_from_args(cli.TrainArgs(config=str(path), overrides=cli.TrainOverrides(lam=2.0)))
  assert config.env == "ant-speed"                               # the file's, no --env given
  assert (config.unroll_length, config.minibatch_size) == (32, 8192)  # the file's preset
  assert config.num_envs == 4096 and config.delta == 0.03        # the file over the preset
  assert config.lam == 2.0                                       # the flag over the file
  config = cli.config_from_args(cli.TrainArgs(env="hopper-speed", preset="paper", config=str(path)))
  assert config.env == "hopper-speed" and config.unroll_length == 64 and config.num_envs == 4096


def test_the_paper_preset_is_the_default_and_is_paper_config():
  from focops_jax.config import paper_config

  for env, algo in CASES:
    assert cli.config_from_args(cli.TrainArgs(env=env, overrides=cli.TrainOverrides(algo=algo))) == \
        paper_config(env, algo=algo)
  assert cli.config_from_args(cli.TrainArgs()).env == "hopper-speed"


@pytest.mark.parametrize("algo", list(ALGORITHM_SETTINGS))
@pytest.mark.parametrize("env", ["hopper-speed", "ant-circle"])
def test_the_fast_preset_changes_only_the_batch_structure(env, algo):
  paper = presets.preset_config("paper", env, algo=algo)
  fast = presets.preset_config("fast", env, algo=algo)
  changed = {f.name for f in dataclasses.fields(TrainConfig) if getattr(paper, f.name) != getattr(fast, f.name)}
  assert changed == {"num_envs", "unroll_length", "minibatch_size", "num_epochs"}
  assert (fast.batch_size, fast.minibatch_size, fast.num_minibatches, fast.num_epochs) == (65536, 8192, 8, 4)


def test_a_sweep_takes_its_base_config_from_the_file_and_flags_win(tmp_path):
  path = tmp_path / "base.toml"
  path.write_text('env = "probe-speed"\nalgo = "ppo_lagrangian"\ntotal_samples = 4096\nnum_envs = 4\n'
                  'unroll_length = 16\nminibatch_size = 16\n')
  config, axes, seeds = cli.sweep_plan(cli.SweepArgs(config=str(path), lam="0.5,1"))
  assert (config.env, config.algo, config.total_samples, config.batch_size) == ("probe-speed", "ppo_lagrangian",
                                                                                4096, 64)
  config, _, _ = cli.sweep_plan(cli.SweepArgs(config=str(path), samples="2048", num_envs=2))
  assert config.total_samples == 2048 and config.num_envs == 2
  assert cli.sweep_plan(cli.SweepArgs(env="probe-speed"))[0].total_samples == 1_000_000  # as before


def test_the_cli_takes_the_short_algo_names_from_flags_and_files(tmp_path):
  train = cli.config_from_args(cli.TrainArgs(env="hopper-speed", overrides=cli.TrainOverrides(algo="trpo-lag")))
  assert (train.algo, train.delta, train.init_log_std) == ("trpo_lagrangian", 0.01, -1.0)  # its Table 3 column
  sweep, _, _ = cli.sweep_plan(cli.SweepArgs(env="hopper-speed", algo="ppo-lag"))
  assert (sweep.algo, sweep.nu_max) == ("ppo_lagrangian", 1.0)
  assert cli.sweep_out_dir(cli.SweepArgs(env="hopper-speed", algo="ppo-lag"), sweep).endswith("-ppo_lagrangian")
  path = tmp_path / "short.toml"
  path.write_text('env = "hopper-speed"\nalgo = "ppo-lag"\n')
  loaded = presets.resolve(config_file=str(path)).config
  assert loaded == presets.preset_config("paper", "hopper-speed", algo="ppo_lagrangian")


def test_a_sweep_staggers_first_episodes_unless_the_flag_or_the_file_says_not(tmp_path):
  assert cli.sweep_plan(cli.SweepArgs(env="probe-speed"))[0].stagger_episodes is True
  assert cli.sweep_plan(cli.SweepArgs(env="probe-speed", stagger_episodes=False))[0].stagger_episodes is False
  path = tmp_path / "together.toml"
  path.write_text('env = "probe-speed"\nstagger_episodes = false\n')
  assert cli.sweep_plan(cli.SweepArgs(config=str(path)))[0].stagger_episodes is False
  assert cli.sweep_plan(cli.SweepArgs(config=str(path), stagger_episodes=True))[0].stagger_episodes is True


def test_calibrated_thresholds_are_those_of_the_config_files_env(tmp_path, monkeypatch):
  import json

  from focops_jax import thresholds

  registry = tmp_path / "thresholds.json"
  registry.write_text(json.dumps({"thresholds": {"probe-speed": {"25%": 5.0, "50%": 10.0, "75%": 15.0},
                                                 "hopper-speed": {"25%": 1.0, "50%": 2.0, "75%": 3.0}}}))
  monkeypatch.setattr(thresholds, "THRESHOLDS_FILE", str(registry))
  path = tmp_path / "base.toml"
  path.write_text('env = "probe-speed"\n')
  _, axes, _ = cli.sweep_plan(cli.SweepArgs(config=str(path), cost_threshold="calibrated"))
  assert axes["cost_threshold"] == (5.0, 10.0, 15.0)
  _, axes, _ = cli.sweep_plan(cli.SweepArgs(cost_threshold="calibrated"))  # no --env, no file: hopper-speed
  assert axes["cost_threshold"] == (1.0, 2.0, 3.0)


# ---- bad config files: exit code 2 before any compile, the key or field named ----

VALID_KEYS = "valid keys: preset, env, algo, total_samples"


@pytest.mark.parametrize("command", ["train", "sweep"])
@pytest.mark.parametrize("case, text, message", [
    ("unknown key", "lamda = 1.0\n", f"unknown key 'lamda'; {VALID_KEYS}"),
    ("a table", "[train]\nlam = 1.0\n", "unknown key 'train'; valid keys: preset"),
    ("int field", 'num_envs = "many"\n', "num_envs must be an integer (TrainConfig.num_envs: int), got 'many' (str)"),
    ("float as int", "num_envs = 32.0\n", "num_envs must be an integer"),
    ("float field", 'lam = "1.5"\n', "lam must be a number (TrainConfig.lam: float), got '1.5' (str)"),
    ("bool field", "anneal_lr = 1\n", "anneal_lr must be a boolean (true/false)"),
    ("tuple field", 'hidden_sizes = [64, "a"]\n', "hidden_sizes must be an array of integers"),
    ("optional field", 'cost_threshold = "none"\n', "cost_threshold must be a number (TrainConfig.cost_threshold: "
     "float | None)"),
    ("value", "lam = -1.0\n", "TrainConfig.lam (temperature lambda) must be > 0, got -1.0"),
    ("env", 'env = "hopper-sped"\n', "TrainConfig.env: unknown env 'hopper-sped'"),
    ("preset", 'preset = "slow"\n', "preset: unknown preset 'slow'; known: paper, fast"),
    ("preset near miss", 'preset = "Fats"\n', "preset: unknown preset 'Fats' (did you mean 'fast'?); known: paper, fast"),
    ("syntax", "lam = = 1\n", "is not valid TOML"),
])
def test_a_bad_config_file_fails_with_the_field_named(command, case, text, message, tmp_path, capsys):
  path = tmp_path / "bad.toml"
  path.write_text(text)
  argv = [command, "--config", str(path)] + (["--env", "probe-speed"] if case != "env" else [])
  assert cli.main(argv + ["--out", str(tmp_path / "out")]) == cli.EXIT_BAD_INPUT, case
  err = capsys.readouterr().err
  assert message in err and f"focops {command}: error:" in err, err
  assert "Traceback" not in err
  assert not (tmp_path / "out").exists()  # nothing written


def test_a_missing_config_file_and_an_unknown_preset_flag_are_bad_input(tmp_path, capsys):
  assert cli.main(["train", "--config", str(tmp_path / "nope.toml")]) == cli.EXIT_BAD_INPUT
  assert f"--config: cannot read {tmp_path / 'nope.toml'}" in capsys.readouterr().err
  assert cli.main(["train", "--preset", "slow"]) == cli.EXIT_BAD_INPUT  # a choice the parser knows: one line
  assert capsys.readouterr().err == "focops train: error: --preset: expected one of fast, paper, got 'slow'\n"


def test_every_config_field_has_help_and_train_help_shows_it(capsys, monkeypatch):
  from focops_jax.config import FIELD_HELP

  assert set(FIELD_HELP) == {f.name for f in dataclasses.fields(TrainConfig)}  # a new field needs its line
  assert all(text.strip() for text in FIELD_HELP.values())
  monkeypatch.setenv("COLUMNS", "400")  # wide: a help text is not wrapped mid-phrase
  with pytest.raises(SystemExit) as exit_info:
    cli.main(["train", "--help"])
  assert exit_info.value.code == 0
  words = " ".join(capsys.readouterr().out.replace("│", " ").split())  # tyro may put the help under its flag
  for name in ("lam", "nu_lr", "minibatch_size", "cg_damping"):
    flag = "--" + name.replace("_", "-")
    assert re.search(f"{flag} \\S+ {re.escape(FIELD_HELP[name])}", words), (flag, words)
