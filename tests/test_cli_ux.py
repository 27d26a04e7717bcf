"""The `focops` command line as a user at a terminal meets it (issue #49): the command list and --version, help
that shows the values a run would get, one-line errors, one name and format for a sample budget, warnings for
a flag the algorithm ignores and a rounded budget; no import notices and argument errors before JAX loads;
files with the user's umask holding the numbers the user set."""

import contextlib
import csv
import io
import os
import re
import subprocess
import sys

import pytest

import focops_jax
from focops_jax import cli, flags, plugins

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--env", "probe-speed", "--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16"]


def _python(code: str) -> subprocess.CompletedProcess:
  """`code` in a fresh interpreter (nothing imported beforehand), from the repository root."""
  return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO,
                        env={**os.environ, "PYTHONPATH": REPO})


# ---- item 4: help and errors ----

@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_focops_help_lists_every_command_with_a_line(flag, capsys):
  assert cli.main([flag]) == 0
  out = capsys.readouterr().out
  for name in [*cli.COMMANDS, *plugins.commands(cli.COMMANDS)]:  # built-in and registered (focops paper)
    assert re.search(rf"^  {name} +\S", out, re.MULTILINE), (name, out)
  assert "Train one policy with any of the five algorithms" in out


def test_version_and_an_unknown_command(capsys):
  assert cli.main(["--version"]) == 0
  assert capsys.readouterr().out == f"focops {focops_jax.__version__}\n"
  assert cli.main(["trian"]) == cli.EXIT_BAD_INPUT
  err = capsys.readouterr().err
  assert err.startswith("focops: error: unknown command 'trian' (did you mean 'train'?)") and "  sweep " in err
  assert cli.main([]) == cli.EXIT_BAD_INPUT and "commands:" in capsys.readouterr().err


def _help_default(out: str, flag: str) -> str:
  """The `(default: X)` of `flag` in tyro's boxed --help, wherever the box wrapped its line."""
  text = re.sub(r"[│╭╮╰╯─\s]+", " ", out)
  match = re.search(rf" {flag} \S+ (?:(?! --).)*?\(default: ([^)]*)\)", text)
  assert match, (flag, text)
  return match.group(1)


@pytest.mark.parametrize("argv, shown", [
    ([], {"--num-envs": "32", "--unroll-length": "64", "--lam": "1.5", "--nu-max": "2.0", "--algo": "focops"}),
    (["--preset", "fast"], {"--num-envs": "2048", "--minibatch-size": "8192", "--num-epochs": "4"}),
    (["--algo", "ppo-lag"], {"--nu-max": "1.0", "--algo": "ppo_lagrangian"}),
    (["--env", "ant-circle"], {"--num-envs": "500", "--lam": "1.0", "--gamma": "0.995"}),  # G.2.2
])
def test_train_help_shows_the_values_of_the_preset_env_and_algo_given(argv, shown, capsys):
  with pytest.raises(SystemExit) as exit_info:
    cli.main(["train", *argv, "--help"])
  assert exit_info.value.code == 0
  out = capsys.readouterr().out
  for flag, value in shown.items():
    assert _help_default(out, flag) == value, flag
  assert "(default: None)" not in re.sub(r"\s+", " ", out.split("overrides options")[1].split("--cost-gamma")[0])
  assert "32 envs x 64 steps" in re.sub(r"[│\s]+", " ", out)  # --num-envs: 2048 is the batch, not the envs


@pytest.mark.parametrize("argv, line", [
    (["train", "--lam", "abc"], "focops train: error: --lam: expected a number, got 'abc'"),
    (["train", "--total-samples", "lots"],
     "focops train: error: --total-samples: expected a positive whole number, like 1000000 or 1e6, got 'lots'"),
    (["train", "--preset", "gpu"], "focops train: error: --preset: expected one of fast, paper, got 'gpu'"),
    (["sweep", "--total-samples", "1.5"],
     "focops sweep: error: --total-samples: expected a positive whole number, like 1000000 or 1e6, got '1.5'"),
])
def test_a_value_the_parser_refuses_is_one_line_naming_the_flag(argv, line, capsys):
  assert cli.main(argv) == cli.EXIT_BAD_INPUT
  assert capsys.readouterr().err == line + "\n"


def test_train_and_sweep_read_a_sample_budget_alike_and_sweep_samples_is_a_deprecated_alias(capsys):
  for text in ("1e6", "1000000"):
    args = flags.parse(cli.TrainArgs, ["--total-samples", text], "focops train")
    assert args.overrides.total_samples == 1_000_000
    config, _, _ = cli.sweep_plan(flags.parse(cli.SweepArgs, [*TINY, "--total-samples", text], "focops sweep"))
    assert config.total_samples == 1_000_000
  assert "deprecated" not in capsys.readouterr().err
  config, _, _ = cli.sweep_plan(flags.parse(cli.SweepArgs, [*TINY, "--samples", "1e6"], "focops sweep"))
  assert config.total_samples == 1_000_000
  assert "focops sweep: warning: --samples is deprecated: use --total-samples" in capsys.readouterr().err
  with pytest.raises(ValueError, match="disagree"):
    cli.sweep_plan(cli.SweepArgs(env="probe-speed", samples="1e6", total_samples=2_000_000))


# ---- items 4 and 9 on one short train run: warnings, then its files ----

@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
  """`focops train --algo ppo --lam 2 --total-samples 1e2 ...` (lam is FOCOPS's; 100 = 3 iterations of 32)."""
  out = tmp_path_factory.mktemp("run") / "ppo"
  err = io.StringIO()
  with contextlib.redirect_stderr(err):
    code = cli.main(["train", *TINY, "--algo", "ppo", "--lam", "2", "--total-samples", "1e2", "--num-epochs", "1",
                     "--anneal-lr", "False", "--checkpoint-every", "0", "--no-plot", "--out", str(out)])
  assert code == 0, err.getvalue()
  return out, err.getvalue()


def test_a_flag_the_algorithm_ignores_and_a_rounded_budget_each_warn_in_one_line(ppo_run):
  _, err = ppo_run
  assert "focops train: warning: ppo does not use --lam: ignored\n" in err
  assert "focops train: warning: --total-samples 100 is rounded down to whole iterations: 3 x 32 = 96 samples\n" in err


def _umask() -> int:
  mask = os.umask(0o022)
  os.umask(mask)
  return mask


def test_run_files_get_the_users_umask_and_the_csv_the_values_set(ppo_run):
  out, _ = ppo_run
  for name in ("config.json", "config.toml", "provenance.json", "metrics.csv", "metrics.json", "summary.json",
               "params.npz"):
    assert os.stat(out / name).st_mode & 0o777 == 0o666 & ~_umask(), name  # not mkstemp's 0600
  with open(out / "metrics.csv") as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == 3 and {r["policy_lr"] for r in rows} == {"0.0003"}  # not 0.00030000001
  assert [r["samples"] for r in rows] == ["32", "64", "96"]


# ---- item 6: no import notices; argument errors before JAX ----

def test_no_warp_notice_or_brax_warning_when_a_task_is_built():
  done = _python("import envs_mjx; envs_mjx.make('hopper-speed'); print('built')")
  assert done.returncode == 0 and done.stdout == "built\n", done.stderr[-2000:]
  assert "Failed to import" not in done.stderr and "not actively being maintained" not in done.stderr, done.stderr


@pytest.mark.parametrize("argv", [["train", "--lam", "-1"], ["train", "--lam", "abc"],
                                  ["train", "--env", "probe-speed", "--total-samples", "0"],
                                  ["sweep", "--lam", "0,-1"], ["sweep", "--nu-max", "abc"],
                                  ["train", "--env", "hoper-speed"], ["sweep", "--env", "ant_sped"]])
def test_argument_errors_come_back_before_jax_is_imported(argv):
  done = _python(f"import sys\nfrom focops_jax import cli\ncode = cli.main({argv!r})\n"
                 "print(code, sorted(m for m in ('jax', 'mujoco', 'brax') if m in sys.modules))")
  assert done.stdout == "2 []\n", done.stdout + done.stderr[-2000:]
  assert done.stderr.count("\n") == 1 and "error" in done.stderr


def test_the_env_names_known_without_imports_are_the_registrys():
  import envs_mjx
  from focops_jax import env_names, envs, probe_envs

  assert env_names.MJX_TASKS == envs_mjx.names()
  assert env_names.PROBES == tuple(sorted(probe_envs.PROBES))
  assert set(env_names.known()) == set(envs.env_names())
