"""J_C-hat estimators (`TrainConfig.jc_estimator`, docs/focops.md): bias on probes with a known discounted episode
cost, and the lag after a step change of the policy, in the many-envs / short-unroll layout a GPU wants.

The probes are pure JAX (no MJX compile). Bias tolerance: probe-countdown's cost is the same every step, so
both estimators are exact (float32 rounding, 1e-4 relative). probe-speed's episode cost depends on the reset
velocity v0 ~ U(-0.1, 0.1) only through sum_t g^t 0.5^(t+1) |v0| <= 0.1, i.e. < 0.2% of J = 62.4 a; the
per-batch spread of either estimator averages out over 40 batches, so 1% covers bias plus noise.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import episodes, names, probe_envs, rollout

GAMMA = 0.99


def _estimates(env, actions_per_iteration, num_envs: int, unroll: int, *, stagger: bool = True):
  """Both estimators per iteration of a constant-action policy (action a_k at iteration k)."""
  state = rollout.reset(env, jax.random.key(0), num_envs, stagger=stagger)

  @jax.jit
  def one_iteration(state, carried_length, action, key):
    act = lambda obs, _: jnp.full((obs.shape[0], 1), action)
    state, transitions = rollout.collect(env, act, state, key, unroll)
    summary = episodes.summarize(transitions)
    finished = episodes.cost_estimate(summary, threshold_is_discounted=True)
    stepwise, carried_length = episodes.discounted_steps_estimate(transitions, GAMMA, carried_length)
    return state, carried_length, finished, stepwise

  out = {"finished_episodes": [], "discounted_steps": []}
  carried_length = episodes.discounted_length(jnp.float32(env.episode_length), GAMMA)  # as the trainer starts
  for k, action in enumerate(actions_per_iteration):
    state, carried_length, finished, stepwise = one_iteration(state, carried_length, jnp.float32(action),
                                                              jax.random.key(k + 1))
    out["finished_episodes"].append(float(finished))
    out["discounted_steps"].append(float(stepwise))
  return {name: np.asarray(values) for name, values in out.items()}


def _speed_probe_cost(action: float, length: int = 100) -> float:
  """Discounted episode cost of probe-speed under a constant action from v0 = 0: v_t = a (1 - 0.5^(t+1))."""
  t = np.arange(length)
  return float(np.sum(GAMMA ** t * abs(action) * (1.0 - 0.5 ** (t + 1))))


def test_both_estimators_are_exact_on_the_countdown_probe():
  env = probe_envs.make_countdown(length=30)
  known = env.env.discounted_episode_cost()
  got = _estimates(env, [0.0] * 12, num_envs=16, unroll=16, stagger=False)
  # from the first finished episode on (before it, D-bar is the time limit's: 40 steps, not 30)
  np.testing.assert_allclose(got["discounted_steps"][1:], known, rtol=1e-4)
  finished = got["finished_episodes"][~np.isnan(got["finished_episodes"])]
  assert len(finished) >= 6
  np.testing.assert_allclose(finished, known, rtol=1e-4)


@pytest.mark.parametrize("estimator", ["finished_episodes", "discounted_steps"])
def test_estimators_are_unbiased_on_the_speed_probe(estimator):
  action = 0.6
  got = _estimates(probe_envs.make_speed(), [action] * 60, num_envs=32, unroll=64)[estimator][20:]  # after warm-up
  got = got[~np.isnan(got)]
  assert abs(np.mean(got) / _speed_probe_cost(action) - 1.0) < 0.01


def _lag(series: np.ndarray, switch: int, target: float, tolerance: float = 0.05) -> int:
  """Iterations after `switch` until the estimate is within `tolerance` of `target` and stays there."""
  close = np.abs(series[switch:] / target - 1.0) <= tolerance
  close &= ~np.isnan(series[switch:])
  last_far = np.nonzero(~close)[0]
  return 0 if len(last_far) == 0 else int(last_far[-1]) + 1


def test_lag_after_a_policy_step_change_stays_flat_for_discounted_steps_and_grows_for_finished_episodes():
  """100-step episodes; the same 2048-sample batch as 32 x 64 (1.6 iterations an episode) and 256 x 8 (12.5):
  the finished-episode estimate follows the new policy only once its episodes were played by it alone."""
  low, high, switch = 0.2, 0.8, 30
  actions = [low] * switch + [high] * 30
  lags = {}
  for layout in ((32, 64), (256, 8)):
    got = _estimates(probe_envs.make_speed(), actions, *layout)
    lags[layout] = {name: _lag(series, switch, _speed_probe_cost(high)) for name, series in got.items()}
  assert lags[(32, 64)]["discounted_steps"] <= 1 and lags[(256, 8)]["discounted_steps"] <= 1
  assert lags[(32, 64)]["finished_episodes"] >= 2
  assert lags[(256, 8)]["finished_episodes"] >= 10  # about one episode: 100 / 8 steps


def test_reset_each_iteration_collects_every_batch_from_fresh_episodes():
  """The original's collection: 1 env, an unroll longer than the 100-step episode, reset at each iteration's
  start: exactly one (full) episode per batch, the rest cut by the batch end. Running on, a batch of 150 steps
  finishes two episodes now and then."""
  from focops_jax.config import TrainConfig
  from focops_jax.train import make_train

  def finished(reset: bool):
    cfg = TrainConfig(env="probe-speed", num_envs=1, unroll_length=150, minibatch_size=50, num_epochs=1,
                      total_samples=150 * 6, reset_each_iteration=reset, stagger_episodes=False)
    trainer = make_train(cfg)
    _, metrics = jax.jit(trainer.train)(None, trainer.hparams())
    return np.asarray(metrics["episodes_finished"]), np.asarray(metrics[names.LENGTH_ITER_MEAN])

  counts, lengths = finished(reset=True)
  assert counts.tolist() == [1.0] * 6 and lengths.tolist() == [100.0] * 6
  counts, _ = finished(reset=False)
  assert 2.0 in counts.tolist()


def test_the_trainer_steps_nu_on_the_discounted_steps_estimate_every_iteration():
  from focops_jax.config import TrainConfig
  from focops_jax.train import make_train

  cfg = TrainConfig(env="probe-speed", num_envs=64, unroll_length=4, minibatch_size=64, num_epochs=1,
                    total_samples=256 * 8, jc_estimator="discounted_steps", cost_threshold=1.0)
  trainer = make_train(cfg)
  _, metrics = jax.jit(trainer.train)(None, trainer.hparams())
  assert np.all(np.isfinite(metrics["jc_hat"]))  # an estimate in every batch, though few episodes end
  assert np.all(np.diff(np.asarray(metrics["nu"])) > 0)  # J_C-hat > b = 1: nu rises at every iteration
  with pytest.raises(ValueError, match="jc_estimator must be one of"):
    TrainConfig(env="probe-speed", jc_estimator="critic")
