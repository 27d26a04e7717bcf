"""TrainConfig validation (one test per class of bad input), derived sizes, paper_config and HParams."""

import dataclasses
import math

import jax.numpy as jnp
import pytest

from focops_jax import probe_envs
from focops_jax import envs
from focops_jax.config import TRACED_FIELDS, HParams, TrainConfig, paper_config

ENV = "probe-speed"


def test_derived_sizes_and_defaults_follow_table_3():
  cfg = TrainConfig(env=ENV, total_samples=100_000)
  assert cfg.batch_size == 2048 and cfg.num_iterations == 100_000 // 2048 and cfg.num_minibatches == 32
  assert (cfg.minibatch_size, cfg.num_epochs, cfg.hidden_sizes) == (64, 10, (64, 64))
  assert (cfg.lam, cfg.delta, cfg.nu_init, cfg.nu_max, cfg.nu_lr) == (1.5, 0.02, 0.0, 2.0, 0.01)
  assert (cfg.gamma, cfg.gae_lambda, cfg.cost_gae_lambda, cfg.init_log_std) == (0.99, 0.95, 0.95, -0.5)
  assert cfg.policy_lr == cfg.value_lr == 3e-4


@pytest.mark.parametrize("field,value", [("lam", 0.0), ("lam", -1.0)])
def test_rejects_non_positive_temperature(field, value):
  with pytest.raises(ValueError, match=r"TrainConfig\.lam"):
    TrainConfig(env=ENV, **{field: value})


@pytest.mark.parametrize("value", [0.0, -0.01])
def test_rejects_non_positive_trust_region(value):
  with pytest.raises(ValueError, match=r"TrainConfig\.delta"):
    TrainConfig(env=ENV, delta=value)


def test_rejects_negative_nu_max_and_accepts_inf():
  with pytest.raises(ValueError, match=r"TrainConfig\.nu_max"):
    TrainConfig(env=ENV, nu_max=-0.5)
  assert math.isinf(float(TrainConfig(env=ENV, nu_max=math.inf).hparams().nu_max))
  with pytest.raises(ValueError, match=r"TrainConfig\.nu_init"):
    TrainConfig(env=ENV, nu_init=3.0, nu_max=2.0)


def test_rejects_batch_not_divisible_by_minibatch():
  with pytest.raises(ValueError, match=r"TrainConfig\.minibatch_size=100 must divide the batch size"):
    TrainConfig(env=ENV, num_envs=32, unroll_length=64, minibatch_size=100)


@pytest.mark.parametrize("total_samples", [0, -5, 2047])
def test_rejects_non_positive_budget(total_samples):
  with pytest.raises(ValueError, match=r"TrainConfig\.total_samples"):
    TrainConfig(env=ENV, total_samples=total_samples)


def test_rejects_unknown_env_and_algo():
  with pytest.raises(ValueError, match=r"TrainConfig\.env: unknown env 'no-such-task'"):
    TrainConfig(env="no-such-task")
  with pytest.raises(ValueError, match=r"TrainConfig\.algo: unknown algo 'sac'; known: focops, ppo"):
    TrainConfig(env=ENV, algo="sac")  # nothing close: no suggestion


@pytest.mark.parametrize("alias, name", [("ppo-lag", "ppo_lagrangian"), ("trpo-lag", "trpo_lagrangian")])
def test_the_short_algo_names_resolve_to_the_full_ones_with_their_table_3_column(alias, name):
  assert TrainConfig(env=ENV, algo=alias).algo == name  # configs, run folders and results hold the full name
  by_alias, by_name = paper_config("hopper-speed", algo=alias), paper_config("hopper-speed", algo=name)
  assert by_alias == by_name  # Table 3's column of the algorithm, not FOCOPS's
  assert (by_alias.nu_max, by_alias.delta) == {"ppo_lagrangian": (1.0, 0.02), "trpo_lagrangian": (2.0, 0.01)}[name]


@pytest.mark.parametrize("field, name, suggestion", [
    ("algo", "ppo-lagrangian", "ppo_lagrangian"), ("algo", "TRPO_Lagrangian", "trpo_lagrangian"),
    ("algo", "sac", None), ("algo", "cpo_", "cpo"),
    ("env", "hopper_speed", "hopper-speed"), ("env", "ant-cirlce", "ant-circle"),
])
def test_an_unknown_name_suggests_the_closest_known_one(field, name, suggestion):
  kwargs = {"env": ENV, field: name}
  with pytest.raises(ValueError) as raised:
    TrainConfig(**kwargs)
  message = str(raised.value)
  assert message.startswith(f"TrainConfig.{field}: unknown {field} {name!r}")
  if suggestion is None:
    assert "did you mean" not in message
  else:
    assert f"(did you mean {suggestion!r}?)" in message


@pytest.mark.parametrize("field,value", [("num_envs", 0), ("num_envs", 2.0), ("unroll_length", True),
                                         ("hidden_sizes", ()), ("gamma", 1.5), ("gae_lambda", -0.1),
                                         ("eta", 0.0), ("max_grad_norm", 0.0), ("policy_lr", -1.0),
                                         ("network_init", "xavier"), ("value_loss", "huber"),
                                         ("cost_gamma", 0.0), ("cost_threshold", -1.0), ("seed", -1),
                                         ("bootstrap_on_truncation", 1)])
def test_rejects_other_bad_fields_naming_them(field, value):
  with pytest.raises(ValueError, match=rf"TrainConfig\.{field}"):
    TrainConfig(env=ENV, **{field: value})


def test_config_is_frozen():
  cfg = TrainConfig(env=ENV)
  with pytest.raises(Exception):
    cfg.lam = 2.0  # type: ignore[misc]
  assert cfg.replace(lam=2.0).lam == 2.0


def test_hparams_are_float32_scalars_and_resolve_defaults():
  cfg = TrainConfig(env=ENV, delta=0.03)
  hp = cfg.hparams()
  assert isinstance(hp, HParams) and set(TRACED_FIELDS) == set(hp.__dataclass_fields__)
  for name in TRACED_FIELDS:
    value = getattr(hp, name)
    assert value.shape == () and value.dtype == (jnp.int32 if name == "seed" else jnp.float32), name
  assert float(hp.eta) == pytest.approx(0.03)  # eta=None -> delta (Algorithm 2's gate)
  assert float(hp.cost_threshold) == pytest.approx(probe_envs.SpeedLimitProbe().cost_threshold)
  assert float(cfg.replace(cost_threshold=7.0, eta=0.01).hparams().cost_threshold) == 7.0
  other_env = probe_envs.make_speed(cost_threshold=11.0)
  assert float(cfg.hparams(other_env).cost_threshold) == 11.0



def test_hparams_field_order_is_pinned_for_checkpoints():
  # Checkpoints store HParams leaves by path; HParams' fields are TrainConfig's traced fields in their order.
  assert TRACED_FIELDS == tuple(field.name for field in dataclasses.fields(HParams)) == (
      "gamma", "gae_lambda", "cost_gae_lambda", "lam", "delta", "eta", "nu_init", "nu_max", "nu_lr", "policy_lr",
      "value_lr", "l2_coef", "max_grad_norm", "init_log_std", "cost_threshold", "clip_ratio", "cg_damping",
      "backtrack_coeff", "cost_horizon", "seed")

def test_paper_config_speed_and_circle():
  speed = paper_config(ENV, total_samples=100_000)
  assert speed == TrainConfig(env=ENV, total_samples=100_000)
  envs.register_env("probe-circle", probe_envs.make_speed, replace=True)  # a stand-in with a circle name
  circle = paper_config("probe-circle")
  assert circle.batch_size == 50_000 and circle.minibatch_size == 1000
  assert (circle.gamma, circle.cost_gamma, circle.lam, circle.delta) == (0.995, 0.995, 1.0, 0.04)
  assert float(circle.hparams().eta) == pytest.approx(0.04)
  assert paper_config("probe-circle", lam=2.0).lam == 2.0
