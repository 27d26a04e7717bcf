"""The whole training as one compiled program: lowering, one call for every iteration, chunks == one run,
the in-program KL early stop, metrics, and the evaluation policy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import names, probe_envs
from focops_jax.config import TrainConfig
from focops_jax.train import METRIC_NAMES, make_train

NUM_ITERATIONS = 6


@pytest.fixture(scope="module")
def trainer():
  cfg = TrainConfig(env="probe-speed", num_envs=4, unroll_length=16, minibatch_size=16,
                    total_samples=64 * NUM_ITERATIONS + 10, seed=3, cost_threshold=2.0)
  # 10-step episodes: some end in every 16-step unroll, so nu moves (b = 2 is below their cost).
  return make_train(cfg, env=probe_envs.make_speed(episode_length=10))


@pytest.fixture(scope="module")
def trained(trainer):
  state, metrics = trainer.train(None, trainer.hparams())
  return state, jax.device_get(metrics)


def test_training_lowers_as_one_program(trainer):
  hp = trainer.hparams()
  lowered = jax.jit(trainer.train).lower(jax.random.PRNGKey(0), hp)
  assert "while" in lowered.as_text()  # the iteration loop is inside the program, not in Python
  # Every HParams field is a traced argument: a grid of them vmaps into the same program.
  grid = jax.tree.map(lambda x: jnp.stack([x, x]), hp.replace(lam=jnp.float32(1.0)))
  jax.jit(jax.vmap(trainer.train, in_axes=(None, 0))).lower(None, grid)


def test_one_call_runs_every_iteration(trainer, trained):
  state, metrics = trained
  assert set(METRIC_NAMES) <= set(metrics)
  for name, values in metrics.items():
    assert values.shape == (NUM_ITERATIONS,), name
  np.testing.assert_array_equal(metrics["samples"], 64 * np.arange(1, NUM_ITERATIONS + 1))
  assert int(state.iteration) == NUM_ITERATIONS
  assert np.all(metrics["epochs"] >= 1) and np.all(metrics["epochs"] <= 10)
  np.testing.assert_allclose(metrics["policy_lr"], 3e-4 * (1 - np.arange(NUM_ITERATIONS) / NUM_ITERATIONS),
                             rtol=1e-5)
  assert float(state.obs_stats.count) == 64 * NUM_ITERATIONS
  assert np.all(metrics["episodes_finished"] >= 4) and np.all(np.isfinite(metrics["jc_hat"]))
  np.testing.assert_array_equal(metrics[names.LENGTH_ITER_MEAN], 10.0)
  expected_nu, nu = [], 0.0
  for jc_hat in metrics["jc_hat"]:  # Algorithm 2's step on each iteration's J_C-hat
    nu = min(max(nu + 0.01 * (jc_hat - 2.0), 0.0), 2.0)
    expected_nu.append(nu)
  np.testing.assert_allclose(metrics["nu"], expected_nu, rtol=1e-5, atol=1e-7)
  assert metrics["nu"][-1] > 0


def test_run_in_two_chunks_equals_train_in_one_call(trainer, trained):
  hp = trainer.hparams()
  # train(None, hp) keys from hp.seed = 3; a new-style typed key with the same seed gives the same stream.
  state = trainer.init(jax.random.key(3), hp)
  half = NUM_ITERATIONS // 2
  state, first = trainer.run(state, hp, half)
  state, second = trainer.run(state, hp, half)
  final, metrics = trained
  for name in metrics:
    np.testing.assert_allclose(np.concatenate([first[name], second[name]]), metrics[name], rtol=1e-5,
                               atol=1e-6, err_msg=name)
  raw = lambda x: jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x
  for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(final)):
    a = raw(a)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_kl_early_stop_performs_fewer_epochs(trainer, trained):
  hp = trainer.hparams()
  _, tight = trainer.train(None, hp.replace(delta=jnp.float32(1e-7)))
  _, loose = trainer.train(None, hp.replace(delta=jnp.float32(1e3)))
  np.testing.assert_array_equal(tight["epochs"], 1)   # the check follows each epoch: at least one runs
  np.testing.assert_array_equal(loose["epochs"], 10)
  assert np.all(tight["kl"] > 1e-7) and np.all(loose["kl"] < 1e3)


def test_act_uses_the_normalised_policy(trainer, trained):
  state, _ = trained
  obs = jnp.array([[0.2], [-0.4]])
  mean = trainer.act(state, obs, deterministic=True)
  assert mean.shape == (2, 1)
  samples = jax.vmap(lambda k: trainer.act(state, obs, k))(jax.random.split(jax.random.PRNGKey(0), 4000))
  np.testing.assert_allclose(np.asarray(samples.mean(0)), np.asarray(mean), atol=0.05)
  log_std = state.agent.policy_params["params"]["log_std"]
  np.testing.assert_allclose(np.asarray(samples.std(0)), np.exp(np.asarray(log_std))[None].repeat(2, 0), rtol=0.05)
  with pytest.raises(ValueError, match="needs a key"):
    trainer.act(state, obs)
  # The saved arrays reproduce the deterministic action without the trainer.
  arrays = trainer.policy_params(state)
  normalised = jnp.clip((obs - arrays["obs_mean"]) / arrays["obs_std"], -5.0, 5.0)
  np.testing.assert_allclose(np.asarray(trainer.networks.policy.apply(arrays["policy"], normalised)[0]),
                             np.asarray(mean), rtol=1e-6)


def test_env_with_mismatched_cost_discount_is_rejected():
  cfg = TrainConfig(env="probe-speed", num_envs=4, unroll_length=16, minibatch_size=16, total_samples=64,
                    cost_gamma=0.9)
  with pytest.raises(ValueError, match="cost_gamma=0.9 differs"):
    make_train(cfg, env=probe_envs.make_speed())
  assert make_train(cfg).env.cost_discount == 0.9  # by name, the env is built with that discount
