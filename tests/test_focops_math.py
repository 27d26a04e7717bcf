"""Building blocks against independent references: KL, GAE, the Eq. (12) gradient and its gate, the nu
step, the observation normaliser, gradient clipping."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import distributions, gae, lagrange, normalization, optim
from focops_jax.algos.focops import policy_loss

from batch_testing import sampled_batch


# ---- diagonal-Gaussian KL ----

def test_kl_matches_monte_carlo_estimate():
  key_p, key_q, key_s = jax.random.split(jax.random.PRNGKey(0), 3)
  mean_p, mean_q = jax.random.normal(key_p, (2, 3)) * 0.5
  log_std_p, log_std_q = jax.random.normal(key_q, (2, 3)) * 0.3
  samples = distributions.sample(key_s, jnp.broadcast_to(mean_p, (400_000, 3)), log_std_p)
  log_ratio = distributions.log_prob(mean_p, log_std_p, samples) - distributions.log_prob(mean_q, log_std_q, samples)
  estimate, stderr = float(jnp.mean(log_ratio)), float(jnp.std(log_ratio)) / math.sqrt(samples.shape[0])
  exact = float(distributions.kl(mean_p, log_std_p, mean_q, log_std_q))
  assert exact > 0.05
  assert abs(estimate - exact) < 4 * stderr + 1e-4
  assert float(distributions.kl(mean_p, log_std_p, mean_p, log_std_p)) == pytest.approx(0.0, abs=1e-7)


def test_log_prob_matches_scipy_formula():
  mean, log_std, x = jnp.array([0.3, -1.0]), jnp.array([-0.5, 0.2]), jnp.array([1.0, -0.4])
  std = np.exp(np.asarray(log_std))
  reference = np.sum(-0.5 * ((np.asarray(x) - np.asarray(mean)) / std) ** 2 - np.log(std * np.sqrt(2 * np.pi)))
  assert float(distributions.log_prob(mean, log_std, x)) == pytest.approx(reference, rel=1e-6)


# ---- GAE ----

def _reference_gae(rewards, values, next_values, dones, truncations, gamma, lam, bootstrap_on_truncation):
  """Episode by episode, as the original data_generator: per env, cut the unroll into segments at `done`;
  inside a segment V(s_{t+1}) is values[t+1]; at its end bootstrap from next_values unless terminated."""
  num_steps, num_envs = rewards.shape
  advantages = np.zeros_like(rewards)
  for env in range(num_envs):
    start = 0
    while start < num_steps:
      end = start
      while end < num_steps - 1 and not dones[end, env]:
        end += 1
      terminal = dones[end, env] and not (bootstrap_on_truncation and truncations[end, env])
      previous = 0.0
      for t in range(end, start - 1, -1):
        next_value = (0.0 if terminal else next_values[t, env]) if t == end else values[t + 1, env]
        delta = rewards[t, env] + gamma * next_value - values[t, env]
        previous = delta + gamma * lam * previous
        advantages[t, env] = previous
      start = end + 1
  return advantages


@pytest.mark.parametrize("bootstrap_on_truncation", [True, False])
def test_gae_matches_numpy_reference(bootstrap_on_truncation):
  rng = np.random.default_rng(1)
  num_steps, num_envs, gamma, lam = 40, 5, 0.97, 0.9
  rewards = rng.normal(size=(num_steps, num_envs)).astype(np.float32)
  values = rng.normal(size=(num_steps, num_envs)).astype(np.float32)
  dones = rng.random((num_steps, num_envs)) < 0.15
  truncations = dones & (rng.random((num_steps, num_envs)) < 0.5)
  assert dones.sum() > 10 and truncations.sum() > 3 and (dones & ~truncations).sum() > 3
  # V(final_obs): the next row's value where the episode goes on, a fresh value where it ended or at the end.
  next_values = np.concatenate([values[1:], rng.normal(size=(1, num_envs))]).astype(np.float32)
  next_values = np.where(dones, rng.normal(size=dones.shape), next_values).astype(np.float32)
  terminations = dones & ~truncations if bootstrap_on_truncation else dones

  advantages = gae.generalized_advantages(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(next_values),
                                          jnp.asarray(terminations, jnp.float32), jnp.asarray(dones, jnp.float32),
                                          gamma, lam)
  reference = _reference_gae(rewards, values, next_values, dones, truncations, gamma, lam, bootstrap_on_truncation)
  np.testing.assert_allclose(np.asarray(advantages), reference, rtol=1e-5, atol=1e-5)


def test_standardize_uses_batch_mean_and_population_std():
  x = jnp.array([1.0, 2.0, 4.0, 9.0])
  expected = (np.asarray(x) - 4.0) / (np.std(np.asarray(x)) + 1e-6)
  np.testing.assert_allclose(np.asarray(gae.standardize(x)), expected, rtol=1e-6)


# ---- the policy loss: autodiff gradient == Eq. (12) by hand ----

def _linear_policy(params, obs):
  mean = obs @ params["w"] + params["b"]
  return mean, jnp.broadcast_to(params["log_std"], mean.shape)


def _random_batch(key, batch_size=64, obs_size=3, action_size=2):
  keys = jax.random.split(key, 7)
  params = {"w": jax.random.normal(keys[0], (obs_size, action_size)) * 0.5,
            "b": jax.random.normal(keys[1], (action_size,)) * 0.1,
            "log_std": jnp.array([-0.5, -0.2])}
  # pi_theta_k: a perturbation of theta so that per-sample KLs spread on both sides of eta.
  old_params = jax.tree.map(lambda p, k: p + 0.15 * jax.random.normal(k, p.shape), params,
                            {"w": keys[2], "b": keys[3], "log_std": keys[4]})
  obs = jax.random.normal(keys[5], (batch_size, obs_size))
  old_means, old_log_stds = _linear_policy(old_params, obs)
  batch = sampled_batch(keys[6], obs, old_means, old_log_stds)
  return params, batch


def _eq12_by_hand(params, batch, lam, nu, eta):
  """(1/B) sum_j [grad KL(pi_theta||pi_theta')[s_j] - (1/lam) grad pi_theta(a_j|s_j) / pi_theta'(a_j|s_j)
  (A_j - nu A^C_j)] 1[KL[s_j] <= eta], with the Gaussian derivatives written out and
  grad pi / pi' = ratio * grad log pi."""
  obs, a = np.asarray(batch.obs, np.float64), np.asarray(batch.actions, np.float64)
  mu = obs @ np.asarray(params["w"], np.float64) + np.asarray(params["b"], np.float64)
  log_std = np.broadcast_to(np.asarray(params["log_std"], np.float64), mu.shape)
  mu_old, log_std_old = np.asarray(batch.old_means, np.float64), np.asarray(batch.old_log_stds, np.float64)
  var, var_old = np.exp(2 * log_std), np.exp(2 * log_std_old)
  kl = np.sum(log_std_old - log_std + (var + (mu - mu_old) ** 2) / (2 * var_old) - 0.5, axis=1)
  log_prob = np.sum(-0.5 * (a - mu) ** 2 / var - log_std - 0.5 * np.log(2 * np.pi), axis=1)
  ratio = np.exp(log_prob - np.asarray(batch.old_log_probs, np.float64))
  weight = ratio * (np.asarray(batch.advantages) - nu * np.asarray(batch.cost_advantages)) / lam
  gate = (kl <= eta).astype(np.float64)
  d_kl_d_mu, d_kl_d_log_std = (mu - mu_old) / var_old, var / var_old - 1.0
  d_logp_d_mu, d_logp_d_log_std = (a - mu) / var, (a - mu) ** 2 / var - 1.0
  d_mu = gate[:, None] * (d_kl_d_mu - weight[:, None] * d_logp_d_mu)
  d_log_std = gate[:, None] * (d_kl_d_log_std - weight[:, None] * d_logp_d_log_std)
  batch_size = obs.shape[0]
  return {"w": obs.T @ d_mu / batch_size, "b": d_mu.sum(0) / batch_size,
          "log_std": d_log_std.sum(0) / batch_size}, kl


def test_policy_loss_gradient_is_eq_12_with_the_gate_active():
  params, batch = _random_batch(jax.random.PRNGKey(3))
  lam, nu = 1.5, 0.7
  _, kl = _eq12_by_hand(params, batch, lam, nu, np.inf)
  eta = float(np.quantile(kl, 0.6))  # ~40% of the samples gated out
  expected, kl = _eq12_by_hand(params, batch, lam, nu, eta)
  assert 0.2 < np.mean(kl > eta) < 0.6
  grads, aux = jax.grad(lambda p: policy_loss(_linear_policy, p, batch, lam, nu, eta), has_aux=True)(params)
  for name in expected:
    np.testing.assert_allclose(np.asarray(grads[name]), expected[name], rtol=2e-4, atol=1e-6, err_msg=name)
  assert float(aux["gate_fraction"]) == pytest.approx(np.mean(kl <= eta), abs=1e-6)


def test_gate_zeroes_the_contribution_of_samples_with_kl_above_eta():
  params, batch = _random_batch(jax.random.PRNGKey(4))
  lam, nu = 1.0, 0.3
  _, kl = _eq12_by_hand(params, batch, lam, nu, np.inf)
  eta = float(np.median(kl))
  gated_out = jnp.asarray(kl > eta)
  grad = lambda b: jax.grad(lambda p: policy_loss(_linear_policy, p, b, lam, nu, eta)[0])(params)
  base = grad(batch)
  # Arbitrary advantages and actions on the gated-out samples leave the gradient unchanged ...
  scrambled = batch.replace(advantages=jnp.where(gated_out, 100.0, batch.advantages),
                            cost_advantages=jnp.where(gated_out, -50.0, batch.cost_advantages),
                            actions=jnp.where(gated_out[:, None], batch.actions + 3.0, batch.actions))
  for name in base:
    np.testing.assert_allclose(np.asarray(grad(scrambled)[name]), np.asarray(base[name]), rtol=1e-6, atol=1e-7)
  # ... while the same change on a gated-in sample does change it.
  changed = batch.replace(advantages=jnp.where(~gated_out, 100.0, batch.advantages))
  assert not np.allclose(np.asarray(grad(changed)["w"]), np.asarray(base["w"]))
  # Without a gate (eta = inf) those samples count.
  ungated = lambda b: jax.grad(lambda p: policy_loss(_linear_policy, p, b, lam, nu, jnp.inf)[0])(params)
  assert not np.allclose(np.asarray(ungated(scrambled)["w"]), np.asarray(ungated(batch)["w"]))


# ---- the nu step ----

@pytest.mark.parametrize("nu,jc,b,nu_max,expected", [
    (0.5, 30.0, 25.0, 2.0, 0.55),            # interior step nu + lr (J_C - b)
    (0.5, 20.0, 25.0, 2.0, 0.45),
    (0.01, 0.0, 25.0, 2.0, 0.0),             # projected at 0
    (1.98, 50.0, 25.0, 2.0, 2.0),            # projected at nu_max
    (1.98, 50.0, 25.0, math.inf, 2.23),      # nu_max = inf: no upper bound
    (0.0, 30.0, 25.0, 0.0, 0.0),             # nu_max = 0: unconstrained
])
def test_nu_step_and_projection(nu, jc, b, nu_max, expected):
  new_nu = lagrange.update_multiplier(jnp.float32(nu), jnp.float32(jc), jnp.float32(3), jnp.float32(b),
                                      jnp.float32(0.01), jnp.float32(nu_max))
  assert float(new_nu) == pytest.approx(expected, abs=1e-6)


def test_nu_unchanged_when_no_episode_finished():
  new_nu = lagrange.update_multiplier(jnp.float32(0.7), jnp.float32(jnp.nan), jnp.float32(0), jnp.float32(25.0),
                                      jnp.float32(0.01), jnp.float32(2.0))
  assert float(new_nu) == pytest.approx(0.7)


# ---- observation normaliser ----

def test_running_stats_match_numpy_over_all_batches():
  rng = np.random.default_rng(5)
  chunks = [rng.normal(loc=3.0, scale=[0.5, 2.0, 1e-4], size=(n, 3)).astype(np.float32) for n in (7, 64, 33)]
  stats = normalization.init(3)
  np.testing.assert_array_equal(np.asarray(normalization.normalize(stats, jnp.ones(3) * 9.0, 5.0, 1e-2)), 5.0)
  for chunk in chunks:
    stats = normalization.update(stats, jnp.asarray(chunk))
  everything = np.concatenate(chunks)
  np.testing.assert_allclose(np.asarray(stats.mean), everything.mean(0), rtol=1e-5)
  expected_std = np.maximum(everything.std(0, ddof=1), 1e-2)  # sample std, floored as the original
  np.testing.assert_allclose(np.asarray(normalization.std(stats, 1e-2)), expected_std, rtol=1e-4)
  x = jnp.asarray(everything[:5])
  expected = np.clip((everything[:5] - everything.mean(0)) / expected_std, -5.0, 5.0)
  np.testing.assert_allclose(np.asarray(normalization.normalize(stats, x, 5.0, 1e-2)), expected, rtol=1e-3, atol=1e-4)


# ---- gradient clipping and schedule ----

def test_clip_by_global_norm_matches_torch_rule():
  grads = {"a": jnp.array([3.0, 4.0]), "b": jnp.array([12.0])}  # norm 13
  clipped, norm = optim.clip_by_global_norm(grads, jnp.float32(6.5))
  assert float(norm) == pytest.approx(13.0)
  scale = 6.5 / (13.0 + 1e-6)
  np.testing.assert_allclose(np.asarray(clipped["a"]), [3.0 * scale, 4.0 * scale], rtol=1e-6)
  unclipped, _ = optim.clip_by_global_norm(grads, jnp.float32(jnp.inf))
  np.testing.assert_array_equal(np.asarray(unclipped["b"]), [12.0])


def test_linear_anneal_matches_original_lambda_lr():
  scales = [float(optim.linear_anneal(jnp.int32(i), 4)) for i in range(6)]
  assert scales == pytest.approx([1.0, 0.75, 0.5, 0.25, 0.0, 0.0])


# ---- episode statistics and J_C-hat ----

def _transitions(done, episode_cost, episode_discounted_cost, episode_full=None):
  from focops_jax.rollout import Transition
  zeros = jnp.zeros_like(done)
  return Transition(obs=zeros[..., None], action=zeros[..., None], reward=zeros, cost=zeros, done=done,
                    truncation=zeros, final_obs=zeros[..., None], episode_return=episode_cost * 2.0,
                    episode_cost=episode_cost, episode_discounted_cost=episode_discounted_cost,
                    episode_length=zeros, episode_full=jnp.ones_like(done) if episode_full is None else episode_full,
                    episode_time=zeros)


def test_cost_estimate_averages_only_finished_episodes_in_the_threshold_unit():
  from focops_jax import episodes
  done = jnp.array([[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
  # Stale statistics where done == 0 must not leak into the means.
  episode_cost = jnp.array([[99.0, 4.0], [6.0, 99.0], [99.0, 8.0]])
  summary = episodes.summarize(_transitions(done, episode_cost, episode_cost / 2.0))
  assert float(summary.episodes_finished) == 3.0
  assert float(summary.episode_return) == pytest.approx(12.0)
  assert float(episodes.cost_estimate(summary, threshold_is_discounted=False)) == pytest.approx(6.0)
  assert float(episodes.cost_estimate(summary, threshold_is_discounted=True)) == pytest.approx(3.0)
  none = episodes.summarize(_transitions(jnp.zeros((3, 2)), episode_cost, episode_cost))
  assert float(none.episodes_finished) == 0.0 and math.isnan(float(episodes.cost_estimate(none, True)))
  # A staggered (shortened) first episode is not counted: only the full one at [2, 1] is.
  shortened = episodes.summarize(_transitions(done, episode_cost, episode_cost,
                                              episode_full=jnp.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])))
  assert float(shortened.episodes_finished) == 1.0
  assert float(episodes.cost_estimate(shortened, threshold_is_discounted=False)) == pytest.approx(8.0)
