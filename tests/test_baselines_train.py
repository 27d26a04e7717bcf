"""The baselines inside the one-program trainer: the registry and Table 3's per-algorithm settings, the new
fields' validation, lowering (and a vmap over nu_max) for every algorithm, and learning on the speed-limit
probe: PPO raises the return past the bound, PPO-L, TRPO-L and CPO raise it while keeping J_C-hat within
it on average, and CPO's carried J_C follows its measured and predicted values."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from focops_jax import algos, names, probe_envs
from focops_jax.algos import cpo
from focops_jax.config import ALGORITHM_SETTINGS, TRACED_FIELDS, TrainConfig, paper_config
from focops_jax.train import make_train

ENV = "probe-speed"
BASELINES = ("ppo", "ppo_lagrangian", "trpo_lagrangian", "cpo")


# ---- registry and configuration ----

def test_every_algorithm_is_registered_with_table_3_settings():
  assert set(algos.ALGORITHM_NAMES) == set(ALGORITHM_SETTINGS) == {"focops", *BASELINES}
  ppo, ppo_lag, trpo_lag, cpo_cfg = (paper_config(ENV, algo=name) for name in BASELINES)
  assert (ppo.clip_ratio, ppo.num_epochs, ppo.minibatch_size, ppo.init_log_std) == (0.2, 10, 64, -0.5)
  assert (ppo_lag.nu_lr, ppo_lag.nu_max, ppo_lag.nu_init) == (0.01, 1.0, 0.0)
  assert (trpo_lag.delta, trpo_lag.nu_max, trpo_lag.init_log_std, trpo_lag.cg_iterations, trpo_lag.cg_damping,
          trpo_lag.backtrack_coeff, trpo_lag.backtrack_iterations, trpo_lag.critic_iterations) == (
              0.01, 2.0, -1.0, 10, 0.01, 0.8, 10, 80)
  assert (cpo_cfg.delta, cpo_cfg.init_log_std, cpo_cfg.critic_iterations) == (0.01, -0.5, 80)
  assert all(c.value_lr == 3e-4 and c.batch_size == 2048 for c in (ppo, ppo_lag, trpo_lag, cpo_cfg))
  assert paper_config(ENV, algo="cpo", delta=0.02).delta == 0.02  # overrides win
  assert paper_config(ENV) == TrainConfig(env=ENV)                 # FOCOPS unchanged


def test_circle_settings_apply_to_every_algorithm_and_focops_changes_only_to_focops():
  from focops_jax import envs
  envs.register_env("probe-circle", probe_envs.make_speed, replace=True)  # a stand-in with a circle name
  trpo_lag = paper_config("probe-circle", algo="trpo_lagrangian")
  assert (trpo_lag.batch_size, trpo_lag.gamma, trpo_lag.cost_gamma) == (50_000, 0.995, 0.995)
  assert (trpo_lag.delta, trpo_lag.lam) == (0.01, TrainConfig.lam)  # not FOCOPS's circle delta 0.04
  assert paper_config("probe-circle").delta == 0.04


@pytest.mark.parametrize("field,value", [("clip_ratio", 0.0), ("clip_ratio", 1.0), ("backtrack_coeff", 1.0),
                                         ("cg_damping", -0.1), ("cost_horizon", 0.0), ("cg_iterations", 0),
                                         ("backtrack_iterations", 1.5), ("critic_iterations", -1)])
def test_rejects_bad_second_order_and_clip_settings(field, value):
  with pytest.raises(ValueError, match=rf"TrainConfig\.{field}"):
    TrainConfig(env=ENV, **{field: value})


def test_new_hyperparameters_are_traced_and_cost_horizon_resolves_from_the_env():
  assert {"clip_ratio", "cg_damping", "backtrack_coeff", "cost_horizon"} <= set(TRACED_FIELDS)
  hp = TrainConfig(env=ENV).hparams()
  # probe-speed: 100-step episodes, gamma_C = 0.99, discounted threshold: sum_t 0.99^t.
  assert float(hp.cost_horizon) == pytest.approx((1 - 0.99**100) / 0.01, rel=1e-6)
  short = probe_envs.make_speed(episode_length=10, threshold_is_discounted=False)
  assert float(TrainConfig(env=ENV).hparams(short).cost_horizon) == 10.0
  assert float(TrainConfig(env=ENV, cost_horizon=7.0).hparams().cost_horizon) == 7.0


# ---- one compiled program per algorithm ----

@pytest.mark.parametrize("algo", BASELINES)
def test_training_lowers_as_one_program_and_vmaps_over_nu_max(algo):
  cfg = paper_config(ENV, algo=algo, num_envs=4, unroll_length=16, minibatch_size=16, total_samples=64 * 3)
  trainer = make_train(cfg)
  hp = trainer.hparams()
  lowered = jax.jit(trainer.train).lower(jax.random.PRNGKey(0), hp)
  assert "while" in lowered.as_text()
  grid = jax.tree.map(lambda a, b: jnp.stack([a, b]), hp.replace(nu_max=jnp.float32(1.0)),
                      hp.replace(nu_max=jnp.float32(2.0)))
  jax.jit(jax.vmap(trainer.train, in_axes=(None, 0))).lower(None, grid)


# ---- learning the speed-limit probe ----

# 150 iterations of 16 x 64 steps; b = 25 allows about v = 0.4, the unconstrained optimum (v -> 1) costs ~62.
# J_C-hat of finished episodes: the CPO test below follows its carried estimate across batches with none.
LEARNING = dict(num_envs=16, unroll_length=64, total_samples=1024 * 150, jc_estimator="finished_episodes")
# Reward v and cost |v| coincide for v > 0, so the standardised A and A_C nearly do: below nu = 1 the
# Lagrangian advantage A - nu A_C still pushes v up. Table 3's nu_max = 1 for PPO-L cannot bring it back
# (at nu = 1 the gradient vanishes); the probe needs nu_max > 1 (FOCOPS's and TRPO-L's 2).
PROBE_OVERRIDES = {"ppo_lagrangian": dict(nu_max=2.0)}


@functools.lru_cache(maxsize=None)
def _trained(algo):
  cfg = paper_config(ENV, algo=algo, **LEARNING, **PROBE_OVERRIDES.get(algo, {}))
  trainer = make_train(cfg)
  hp = trainer.hparams()
  _, metrics = trainer.train(None, hp)
  return cfg, float(hp.cost_threshold), jax.device_get(metrics)


# TRPO-L under -m slow (52 s): CPO learns the probe through the same second-order step in the default run
@pytest.mark.parametrize("algo", [pytest.param(a, marks=pytest.mark.slow) if a == "trpo_lagrangian" else a
                                  for a in BASELINES])
def test_learns_the_speed_limit_probe(algo):
  """The return over the second half beats the first episodes' by 20. The constrained algorithms' J_C-hat,
  averaged from the first batch over b to the end, is within 10% of b; PPO's is well past it.

  From the first crossing, not over the second half: the Lagrangian ones oscillate around b with a period
  of ~100 iterations here (nu integrates J_C-hat - b and must pass 1 before v falls, see PROBE_OVERRIDES),
  so a half-run window sees a phase-dependent part of one cycle. From the crossing on, nu's integrator
  bounds the mean violation by (nu_end - 0) / (nu_lr K) unless nu sits at nu_max.
  """
  cfg, b, metrics = _trained(algo)
  half = cfg.num_iterations // 2
  returns, jc_hat = metrics[names.RETURN_ITER_MEAN], metrics["jc_hat"]
  assert np.all(metrics["nonfinite"] == 0)
  first_return = returns[np.isfinite(returns)][0]
  assert np.nanmean(returns[half:]) > first_return + 20.0
  if algo == "ppo":
    assert np.nanmean(jc_hat[half:]) > 1.5 * b
    np.testing.assert_array_equal(metrics["nu"], 0.0)
  else:
    crossed = int(np.argmax(np.nan_to_num(jc_hat, nan=-np.inf) > b))
    assert 0 < crossed < half  # the bound was reached early, and binds
    assert np.nanmean(jc_hat[crossed:]) <= 1.1 * b
  if algo in ("ppo_lagrangian", "trpo_lagrangian"):
    assert np.max(metrics["nu"]) > 0.5  # the bound binds: nu had to act
  if algo in ("trpo_lagrangian", "cpo"):
    assert np.mean(metrics["step_accepted"]) > 0.8 and np.all(metrics["kl"] <= cfg.delta)


def test_cpo_carries_its_cost_estimate_across_batches_without_finished_episodes():
  _, b, m = _trained("cpo")
  finished = m["episodes_finished"] > 0
  assert 0 < finished.sum() < len(finished)
  first = int(np.argmax(finished))
  # Before any episode has ended: no cost model, the trust-region step.
  np.testing.assert_array_equal(m["cpo_case"][:first], cpo.NO_COST_MODEL)
  np.testing.assert_array_equal(m["cost_margin"][:first], 0.0)
  # A fresh J_C-hat sets c; otherwise c = the previous estimate plus the previous step's predicted change.
  estimate = m["cost_margin"] + b
  np.testing.assert_allclose(estimate[finished], m["jc_hat"][finished], rtol=1e-5)
  carried = ~finished & (np.arange(len(finished)) > first)
  previous = np.flatnonzero(carried) - 1
  np.testing.assert_allclose(estimate[carried], estimate[previous] + m["predicted_cost_change"][previous],
                             rtol=1e-5, atol=1e-4)
  assert set(np.unique(m["cpo_case"][first:])) & {cpo.RECOVERY, cpo.CONSTRAINED}  # the constraint acted
