"""`focops paper STUDY` (the "focops.commands" entry point of pyproject.toml, focops_jax/plugins.py) reaches
experiments.paper's command line; `--config FILE` there is a TOML config file read as `focops sweep --config
FILE` reads it, `--set NAME=VALUE` a TrainConfig override, and the old `--config NAME=VALUE` still works."""

import tomllib
from importlib import metadata

import pytest

from experiments import paper, studies
from focops_jax import cli, plugins

ROOT = __file__.rsplit("/tests/", 1)[0]
SMALL = ["--envs", "probe-speed", "--seeds", "2"]


def _paper_entry_point() -> metadata.EntryPoint:
  with open(f"{ROOT}/pyproject.toml", "rb") as f:
    value = tomllib.load(f)["project"]["entry-points"][plugins.GROUP]["paper"]
  return metadata.EntryPoint(name="paper", value=value, group=plugins.GROUP)


@pytest.fixture
def registered(monkeypatch):
  """The entry points as `pip install -e .` of this checkout registers them (the venv's may be older)."""
  monkeypatch.setattr(plugins.metadata, "entry_points",
                      lambda group: [_paper_entry_point()] if group == plugins.GROUP else [])


@pytest.fixture
def ran(monkeypatch):
  """paper.main with its sweeps and builders replaced by a record of what they were given."""
  calls = {}
  monkeypatch.setattr(paper, "run_specs", lambda specs, root, scale, **kw: calls.update(specs=specs, scale=scale, **kw))
  monkeypatch.setattr(paper, "build_thresholds", lambda *a, **kw: None)
  return calls


def test_pyproject_registers_paper_as_a_focops_command():
  assert _paper_entry_point().load() is paper.main


def test_focops_paper_help_is_experiments_paper_parser(registered, capsys):
  with pytest.raises(SystemExit) as exit_info:
    cli.main(["paper", "--help"])
  assert exit_info.value.code == 0
  out = capsys.readouterr().out
  assert out.startswith("usage: focops paper") and "thresholds,figure1,figure3,table4" in out and "--set" in out


def test_focops_paper_runs_the_study_and_records_itself(registered, ran, tmp_path):
  assert cli.main(["paper", "thresholds", "--out", str(tmp_path)] + SMALL) == 0
  assert ran["study"] == "thresholds" and ran["program"] == "focops paper"
  assert [s.env for s in ran["specs"]] == ["probe-speed"] and ran["scale"].seeds == 2


def test_an_unknown_command_lists_the_registered_ones(registered, capsys):
  assert cli.main(["nope"]) == 2
  assert "paper" in capsys.readouterr().err


def test_config_file_means_what_focops_sweep_config_means(ran, tmp_path):
  path = tmp_path / "small.toml"
  path.write_text('preset = "fast"\nnum_envs = 4\nunroll_length = 16\nminibatch_size = 16\ntotal_samples = 896\n'
                  'env = "hopper-speed"\nlam = 2.0\n')
  assert paper.main(["thresholds", "--out", str(tmp_path), "--config", str(path), "--set", "lam=0.5"] + SMALL) == 0
  scale = ran["scale"]
  assert scale.config_file == str(path) and scale.samples == 896  # the file's total_samples without --samples
  config = studies.study_config(ran["specs"][0], scale)
  sweep_config = cli.sweep_plan(cli.SweepArgs(env="probe-speed", algo="ppo", config=str(path), seeds="2"))[0]
  assert config == sweep_config.replace(lam=0.5)  # the study's env and algo, --set over the file
  assert (config.num_envs, config.num_epochs, config.env, config.algo) == (4, 4, "probe-speed", "ppo")


def test_old_config_overrides_still_work_with_a_deprecation_message(ran, tmp_path, capsys):
  assert paper.main(["thresholds", "--out", str(tmp_path), "--set", "num_envs=4", "unroll_length=16"] + SMALL) == 0
  new = ran["scale"]
  assert paper.main(["thresholds", "--out", str(tmp_path), "--config", "num_envs=4", "unroll_length=16"] + SMALL) == 0
  assert ran["scale"] == new and new.config_overrides == (("num_envs", 4), ("unroll_length", 16))
  assert "--config NAME=VALUE is deprecated, use --set NAME=VALUE" in capsys.readouterr().err


def test_a_bad_config_file_or_override_stops_before_any_sweep(ran, tmp_path, capsys):
  bad_key, bad_value = tmp_path / "key.toml", tmp_path / "value.toml"
  bad_key.write_text("num_env = 4\n")
  bad_value.write_text("num_envs = -4\n")
  with pytest.raises(SystemExit):
    paper.main(["thresholds", "--config", str(bad_key)] + SMALL)
  assert "unknown key 'num_env'" in capsys.readouterr().err
  with pytest.raises(SystemExit):
    paper.main(["thresholds", "--config", str(tmp_path / "missing.toml")] + SMALL)
  with pytest.raises(SystemExit):
    paper.main(["thresholds", "--set", "num_env=4"] + SMALL)
  assert "not TrainConfig fields: num_env" in capsys.readouterr().err
  assert paper.main(["thresholds", "--out", str(tmp_path), "--config", str(bad_value)] + SMALL) == 2
  assert "num_envs" in capsys.readouterr().err and not ran


def test_algos_runs_only_those_algorithms_sweeps_and_refuses_one_the_study_lacks(ran, tmp_path, capsys,
                                                                                monkeypatch):
  monkeypatch.setattr(paper, "build_figure1", lambda *a, **kw: None)
  assert paper.main(["figure1", "--out", str(tmp_path), "--algos", "focops", "ppo-lag"] + SMALL) == 0
  assert sorted(spec.algo for spec in ran["specs"]) == ["focops", "ppo_lagrangian"]
  ran.clear()
  assert paper.main(["table5", "--out", str(tmp_path), "--algos", "cpo"] + SMALL) == 2
  assert "--algos: cpo not in table5's sweeps (it has: focops, ppo)" in capsys.readouterr().err and not ran
