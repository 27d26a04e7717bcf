"""Staggered first episodes (`TrainConfig.stagger_episodes`): time-outs spread over the batches, the shortened
first episodes are flagged and left out of the statistics, every later episode has the full time limit, and an
unstaggered reset is the reset it always was."""

import jax
import jax.numpy as jnp
import numpy as np

from focops_jax import episodes, probe_envs, rollout
from focops_jax.config import TrainConfig
from focops_jax.train import make_train

EPISODE_LENGTH, NUM_ENVS, STEPS = 100, 64, 250


def _roll(stagger):
  env = probe_envs.make_speed(episode_length=EPISODE_LENGTH)
  state = rollout.reset(env, jax.random.PRNGKey(3), NUM_ENVS, stagger=stagger)
  act = lambda obs, key: jnp.zeros((obs.shape[0], 1))
  return state, jax.jit(lambda s: rollout.collect(env, act, s, jax.random.PRNGKey(4), STEPS))(state)[1]


def test_staggered_time_outs_spread_and_only_full_episodes_count():
  _, plain = _roll(stagger=False)
  _, staggered = _roll(stagger=True)
  done, full, length = (np.asarray(x) for x in (staggered.done, staggered.episode_full, staggered.episode_length))
  # Unstaggered, every env times out at steps 100 and 200 together.
  assert set(np.flatnonzero(np.asarray(plain.done).any(axis=1)) + 1) == {100, 200}
  assert np.asarray(plain.episode_full)[np.asarray(plain.done) > 0].all()
  first_end = done.argmax(axis=0) + 1  # step of each env's first time-out
  assert first_end.min() >= 1 and first_end.max() <= EPISODE_LENGTH and len(set(first_end)) > NUM_ENVS // 4
  for env in range(NUM_ENVS):
    ends = np.flatnonzero(done[:, env]) + 1
    np.testing.assert_array_equal(ends[1:] - ends[:-1], EPISODE_LENGTH)  # later episodes: the full limit
    assert full[ends[0] - 1, env] == float(ends[0] == EPISODE_LENGTH)    # the first: full only if not shortened
    assert (full[ends[1:] - 1, env] == 1.0).all() and (length[ends[1:] - 1, env] == EPISODE_LENGTH).all()
  # Statistics count only full episodes: about NUM_ENVS / EPISODE_LENGTH of them per step after the first 100.
  counted = episodes.summarize(staggered).episodes_finished
  assert float(counted) == float((done * full).sum()) == float(sum(len(np.flatnonzero(done[:, e])) - 1 +
                                                                   (done[:, e].argmax() == EPISODE_LENGTH - 1)
                                                                   for e in range(NUM_ENVS)))


def test_an_unstaggered_reset_is_unchanged_and_staggering_changes_only_the_time_limit():
  plain, _ = _roll(stagger=False)
  staggered, _ = _roll(stagger=True)
  env = probe_envs.make_speed(episode_length=EPISODE_LENGTH)
  before = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), NUM_ENVS))  # what reset always did
  assert jax.tree.all(jax.tree.map(lambda a, b: bool(jnp.array_equal(a, b)), plain, before))
  for key in plain.info:
    if key != "time_limit":
      np.testing.assert_array_equal(np.asarray(staggered.info[key]), np.asarray(plain.info[key]), err_msg=key)
  assert (np.asarray(plain.info["time_limit"]) == EPISODE_LENGTH).all()
  assert (np.asarray(staggered.info["time_limit"]) <= EPISODE_LENGTH).all()


def test_a_staggered_run_trains_and_updates_nu_in_more_iterations():
  """probe-speed at 4 envs x 25 steps: unstaggered, all 4 envs time out together every 4th iteration."""
  base = TrainConfig(env="probe-speed", num_envs=4, unroll_length=25, minibatch_size=50, num_epochs=1,
                     total_samples=100 * 12, cost_threshold=1.0)
  counts = {}
  for stagger in (False, True):
    trainer = make_train(base.replace(stagger_episodes=stagger))
    _, metrics = trainer.train(jax.random.PRNGKey(0), trainer.hparams())
    finished = np.asarray(metrics["episodes_finished"])
    assert np.isfinite(np.asarray(metrics["nu"])).all()
    counts[stagger] = int((finished > 0).sum())
  assert counts[False] == 3  # iterations 4, 8, 12
  assert counts[True] > counts[False]
