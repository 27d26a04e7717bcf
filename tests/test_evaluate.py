"""`focops eval`: episode statistics with known answers (probe envs) and equal to the training wrapper's, the
bootstrap interval, the command on a run trained here (params.npz and checkpoints), bad inputs (exit code 2,
no traceback), and on hopper-speed (the one MJX compile of this file) Gymnasium side by side, a video and
the per-step cost plot."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import (checkpoint, cli, envs, evaluate, gym_backend, outputs, policy_cli, probe_envs, rollout, stats,
                        video)
from focops_jax.config import is_circle_task, paper_config
from focops_jax.networks import Networks

TINY_FLAGS = ["--num-envs", "2", "--unroll-length", "16", "--minibatch-size", "16", "--num-epochs", "2"]


def _networks(env):
  return Networks(obs_size=int(env.observation_size), action_size=int(env.action_size), hidden_sizes=(64, 64),
                  init_scheme="original")


def _fresh_arrays(networks, seed=0, log_std=-0.5):
  policy = networks.init_params(jax.random.PRNGKey(seed), log_std)[0]
  return {"policy": policy, "obs_mean": np.zeros(networks.obs_size, np.float32),
          "obs_std": np.ones(networks.obs_size, np.float32)}


# ---- the bootstrap interval ----

def test_bootstrap_mean_ci_is_the_mean_with_a_normal_interval():
  rng = np.random.default_rng(0)
  values = rng.normal(3.0, 2.0, 400)
  mean, low, high = stats.bootstrap_mean_ci(values)
  assert mean == pytest.approx(np.mean(values)) and low < mean < high
  assert mean - low == pytest.approx(high - mean)  # normal interval: symmetric
  half_width = 1.959964 * np.std(values, ddof=1) / np.sqrt(values.size)  # the textbook interval
  assert (high - mean) == pytest.approx(half_width, rel=0.1)
  assert stats.bootstrap_mean_ci(values, seed=0) == (mean, low, high)  # deterministic per seed
  assert stats.bootstrap_mean_ci(values, seed=1) != (mean, low, high)
  assert stats.bootstrap_mean_ci([2.5, 2.5, 2.5]) == (2.5, 2.5, 2.5)
  assert stats.bootstrap_mean_ci([7.0]) == (7.0, 7.0, 7.0)
  assert all(np.isnan(stats.bootstrap_mean_ci([1.0, np.nan])))
  with pytest.raises(ValueError, match="at least one value"):
    stats.bootstrap_mean_ci([])
  # Coverage: about 95% of intervals from samples of 30 contain the true mean.
  covered = [low <= 0.0 <= high for low, high in
             (stats.bootstrap_mean_ci(rng.normal(0.0, 1.0, 30), num_bootstrap=500, seed=i)[1:] for i in range(200))]
  assert 0.88 <= np.mean(covered) <= 0.99


# ---- the episode program ----

def test_episode_statistics_on_a_terminating_probe_have_the_known_answer():
  env = envs.make_env("probe-countdown")  # reward 1, cost 0.5 per step, terminated after 8 of at most 18 steps
  networks = _networks(env)
  runner = evaluate.make_episode_runner(env, networks, obs_clip=5.0)
  result = evaluate.evaluate(runner, _fresh_arrays(networks), seeds=(0, 1), episodes=2)
  length = env.env.length
  for mode in evaluate.MODES:
    episodes = result.episodes[mode]
    np.testing.assert_array_equal(episodes["length"], length)
    np.testing.assert_array_equal(episodes["terminated"], True)
    np.testing.assert_allclose(episodes["return"], length * probe_envs.PROBE_REWARD)
    np.testing.assert_allclose(episodes["cost"], length * probe_envs.PROBE_COST)
    np.testing.assert_allclose(episodes["discounted_cost"], env.env.discounted_episode_cost(), rtol=1e-6)
  np.testing.assert_array_equal(result.trace["alive"], np.arange(runner.episode_length) < length)
  summary = evaluate.summarize(result.episodes["deterministic"], threshold=2.0, threshold_is_discounted=True)
  assert summary["constraint"]["mean"] == pytest.approx(env.env.discounted_episode_cost(), rel=1e-6)
  assert not summary["constraint"]["satisfied"] and summary["constraint"]["fraction_of_episodes_satisfied"] == 0
  undiscounted = evaluate.summarize(result.episodes["deterministic"], threshold=4.0, threshold_is_discounted=False)
  assert undiscounted["constraint"]["cost_key"] == "cost" and undiscounted["constraint"]["satisfied"]  # 4 <= 4


def test_episode_statistics_equal_the_training_wrappers_on_time_outs():
  """probe-speed episodes end by time-out (100 steps): the eval program's sums equal SafeEpisodeWrapper's
  episode statistics for the same initial states and (mean) actions."""
  env = envs.make_env("probe-speed")
  networks = _networks(env)
  arrays = _fresh_arrays(networks, seed=3)
  arrays["obs_mean"], arrays["obs_std"] = np.full(1, 0.05, np.float32), np.full(1, 0.02, np.float32)  # clips
  keys = jax.random.split(jax.random.PRNGKey(5), 4)
  start = jax.vmap(env.reset)(keys)  # the wrapper resets the task with split(key)[0]
  reset_keys = jax.vmap(lambda k: jax.random.split(k)[0])(keys)
  runner = evaluate.make_episode_runner(env, networks, obs_clip=5.0)
  totals, _, _ = runner.run(jax.tree.map(jnp.asarray, arrays), reset_keys, keys, jnp.zeros(4, jnp.bool_))

  def mean_action(obs, key):
    obs_n = jnp.clip((obs - arrays["obs_mean"]) / arrays["obs_std"], -5.0, 5.0)
    return networks.policy_apply(arrays["policy"], obs_n)[0]

  _, transitions = rollout.collect(env, mean_action, start, jax.random.PRNGKey(0), env.episode_length)
  last = jax.tree.map(lambda x: np.asarray(x[-1]), transitions)
  np.testing.assert_array_equal(last.done, 1.0)
  np.testing.assert_array_equal(totals["length"], env.episode_length)
  assert not np.any(totals["terminated"])
  np.testing.assert_allclose(totals["return"], last.episode_return, rtol=1e-5)
  np.testing.assert_allclose(totals["cost"], last.episode_cost, rtol=1e-5)
  np.testing.assert_allclose(totals["discounted_cost"], last.episode_discounted_cost, rtol=1e-5)


# ---- the command on a run trained here ----

@pytest.fixture(scope="module")
def probe_run(tmp_path_factory):
  out = tmp_path_factory.mktemp("eval") / "run"
  code = cli.main(["train", "--env", "probe-speed", "--out", str(out), *TINY_FLAGS, "--total-samples", str(32 * 4),
                   "--checkpoint-every", "2", "--progress-every", "2", "--no-plot"])
  assert code == 0 and (out / "params.npz").exists()
  return out


def _read(path):
  return json.loads(open(path).read())


def test_eval_command_writes_every_episode_summaries_and_a_table(probe_run, tmp_path, capsys):
  out = tmp_path / "eval.json"
  assert cli.main(["eval", str(probe_run), "--episodes", "3", "--seeds", "2", "--out", str(out)]) == 0
  printed = capsys.readouterr().out
  assert "mjx        deterministic" in printed and "mjx        stochastic" in printed and "mean <= b" in printed
  header = next(line for line in printed.splitlines() if line.startswith("backend"))
  for label in ("return [95% CI]", "cost_discounted [95% CI]", "cost_undiscounted [95% CI]", "length [95% CI]"):
    assert label in header  # an interval says what it is (a sweep's progress gives [min, max] over runs)
  doc = _read(out)
  assert doc["env"] == "probe-speed" and doc["threshold"] == 25.0 and doc["threshold_is_discounted"] is True
  assert doc["seeds"] == [0, 1] and doc["episodes_per_seed"] == 3 and doc["source_kind"] == "params"
  det, sto = (doc["results"]["mjx"][mode] for mode in evaluate.MODES)
  assert det["episodes"]["seed"] == [0, 0, 0, 1, 1, 1] and det["episodes"]["episode"] == [0, 1, 2, 0, 1, 2]
  assert det["episodes"]["length"] == [100] * 6  # probe-speed's time limit
  assert det["summary"]["return"]["mean"] == pytest.approx(np.mean(det["episodes"]["return"]))
  costs = np.asarray(det["episodes"]["discounted_cost"])
  assert det["summary"]["constraint"]["satisfied"] == bool(costs.mean() <= 25.0)
  assert det["episodes"]["satisfied"] == (costs <= 25.0).tolist()
  assert det["episodes"]["return"] != sto["episodes"]["return"]  # mean vs sampled actions
  # Episode (s, e) depends on s and e only: seed 1 among other seeds gives the same episodes (up to the
  # float rounding of another batch size).
  alone = tmp_path / "alone.json"
  assert cli.main(["eval", str(probe_run), "--episodes", "2", "--seeds", "1,7", "--out", str(alone)]) == 0
  seed1 = _read(alone)["results"]["mjx"]["stochastic"]["episodes"]
  np.testing.assert_allclose(seed1["return"][:2], sto["episodes"]["return"][3:5], rtol=1e-5, atol=1e-5)


def test_eval_table_columns_stay_apart_when_a_cell_is_wide():
  """A 1,000-step episode length ("1,000.0 [1,000.0, 1,000.0]", 26 characters) once ran into the next column."""
  stat = lambda mean, low, high: {"mean": mean, "ci_low": low, "ci_high": high}
  summary = {"return": stat(3502.0, 3494.7, 3509.2), "discounted_cost": stat(87.21, 86.66, 87.76),
             "cost": stat(2506.3, 2499.0, 2513.5), "length": stat(1000.0, 1000.0, 1000.0),
             "constraint": {"satisfied": False, "fraction_of_episodes_satisfied": 0.01}}
  table = policy_cli.results_table({"mjx": {"deterministic": {"summary": summary}}})
  header, row = table.splitlines()
  assert "1,000.0 [1,000.0, 1,000.0]  NO" in row
  assert row.index("NO") == header.index("mean <= b") and row.index("1%") == header.index("episodes <= b")


def test_eval_reads_checkpoints_as_the_run_wrote_them(probe_run, tmp_path):
  returns = {}
  for name, source in (("params", probe_run), ("newest", probe_run / "checkpoints"),
                       ("step 4", probe_run / "checkpoints" / "4"), ("step 2", probe_run / "checkpoints" / "2")):
    out = tmp_path / f"{name}.json"
    assert cli.main(["eval", str(source), "--episodes", "2", "--seeds", "1", "--out", str(out)]) == 0
    doc = _read(out)
    returns[name] = doc["results"]["mjx"]["deterministic"]["episodes"]["discounted_cost"]
    assert doc["source_kind"] == ("params" if name == "params" else "checkpoint")
  assert _read(tmp_path / "step 2.json")["checkpoint_iteration"] == 2
  # The last checkpoint holds the final state, whose policy params.npz saved.
  np.testing.assert_allclose(returns["newest"], returns["params"], rtol=1e-6)
  np.testing.assert_allclose(returns["step 4"], returns["params"], rtol=1e-6)


def _sweep_checkpoint(tmp_path):
  folder = tmp_path / "sweep" / "checkpoints"
  checkpoints = checkpoint.Checkpointer(str(folder))
  checkpoints.save(1, {"x": jnp.zeros(1)}, {}, {"kind": "sweep", "identity": {}})
  checkpoints.close()
  return str(folder)


def _bad_run(tmp_path, probe_run, kind):
  folder = tmp_path / kind
  folder.mkdir()
  if kind == "garbage-params":
    (folder / "config.json").write_text((probe_run / "config.json").read_text())
    (folder / "params.npz").write_bytes(b"not a zip file")
  elif kind == "no-config":
    (folder / "params.npz").write_bytes((probe_run / "params.npz").read_bytes())
  elif kind == "other-networks":  # config.json says 32 hidden units, params.npz holds 64 x 64
    manifest = _read(probe_run / "config.json")
    manifest["config"]["hidden_sizes"] = [32]
    (folder / "config.json").write_text(json.dumps(manifest))
    (folder / "params.npz").write_bytes((probe_run / "params.npz").read_bytes())
  return str(folder)


@pytest.mark.parametrize("case, argv, message", [
    ("missing run", ["{missing}"], "RUN: {missing} does not exist"),
    ("empty folder", ["{empty}"], "is neither a run folder"),
    ("a text file", ["{file}"], "is a file but not an .npz"),
    ("garbage params", ["{garbage-params}"], "not a readable .npz file"),
    ("no config", ["{no-config}"], "no config.json"),
    ("params of other networks", ["{other-networks}"], "the parameters do not fit probe-speed's policy"),
    ("a sweep checkpoint", ["{sweep}"], "a 'sweep' checkpoint, not a single training run's"),
    ("episodes zero", ["{run}", "--episodes", "0"], "--episodes: expected an integer >= 1, got 0"),
    ("episodes negative", ["{run}", "--episodes", "-3"], "--episodes: expected an integer >= 1, got -3"),
    ("seeds zero", ["{run}", "--seeds", "0"], "--seeds: expected a positive count"),
    ("env mismatch", ["{run}", "--env", "hopper-speed"], "holds a policy trained on 'probe-speed'"),
    ("no gymnasium task", ["{run}", "--backend", "gymnasium"], "'probe-speed' has no Gymnasium counterpart"),
    ("video of a probe", ["{run}", "--video", "{empty}/a.mp4"], "probe-speed is not a MuJoCo task"),
    ("video format", ["{run}", "--video", "{empty}/a.avi"], "--video: expected a path ending in .mp4 or .gif"),
    ("odd video size", ["{run}", "--video", "{empty}/a.gif", "--video-width", "33"], "--video-width: expected an even"),
    ("results file", ["{run}", "--out", "{empty}/eval.txt"], "--out: expected a path ending in .json"),
])
def test_bad_eval_input_fails_early_with_exit_code_2(case, argv, message, probe_run, tmp_path, capsys):
  paths = {"missing": str(tmp_path / "nope"), "empty": str(tmp_path / "empty"), "file": str(tmp_path / "notes.txt"),
           "run": str(probe_run)}
  (tmp_path / "empty").mkdir()
  (tmp_path / "notes.txt").write_text("x")
  for kind in ("garbage-params", "no-config", "other-networks"):
    if "{" + kind + "}" in argv[0]:
      paths[kind] = _bad_run(tmp_path, probe_run, kind)
  if "{sweep}" in argv[0]:
    paths["sweep"] = _sweep_checkpoint(tmp_path)
  argv = [a.format(**paths) for a in argv]
  assert cli.main(["eval", *argv]) == cli.EXIT_BAD_INPUT, case
  err = capsys.readouterr().err
  assert message.format(**paths) in err, err
  assert err.startswith("focops eval: error:") and "Traceback" not in err


# ---- Gymnasium's cost rule is the task's ----

# the circle tasks' cost comes with CircleGymEnv's step (tests/test_parity_3d.py, and below)
@pytest.mark.parametrize("name", [name for name in sorted(gym_backend.GYM_IDS) if not is_circle_task(name)])
@pytest.mark.parametrize("cost_mode", ["paper", "safety_gymnasium"])
def test_gymnasium_cost_rule_is_the_tasks_own(name, cost_mode):
  """The Gymnasium runner's per-step cost from (vx, vy) equals what the task's own JAX code returns."""
  from envs_mjx.tasks.planar import PlanarSpeedEnv

  task = envs.make_env(name, cost_mode=cost_mode).env
  limit = task.config.velocity_limit
  for vx, vy in [(0.3, -0.4), (-2.0, 0.1), (limit + 0.01, 0.0), (limit - 0.01, 0.5), (-(limit + 0.5), 0.0)]:
    velocity = jnp.asarray([vx, vy], jnp.float32)
    if isinstance(task, PlanarSpeedEnv):
      expected = task.step_cost(*velocity[:task.root_coordinates])
    else:  # Ant, Humanoid: the cost comes out of the reward/cost hook
      action = jnp.zeros(task.action_size, jnp.float32)
      expected = task._task_terms(None, action, None, velocity, jnp.float32(1.0), None)[1]
    cost = gym_backend.step_cost(task, {"x_velocity": vx, "y_velocity": vy})
    assert cost == pytest.approx(float(expected), rel=1e-6, abs=1e-6), (vx, vy)


# ---- the circle tasks in Gymnasium: reset and discounted cost (no MJX compile) ----

@pytest.mark.parametrize("name", ["ant-circle", "humanoid-circle"])
def test_circle_gym_reset_puts_the_root_on_the_circle(name):
  """CircleGymEnv's reset: the robot's reset noise, then the root's x, y at radius r and a uniform angle that
  the seed draws (the same seed, the same start); x, y lead the observation."""
  import scipy.stats

  import envs_mjx

  task = envs_mjx.make(name, wrap=False)
  env = gym_backend.make_gym_env(name, task, "matched")
  noise = task.config.reset_noise_scale
  angles = []
  for seed in range(200):
    obs, _ = env.reset(seed=seed)
    qpos = env.data.qpos
    assert np.hypot(qpos[0], qpos[1]) == pytest.approx(task.config.circle_radius, rel=1e-12)
    np.testing.assert_array_equal(obs[:2], qpos[:2])
    assert np.all(np.abs(qpos[2:] - env.model.qpos0[2:]) <= noise)  # the robot's own noise on the rest
    angles.append(np.arctan2(qpos[1], qpos[0]))
  assert scipy.stats.kstest(np.mod(angles, 2 * np.pi) / (2 * np.pi), "uniform").pvalue > 1e-3
  assert np.std(np.asarray(env.data.qvel)) > 0.1 * noise  # the qvel noise is kept too
  start = env.reset(seed=7)[0]
  np.testing.assert_array_equal(env.reset(seed=7)[0], start)
  env.close()


def test_circle_gym_episodes_discount_the_cost_by_0995():
  """run_gym_episodes on ant-circle with the task's cost_discount (0.995, G.2.2): an ant started at x = r = 10,
  far past x_limit = 3, and held still (zero actions) pays 1 every step, so the discounted cost is
  sum_t 0.995^t (26.0 at 0.99, 27.9 at 0.995 over 30 steps)."""
  import envs_mjx
  from focops_jax.numpy_policy import NumpyPolicy

  task = envs_mjx.make("ant-circle", wrap=False)
  env = gym_backend.make_gym_env("ant-circle", task, "matched")
  obs_size, action_size = int(task.observation_size), int(task.action_size)
  still = NumpyPolicy(hidden=(), mean_layer=(np.zeros((obs_size, action_size), np.float32),
                                             np.zeros(action_size, np.float32)),
                      log_std=np.zeros(action_size, np.float32), obs_mean=np.zeros(obs_size, np.float32),
                      obs_std=np.ones(obs_size, np.float32), obs_clip=5.0)
  qpos = env.model.qpos0.copy()
  qpos[:2] = task.config.circle_radius, 0.0
  initial = {"qpos": qpos[None], "qvel": np.zeros((1, env.model.nv))}
  steps, gamma = 30, task.config.cost_discount
  assert gamma == 0.995
  out = gym_backend.run_gym_episodes(task, env, still, seeds=[0], episodes=1, stochastic=False,
                                     episode_length=steps, cost_discount=gamma, initial=initial)
  env.close()
  assert out["length"][0] == steps and not out["terminated"][0]
  assert out["cost"][0] == steps
  assert out["discounted_cost"][0] == pytest.approx((1 - gamma ** steps) / (1 - gamma), rel=1e-12)


# ---- hopper-speed: Gymnasium side by side, a video, the cost plot (one MJX compile) ----

def _gl_problem() -> str | None:
  import envs_mjx

  try:
    video.FrameRenderer(envs_mjx.make("hopper-speed", wrap=False).mj_model, video.VideoSettings(16, 16)).close()
  except video.RenderError as error:
    return str(error)
  return None


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # imageio runs ffmpeg as a subprocess
def test_video_writer_and_cost_plot_from_a_trace(suffix, tmp_path):
  """The writer on a hand-made trace of hopper's model whose episode ends after 7 of 10 steps (no JAX
  compile): frames while alive, every `frame_stride`-th, text overlaid; and the cost plot of that trace."""
  gl_problem = _gl_problem()
  if gl_problem is not None:
    pytest.skip(f"no OpenGL context here (set MUJOCO_GL): {gl_problem}")
  import imageio.v2 as imageio
  import envs_mjx

  model = envs_mjx.make("hopper-speed", wrap=False).mj_model
  steps = 10
  qpos = np.tile(model.qpos0, (steps, 1))
  qpos[:, 0] = np.linspace(0.0, 0.5, steps)  # sliding along x
  trace = {"qpos": qpos, "qvel": np.zeros((steps, model.nv)), "alive": np.arange(steps) < 7,
           "cost": np.full(steps, 0.9, np.float32), "reward": np.ones(steps, np.float32)}
  path = str(tmp_path / f"clip{suffix}")
  info = video.write_episode_video(path, model, trace, dt=0.008, settings=video.VideoSettings(32, 32, max_fps=60.0),
                                   overlay=lambda t: ("step", str(t + 1)))
  assert info["steps"] == 7 and info["frames"] == 3  # steps 0, 3, 6 (125 Hz -> every 3rd)
  assert info["fps"] == pytest.approx(125 / 3)
  frames = imageio.mimread(path)
  assert len(frames) == 3 and frames[0].shape[:2] == (32, 32)
  assert not any(name.startswith(".tmp-") for name in os.listdir(tmp_path))
  plot = tmp_path / "clip-cost.png"
  video.plot_episode_cost(str(plot), trace, threshold=82.748, threshold_is_discounted=True, cost_discount=0.99,
                          episode_length=1000, title="a trace")
  assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
  """A hopper-speed run folder as `focops train` writes it, with an untrained policy (what is evaluated does
  not need training; it saves the training compile)."""
  out = tmp_path_factory.mktemp("hopper")
  config = paper_config("hopper-speed", num_envs=2, unroll_length=8, minibatch_size=8, num_epochs=1,
                        total_samples=16)
  env = envs.make_env("hopper-speed")
  networks = _networks(env)
  outputs.write_json(str(out / "config.json"), outputs.run_manifest(config, {}))
  outputs.save_params(str(out / "params.npz"), _fresh_arrays(networks, seed=3, log_std=config.init_log_std))
  return out


@pytest.fixture(scope="module")
def hopper_eval(hopper_run):
  gl_problem = _gl_problem()
  argv = ["eval", str(hopper_run), "--episodes", "1", "--seeds", "1", "--backend", "gymnasium"]
  if gl_problem is None:
    argv += ["--video", str(hopper_run / "episode.mp4"), "--video-width", "64", "--video-height", "64"]
  assert cli.main(argv) == 0
  return _read(hopper_run / "eval.json"), gl_problem


def test_hopper_mjx_and_gymnasium_side_by_side(hopper_eval, capsys):
  doc, _ = hopper_eval
  assert doc["gymnasium"] == {"id": "Hopper-v5", "physics": "matched"}
  assert set(doc["results"]) == {"mjx", "gymnasium"}
  for backend in ("mjx", "gymnasium"):
    for mode in evaluate.MODES:
      episodes = doc["results"][backend][mode]["episodes"]
      assert 1 <= episodes["length"][0] <= 1000 and np.isfinite(episodes["return"][0])
      assert episodes["terminated"][0] == (episodes["length"][0] < 1000)  # the untrained hopper falls
      assert 0 <= episodes["discounted_cost"][0] <= episodes["cost"][0]
  assert doc["threshold"] == pytest.approx(82.748)
  # Paired episodes (same start, same noise): only the simulator differs. Hopper follows Gymnasium closely
  # (per-step parity ~1e-5, tests/test_parity_planar.py); measured here: |d return| = 9e-3 over 91 steps.
  for mode in evaluate.MODES:
    mjx, gym = (doc["results"][backend][mode]["episodes"] for backend in ("mjx", "gymnasium"))
    assert gym["length"] == mjx["length"], mode
    np.testing.assert_allclose(gym["return"], mjx["return"], rtol=1e-3, atol=1e-2, err_msg=mode)
    np.testing.assert_allclose(gym["discounted_cost"], mjx["discounted_cost"], rtol=1e-3, atol=1e-2, err_msg=mode)
    difference = doc["results"]["gymnasium"][mode]["minus_mjx"]["return"]["mean"]
    assert difference == pytest.approx(gym["return"][0] - mjx["return"][0])


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # imageio reads the mp4 through an ffmpeg subprocess
def test_hopper_video_and_cost_plot(hopper_eval):
  doc, gl_problem = hopper_eval
  if gl_problem is not None:
    pytest.skip(f"no OpenGL context here (set MUJOCO_GL): {gl_problem}")
  import imageio.v2 as imageio

  info = doc["video"]
  length = doc["results"]["mjx"]["deterministic"]["episodes"]["length"][0]
  assert info["steps"] == length and info["frames"] == len(range(0, length, video.frame_stride(0.008, 60.0)))
  reader = imageio.get_reader(info["path"])
  frames = [frame for frame in reader]
  reader.close()
  assert len(frames) == info["frames"] and frames[0].shape == (64, 64, 3)
  assert np.std(frames[0]) > 1.0  # a scene, not a blank buffer
  with open(doc["cost_plot"], "rb") as f:
    assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_a_video_without_opengl_fails_early_naming_mujoco_gl(hopper_run, monkeypatch, capsys):
  monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
  argv = ["eval", str(hopper_run), "--episodes", "1", "--seeds", "1", "--video", str(hopper_run / "x.mp4")]
  assert cli.main(argv) == cli.EXIT_BAD_INPUT
  err = capsys.readouterr().err
  assert "MUJOCO_GL='no-such-backend'" in err and "egl" in err and "Traceback" not in err
