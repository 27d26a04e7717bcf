"""The benchmark scripts run end to end (smoke size, on a probe env) and write the results schema."""

import json
import os

import pytest

from benchmarks import results_io, results_table, steps_per_sec

REQUIRED = ("kind", "env", "num_envs", "num_runs", "unroll_length", "batch_size", "steps_per_sec", "compile_s")


def test_smoke_suite_writes_rows_with_the_documented_fields(tmp_path):
  out = tmp_path / "bench.json"
  assert steps_per_sec.main(["--suite", "smoke", "--out", str(out)]) == 0
  doc = json.loads(out.read_text())
  assert doc["device"] and doc["commit"] and "jax" in doc["versions"]
  kinds = {(r["kind"], r["num_runs"]) for r in doc["rows"]}
  assert kinds == {("env_only", 1), ("focops", 1), ("focops", 2)}
  for row in doc["rows"]:
    assert all(key in row for key in REQUIRED)
    assert row["steps_per_sec"] > 0 and row["compile_s"] >= 0
  focops = [r for r in doc["rows"] if r["kind"] == "focops" and r["num_runs"] == 1][0]
  assert focops["batch_size"] == focops["num_envs"] * focops["unroll_length"]
  assert focops["epochs_mean"] == 2.0  # early stop off: every epoch runs


def test_widths_runs_and_skip_pick_the_rows_under_a_lock(tmp_path):
  out = tmp_path / "bench.json"
  argv = ["--suite", "smoke", "--widths", "4", "--runs", "--skip", "focops", "--lock", str(tmp_path / "lock"),
          "--env-steps", "7", "--out", str(out)]
  assert steps_per_sec.main(argv) == 0
  rows = json.loads(out.read_text())["rows"]
  assert [(r["kind"], r["num_envs"], r["unroll_length"]) for r in rows] == [("env_only", 4, 7)]
  # a tagged rerun (e.g. under other XLA flags) is a row of its own beside the untagged one
  assert steps_per_sec.main(argv + ["--tag", "cmdbuf"]) == 0
  rows = json.loads(out.read_text())["rows"]
  assert sorted(str(r.get("tag")) for r in rows) == ["None", "cmdbuf"]


def test_layouts_give_run_rows_of_each_shape_with_the_minibatch_size_kept(tmp_path):
  out = tmp_path / "bench.json"
  # one layout (a compile each): the smoke suite's paper setting is 4 envs x 16 steps in 2 minibatches of 32
  argv = ["--suite", "smoke", "--skip", "env_only", "focops", "--runs", "1", "--layouts", "8x4", "--out", str(out)]
  assert steps_per_sec.main(argv) == 0
  rows = json.loads(out.read_text())["rows"]
  assert [(r["num_envs"], r["unroll_length"], r["num_minibatches"], r["batch_size"]) for r in rows] == [(8, 4, 1, 32)]
  assert all(r["epochs_mean"] == 2.0 and r["num_runs"] == 1 for r in rows)


@pytest.mark.parametrize("layout", ["3x5", "4by16", "0x64"])
def test_a_bad_layout_is_refused_before_any_compile(layout, capsys):
  with pytest.raises(SystemExit) as exit_info:
    steps_per_sec.main(["--suite", "smoke", "--layouts", layout])
  assert exit_info.value.code == 2
  assert "layout" in capsys.readouterr().err


def test_merge_rows_replaces_rows_with_the_same_key(tmp_path):
  path = str(tmp_path / "r.json")
  row = dict(kind="env_only", env="x", num_envs=1, num_runs=1, unroll_length=5, steps_per_sec=1.0)
  results_io.merge_rows(path, [row])
  results_io.merge_rows(path, [dict(row, steps_per_sec=2.0), dict(row, num_envs=2)])
  rows = json.load(open(path))["rows"]
  assert sorted((r["num_envs"], r["steps_per_sec"]) for r in rows) == [(1, 2.0), (2, 1.0)]


def test_rows_with_task_overrides_or_tags_are_kept_apart(tmp_path):
  path = str(tmp_path / "r.json")
  row = dict(kind="env_only", env="x", num_envs=1, num_runs=1, unroll_length=5, steps_per_sec=1.0)
  results_io.merge_rows(path, [row, dict(row, env_overrides={"solver_iterations": 1}), dict(row, tag="cmdbuf")])
  results_io.merge_rows(path, [dict(row, env_overrides={"solver_iterations": 1}, steps_per_sec=3.0)])
  rows = json.load(open(path))["rows"]
  assert sorted(r["steps_per_sec"] for r in rows) == [1.0, 1.0, 3.0]
  assert all(r["commit"] for r in rows)  # each row names the commit that measured it


def test_a_measured_row_names_the_model_its_physics_profile_meant_and_an_imported_one_keeps_its_own(tmp_path):
  from focops_jax.outputs import physics_profile

  path = str(tmp_path / "r.json")
  row = dict(kind="env_only", env="hopper-speed", num_envs=1, num_runs=1, unroll_length=5, steps_per_sec=1.0)
  results_io.merge_rows(path, [dict(row, physics="fast"), dict(row, physics="gym"),
                               dict(row, env="brax-hopper", kind="brax_env_only", physics="brax"), dict(row, env="x")])
  by_env = {(r["env"], r.get("physics")): r for r in json.load(open(path))["rows"]}
  fast = by_env[("hopper-speed", "fast")]["physics_model"]
  assert fast == physics_profile({"env": "hopper-speed", "physics": "fast"}) and fast["integrator"] == "euler"
  assert by_env[("hopper-speed", "gym")]["physics_model"]["name"] == "gym"
  assert "physics_model" not in by_env[("brax-hopper", "brax")] and "physics_model" not in by_env[("x", None)]
  # another machine's file is merged as it was measured: no model is made up for its old rows
  src = tmp_path / "old.json"
  src.write_text(json.dumps(dict(device="NVIDIA H100 80GB HBM3", commit="abc1234", rows=[dict(row, physics="fast")])))
  imported = json.load(open(results_io.import_results(str(src), str(tmp_path / "results"))))["rows"]
  assert "physics_model" not in imported[0]


def test_import_results_files_rows_under_the_source_device(tmp_path):
  src = tmp_path / "from-gpu.json"
  row = dict(kind="env_only", env="x", num_envs=1, num_runs=1, unroll_length=5, steps_per_sec=1.0)
  src.write_text(json.dumps(dict(device="NVIDIA H100 80GB HBM3", commit="abc1234", versions={"jax": "0.11.2"},
                                 rows=[row])))
  path = results_io.import_results(str(src), str(tmp_path / "results"))
  assert path.endswith("nvidia-h100.json")
  doc = json.load(open(path))
  assert doc["device"] == "NVIDIA H100 80GB HBM3" and doc["versions"] == {"jax": "0.11.2"}
  assert doc["rows"][0]["commit"] == "abc1234"
  with pytest.raises(ValueError, match="holds rows of"):
    results_io.merge_rows(path, [row], device="NVIDIA H200")
  with pytest.raises(ValueError, match="not a results file"):
    (tmp_path / "empty.json").write_text("{}")
    results_io.import_results(str(tmp_path / "empty.json"))


@pytest.mark.parametrize("script", ["envs", "steps_per_sec", "profile_iteration"])
def test_a_results_file_of_another_device_is_refused_before_anything_is_measured(tmp_path, monkeypatch, script):
  """--out naming another card's file (an H100's on an H200) used to fail at the first row's write, after
  minutes of compiles; each script now refuses it first."""
  import importlib

  module = importlib.import_module(f"benchmarks.{script}")
  measured = []
  for name in ("prepare", "measure_focops", "profile"):  # each script's measuring entry point
    if hasattr(module, name):
      monkeypatch.setattr(module, name, lambda *a, **k: measured.append(a))
  if script == "steps_per_sec":
    monkeypatch.setattr(module.env_bench, "measure", lambda *a, **k: measured.append(a))
  out = tmp_path / "other.json"
  out.write_text(json.dumps(dict(device="NVIDIA Some Other Card", rows=[])))
  argv = {"envs": ["--envs", "probe-constant", "--widths", "1", "--steps", "2"],
          "steps_per_sec": ["--suite", "smoke"],
          "profile_iteration": ["--env", "probe-constant", "--runs", "1"]}[script]
  with pytest.raises(ValueError, match="holds rows of 'NVIDIA Some Other Card'"):
    module.main(argv + ["--out", str(out)])
  assert measured == []


def test_two_cpu_models_with_the_same_core_count_get_files_of_their_own(tmp_path):
  """The first CPU keeps cpu-<n>core.json; another model of as many cores (another machine's file imported,
  or a benchmark run there) gets its model in the name instead of a refusal; the count is the name's own."""
  row = dict(kind="env_only", env="x", num_envs=1, num_runs=1, unroll_length=5, steps_per_sec=1.0)
  paths = []
  for device in ("CPU Intel(R) Xeon(R) Processor (2 cores)", "CPU AMD EPYC (2 cores)", "CPU AMD EPYC (2 cores)",
                 "CPU AMD EPYC (64 cores)"):
    src = tmp_path / "src.json"
    src.write_text(json.dumps(dict(device=device, commit="abc1234", rows=[row])))
    paths.append(os.path.basename(results_io.import_results(str(src), str(tmp_path / "results"))))
  assert paths == ["cpu-2core.json", "cpu-amd-epyc-2core.json", "cpu-amd-epyc-2core.json", "cpu-64core.json"]
  assert json.load(open(tmp_path / "results" / "cpu-amd-epyc-2core.json"))["device"] == "CPU AMD EPYC (2 cores)"


def test_device_slug_names_cards_simply():
  assert results_io.device_slug("NVIDIA H100 80GB HBM3") == "nvidia-h100"
  assert results_io.device_slug("NVIDIA H200") == "nvidia-h200"


def test_solver_caps_rejects_bad_caps_and_unknown_envs_before_compiling(tmp_path):
  from benchmarks import solver_caps

  with pytest.raises(SystemExit):
    solver_caps.main(["--caps", "0/4", "--out", str(tmp_path / "c.json")])
  with pytest.raises(ValueError, match="unknown task"):
    solver_caps.main(["--envs", "hopper-sped", "--out", str(tmp_path / "c.json")])


@pytest.mark.slow
def test_solver_caps_leave_a_contact_free_robot_unchanged(tmp_path):
  """Swimmer has no contacts, so no constraint rows: every cap gives the reference's step exactly."""
  from benchmarks import solver_caps

  out = tmp_path / "c.json"
  assert solver_caps.main(["--envs", "swimmer-speed", "--caps", "1/4", "--num-envs", "2", "--steps", "3",
                           "--out", str(out)]) == 0
  (row,) = json.loads(out.read_text())["rows"]
  assert row["states"] == 6 and row["max"] == 0.0


def test_barrier_waits_for_every_process_and_gives_up_at_its_timeout(tmp_path):
  from benchmarks import envs as env_bench

  assert env_bench.wait_at_barrier(f"{tmp_path / 'one'}:1", timeout_s=5.0)
  assert not env_bench.wait_at_barrier(f"{tmp_path / 'two'}:2", timeout_s=0.2)  # the other never came
  with pytest.raises(ValueError, match="DIR:N"):
    env_bench.wait_at_barrier(str(tmp_path), timeout_s=0.1)


def test_env_benchmark_compiles_first_under_a_barrier(tmp_path):
  from benchmarks import envs as env_bench

  out = tmp_path / "envs.json"
  argv = ["--envs", "probe-speed", "--widths", "2", "4", "--steps", "5", "--barrier", f"{tmp_path / 'b'}:1",
          "--tag", "ab", "--out", str(out)]
  assert env_bench.main(argv) == 0
  rows = json.loads(out.read_text())["rows"]
  assert sorted(r["num_envs"] for r in rows) == [2, 4]
  assert all(r["quiet"] and r["tag"] == "ab" and r["steps_per_sec"] > 0 for r in rows)


def test_a_full_forward_reset_ab_keeps_its_tag_beside_the_callers(tmp_path):
  from benchmarks import envs as env_bench

  out = tmp_path / "envs.json"
  argv = ["--envs", "probe-speed", "--widths", "2", "--steps", "5", "--tag", "cmdbuf", "--out", str(out)]
  assert env_bench.main(argv) == 0 and env_bench.main(argv + ["--full-forward-reset"]) == 0
  assert env_bench.main(argv + ["--newton-loop", "scan"]) == 0
  tags = sorted(r["tag"] for r in json.loads(out.read_text())["rows"])
  # separate rows, not one overwriting another
  assert tags == ["cmdbuf", "full_forward_reset+cmdbuf", "newton_scan+cmdbuf"]


def test_the_commit_is_read_once_per_process(monkeypatch):
  first = results_io.git_commit()
  assert first
  monkeypatch.setenv("FOCOPS_GIT_COMMIT", "moved-on")  # e.g. the checkout changed during a long sweep
  assert results_io.git_commit() == first


def test_benchmarks_switch_the_persistent_compilation_cache_off(tmp_path):
  import jax

  assert steps_per_sec.main(["--suite", "smoke", "--widths", "4", "--runs", "--skip", "focops",
                             "--out", str(tmp_path / "bench.json")]) == 0
  assert jax.config.jax_enable_compilation_cache is False  # compile_s never comes from a cache hit


class _ActionRecorder:
  """A stand-in env whose state counts the steps at which the action differed from the step before."""

  action_size = 3

  def reset(self, key):
    from brax.envs.base import State
    import jax.numpy as jnp

    zero = jnp.zeros(())
    return State(pipeline_state=None, obs=jnp.zeros(self.action_size), reward=zero, done=zero,
                 metrics={"changes": zero}, info={})

  def step(self, state, action):
    import jax.numpy as jnp

    changed = jnp.any(action != state.obs).astype(jnp.float32)
    return state.replace(obs=action, metrics={"changes": state.metrics["changes"] + changed})


@pytest.mark.parametrize("actions, changes", [("fresh", 6.0), ("fixed", 1.0)])
def test_env_benchmark_draws_a_fresh_action_every_step_or_keeps_one(actions, changes):
  import jax

  from benchmarks import envs as env_bench

  state, rollout = env_bench.rollout_program(_ActionRecorder(), num_envs=4, num_steps=6, actions=actions)
  state, _, _ = jax.jit(rollout)(state, jax.random.key(3))
  assert state.metrics["changes"].tolist() == [changes] * 4  # fixed: only the first step (from zeros) differs
  with pytest.raises(ValueError, match="actions must be one of"):
    env_bench.rollout_program(_ActionRecorder(), num_envs=4, num_steps=6, actions="random")


def test_env_benchmark_rows_carry_physics_and_actions_and_anchor_rows_their_kind(tmp_path, monkeypatch):
  from benchmarks import envs as env_bench

  monkeypatch.setitem(env_bench.ANCHORS, "brax-fast", "fast")  # brax's trivial test env stands in for its robots
  out = tmp_path / "envs.json"
  argv = ["--envs", "probe-speed", "--widths", "2", "--steps", "5", "--anchors", "brax-fast", "--out", str(out)]
  assert env_bench.main(argv) == 0 and env_bench.main(argv[:-2] + ["--actions", "fixed", "--out", str(out)]) == 0
  rows = json.loads(out.read_text())["rows"]
  assert sorted((r["kind"], r["env"], r["physics"], r["actions"]) for r in rows) == [
      ("brax_env_only", "brax-fast", "brax", "fixed"), ("brax_env_only", "brax-fast", "brax", "fresh"),
      ("env_only", "probe-speed", "gym", "fixed"), ("env_only", "probe-speed", "gym", "fresh")]
  assert all(r["steps_per_sec"] > 0 for r in rows)
  with pytest.raises(SystemExit):  # an unknown profile is refused before anything compiles
    env_bench.main(["--envs", "probe-speed", "--physics", "exact", "--out", str(out)])


def test_results_table_benchmark_times_both_writers_and_they_write_the_same_rows(tmp_path):
  import gzip

  row = results_table.measure(num_runs=3, num_iterations=10, chunk=4, folder=str(tmp_path))
  assert row["chunks"] == 3 and row["rewrite_total_s"] > 0 and row["append_total_s"] > 0
  assert row["append_worst_chunk_s"] <= row["append_total_s"]
  texts = [gzip.decompress((tmp_path / f"{name}.csv.gz").read_bytes()).decode().splitlines()
           for name in ("rewrite", "append")]
  assert len(texts[0]) == 1 + 3 * 10 and texts[0] == texts[1]  # one block: the same rows in the same order


def test_the_coverage_matrix_counts_todays_models_and_is_current():
  from benchmarks import coverage
  from focops_jax.outputs import physics_profile

  row = dict(kind="env_only", num_envs=1024, num_runs=1, actions="fresh", steps_per_sec=5.0)
  cells = coverage.matrix([
      dict(row, env="walker2d-speed", physics="candidate2"),           # walker2d's fast today, by its name
      dict(row, env="halfcheetah-speed", physics="fast"),              # its rejected candidate: fast is gym now
      dict(row, env="hopper-speed", physics="gym", actions="fixed"),   # an older fixed-action row: left out
      dict(row, env="hopper-speed", physics="fast", num_envs=4096,
           physics_model=physics_profile({"env": "hopper-speed", "physics": "fast"})),
      dict(row, env="ant-speed", physics="fast",                       # a recorded model fast no longer is
           physics_model=physics_profile({"env": "ant-speed", "physics": "candidate"})),
      dict(row, kind="brax_env_only", env="brax-ant", physics="brax", num_envs=1)])
  assert cells == {("walker2d-speed", "fast"): {1024: 5.0}, ("hopper-speed", "fast"): {4096: 5.0},
                   ("brax-ant", "brax"): {1: 5.0}}
  assert ("halfcheetah-speed", "fast") not in coverage.needed() and ("humanoid-speed", "gym") in coverage.needed()
  with open(coverage.OUT) as f:
    assert f.read() == coverage.markdown(coverage.device_files()), \
        "benchmarks/coverage.md is stale: rerun python -m benchmarks.coverage"


def test_owed_cells_are_the_coverage_matrix_gaps_the_target_widths_first():
  from benchmarks import coverage, envs as env_bench

  row = dict(kind="env_only", env="hopper-speed", physics="gym", num_envs=1024, num_runs=1, actions="fresh",
             steps_per_sec=5.0)
  missing = coverage.owed([row, dict(row, actions="fixed", num_envs=4096)])  # a fixed-action row fills nothing
  assert ("hopper-speed", "gym", 1024) not in missing and ("hopper-speed", "gym", 4096) in missing
  assert len(missing) == len(coverage.needed()) * len(coverage.WIDTHS) - 1
  known = [dict(row, compile_s=9.0), dict(row, env="brax-ant", kind="brax_env_only", physics="brax", compile_s=2.0)]
  settings = env_bench.owed_settings([row], known)
  assert [w for _, w, _ in settings] == sorted((w for _, w, _ in settings), key=env_bench.OWED_WIDTHS.index)
  assert settings[0] == ("brax-ant", 1024, "brax") and settings[-1][1] == 1  # the quickest compile first
  assert settings.index(("hopper-speed", 4096, "gym")) < settings.index(("ant-speed", 4096, "gym"))  # unmeasured last
  assert ("hopper-speed", 1024, "gym") not in settings and ("hopper-speed", 1, "gym") in settings


def test_owed_measures_the_missing_cells_and_stops_before_a_row_past_the_time_limit(tmp_path, monkeypatch, capsys):
  from benchmarks import envs as env_bench
  from focops_jax import interrupt

  cells = [("probe-speed", 2, "gym"), ("probe-speed", 4, "gym"), ("probe-speed", 8, "gym")]
  monkeypatch.setattr(env_bench, "owed_settings", lambda rows: [c for c in cells if c[1] not in
                                                                 {r["num_envs"] for r in rows}])
  out = tmp_path / "envs.json"
  clock = iter([0.0, 10.0, 10.0, 20.0])  # the first row takes 10 s: a second would end at 20 s, past 15
  monkeypatch.setattr(interrupt, "process_seconds", lambda: next(clock))
  monkeypatch.setenv(interrupt.DEADLINE_VAR, "15")
  assert env_bench.main(["--owed", "--steps", "5", "--out", str(out)]) == interrupt.EXIT_STOPPED
  assert [r["num_envs"] for r in json.loads(out.read_text())["rows"]] == [2]
  assert "not measured: probe-speed gym 4, probe-speed gym 8" in capsys.readouterr().err
  monkeypatch.delenv(interrupt.DEADLINE_VAR)
  monkeypatch.setattr(interrupt, "process_seconds", lambda: 0.0)
  assert env_bench.main(["--owed", "--steps", "5", "--out", str(out)]) == 0  # the next call takes the rest
  assert sorted(r["num_envs"] for r in json.loads(out.read_text())["rows"]) == [2, 4, 8]
  with pytest.raises(SystemExit):  # --owed picks its own cells: a grid of the caller's is refused
    env_bench.main(["--owed", "--envs", "probe-speed", "--out", str(out)])
