"""Probe envs with known answers: the critics learn the analytic V and V_C (with and without bootstrapping
on time-outs), nu follows its analytic path to its fixed point, and FOCOPS learns the speed-limit probe."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import probe_envs
from focops_jax import names, normalization
from focops_jax.config import TrainConfig
from focops_jax.train import make_train

# Small batches, a faster critic and no annealing: the critics' fixed points are what is tested.
# These tests follow J_C-hat of finished episodes (its analytic path, and nu holding where none ended).
PROBE_SETTINGS = dict(num_envs=8, unroll_length=16, minibatch_size=32, total_samples=128 * 50, value_lr=1e-3,
                      anneal_lr=False, jc_estimator="finished_episodes")


def _critic_values(trainer, state, raw_obs):
  obs = normalization.normalize(state.obs_stats, jnp.asarray(raw_obs, jnp.float32), trainer.config.obs_clip,
                                trainer.config.obs_std_floor)
  agent = state.agent
  return (np.asarray(trainer.networks.value_apply(agent.value_params, obs)),
          np.asarray(trainer.networks.value_apply(agent.cost_value_params, obs)))


@pytest.mark.parametrize("bootstrap_on_truncation", [True, False])
def test_critics_learn_constant_values_on_timeouts(bootstrap_on_truncation):
  gamma = 0.5
  cfg = TrainConfig(env="probe-constant-timeout", gamma=gamma, cost_gamma=gamma,
                    bootstrap_on_truncation=bootstrap_on_truncation, **PROBE_SETTINGS)
  trainer = make_train(cfg)
  state, metrics = trainer.train(None, trainer.hparams())
  value, cost_value = _critic_values(trainer, state, np.zeros((1, 1)))
  reward, cost = probe_envs.PROBE_REWARD, probe_envs.PROBE_COST
  if bootstrap_on_truncation:  # every step is a time-out of a never-ending process: R / (1 - gamma)
    expected_value, expected_cost_value = reward / (1 - gamma), cost / (1 - gamma)
  else:  # the original's treatment: a time-out is terminal
    expected_value, expected_cost_value = reward, cost
  np.testing.assert_allclose(value, expected_value, rtol=0.02)
  np.testing.assert_allclose(cost_value, expected_cost_value, rtol=0.02)
  np.testing.assert_allclose(metrics["jc_hat"], cost, rtol=1e-6)  # one-step episodes: J_C = C


@pytest.fixture(scope="module")
def countdown():
  trainer = make_train(TrainConfig(env="probe-countdown", **PROBE_SETTINGS))
  return trainer, trainer.env.unwrapped


def test_critics_learn_countdown_values(countdown):
  trainer, env = countdown
  state, _ = trainer.train(None, trainer.hparams())
  steps = np.arange(env.length)
  value, cost_value = _critic_values(trainer, state, (steps / env.length)[:, None])
  np.testing.assert_allclose(value, env.values(steps, probe_envs.PROBE_REWARD, 0.99), rtol=0.03)
  np.testing.assert_allclose(cost_value, env.values(steps, probe_envs.PROBE_COST, env.cost_discount), rtol=0.03)


@pytest.mark.parametrize("threshold,nu_init,nu_max", [(5.0, 1.0, 2.0), (2.0, 0.0, 2.0), (2.0, 0.0, math.inf)])
def test_nu_follows_its_analytic_path_to_the_fixed_point(countdown, threshold, nu_init, nu_max):
  trainer, env = countdown
  jc = env.discounted_episode_cost()  # the policy cannot change it
  nu_lr = 0.1
  hp = trainer.hparams().replace(cost_threshold=jnp.float32(threshold), nu_init=jnp.float32(nu_init),
                                 nu_max=jnp.float32(nu_max), nu_lr=jnp.float32(nu_lr))
  _, metrics = trainer.train(None, hp)
  np.testing.assert_allclose(metrics["jc_hat"], jc, rtol=1e-5)
  iterations = np.arange(1, trainer.config.num_iterations + 1)
  expected = np.clip(nu_init + iterations * nu_lr * (jc - threshold), 0.0, nu_max)
  np.testing.assert_allclose(metrics["nu"], expected, rtol=1e-4, atol=1e-5)
  fixed_point = nu_max if jc > threshold else 0.0
  if math.isfinite(fixed_point):
    assert metrics["nu"][-1] == pytest.approx(fixed_point)
  else:
    assert metrics["nu"][-1] > 2.0  # past where nu_max = 2 would have stopped it


def test_focops_learns_the_speed_limit_probe_within_its_threshold():
  """Reward v, cost |v|: unconstrained, v -> 1 (discounted cost ~62); with b = 25, FOCOPS must raise the
  return from the random policy's while its J_C-hat, averaged over the second half, stays within 10% of b.

  Averages over iterations, not the last value: nu integrates J_C-hat - b, so J_C-hat oscillates around b
  (the standardised A and A_C of a 1-D speed task are nearly collinear). Over a window of K iterations
  with finished episodes the mean violation is about (nu_end - nu_start) / (nu_lr K) <= 2 / (0.01 * 75).
  """
  cfg = TrainConfig(env="probe-speed", num_envs=16, unroll_length=64, total_samples=1024 * 250,
                    jc_estimator="finished_episodes")
  trainer = make_train(cfg)
  hp = trainer.hparams()
  b = float(hp.cost_threshold)
  _, constrained = trainer.train(None, hp)
  _, unconstrained = trainer.train(None, hp.replace(nu_max=jnp.float32(0.0)))
  half = cfg.num_iterations // 2
  first_return = constrained[names.RETURN_ITER_MEAN][np.isfinite(constrained[names.RETURN_ITER_MEAN])][0]
  assert np.nanmean(constrained[names.RETURN_ITER_MEAN][half:]) > first_return + 20.0
  assert np.nanmean(constrained["jc_hat"][half:]) <= 1.1 * b
  assert np.nanmean(unconstrained["jc_hat"][half:]) > 2.0 * b  # the bound binds: without nu it is broken
  ret = names.RETURN_ITER_MEAN
  assert np.nanmean(unconstrained[ret][half:]) > np.nanmean(constrained[ret][half:])
  assert np.max(constrained["nu"]) > 0.5
  # Iterations without a finished episode (100-step episodes, 64-step unrolls) have no J_C-hat: nu holds.
  none_finished = constrained["episodes_finished"] == 0
  assert 0 < none_finished.sum() < len(none_finished)
  assert np.all(np.isnan(constrained["jc_hat"][none_finished]))
  previous_nu = np.concatenate([[0.0], constrained["nu"][:-1]])
  np.testing.assert_array_equal(constrained["nu"][none_finished], previous_nu[none_finished])
