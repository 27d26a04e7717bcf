"""Gaussian policy with a state-independent log-std, and the reward / cost critics (flax linen MLPs).

Two initialisations (`TrainConfig.network_init`):
  "original"    torch's nn.Linear default, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases, with
                the policy-mean and value-head weights scaled by 0.1 and their biases zeroed (models.py of
                the original code). Default: it is what produced the paper's numbers.
  "orthogonal"  PPO-style orthogonal init: gain sqrt(2) hidden, 0.01 policy mean, 1.0 value head, zero biases.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp

Params = chex.ArrayTree
HEAD_SCALE = 0.1  # original: mean_layer / v_head weights .mul_(0.1)


def _torch_uniform(fan_in: int, scale: float = 1.0) -> Callable:
  bound = scale / float(fan_in) ** 0.5

  def init(key, shape, dtype=jnp.float32):
    return jax.random.uniform(key, shape, dtype, -bound, bound)

  return init


def _dense(features: int, fan_in: int, init: str, head_gain: float | None) -> nn.Dense:
  """A layer initialised per scheme; `head_gain` None for a hidden layer, else the output layer's gain."""
  if init == "original":
    if head_gain is None:
      return nn.Dense(features, kernel_init=_torch_uniform(fan_in), bias_init=_torch_uniform(fan_in))
    return nn.Dense(features, kernel_init=_torch_uniform(fan_in, HEAD_SCALE), bias_init=nn.initializers.zeros)
  if init == "orthogonal":
    gain = 2.0**0.5 if head_gain is None else head_gain
    return nn.Dense(features, kernel_init=nn.initializers.orthogonal(gain), bias_init=nn.initializers.zeros)
  raise ValueError(f"unknown network init {init!r}")


class MLPTorso(nn.Module):
  hidden_sizes: Sequence[int]
  init_scheme: str

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    for size in self.hidden_sizes:
      x = jnp.tanh(_dense(size, x.shape[-1], self.init_scheme, None)(x))
    return x


class GaussianPolicy(nn.Module):
  """obs -> (mean, log_std); log_std is one parameter vector (zeros at init; `init_params` sets it)."""

  action_size: int
  hidden_sizes: Sequence[int]
  init_scheme: str

  @nn.compact
  def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    hidden = MLPTorso(self.hidden_sizes, self.init_scheme)(obs)
    mean = _dense(self.action_size, hidden.shape[-1], self.init_scheme, 0.01)(hidden)
    log_std = self.param("log_std", nn.initializers.zeros, (self.action_size,))
    return mean, jnp.broadcast_to(log_std, mean.shape)


class ValueNet(nn.Module):
  hidden_sizes: Sequence[int]
  init_scheme: str

  @nn.compact
  def __call__(self, obs: jax.Array) -> jax.Array:
    hidden = MLPTorso(self.hidden_sizes, self.init_scheme)(obs)
    return _dense(1, hidden.shape[-1], self.init_scheme, 1.0)(hidden)[..., 0]


@dataclasses.dataclass(frozen=True)
class Networks:
  """The three networks of Algorithm 2; the reward and cost critics share an architecture, not parameters."""

  obs_size: int
  action_size: int
  hidden_sizes: tuple[int, ...]
  init_scheme: str

  @property
  def policy(self) -> GaussianPolicy:
    return GaussianPolicy(self.action_size, self.hidden_sizes, self.init_scheme)

  @property
  def critic(self) -> ValueNet:
    return ValueNet(self.hidden_sizes, self.init_scheme)

  def init_params(self, key: jax.Array, init_log_std: jax.Array) -> tuple[Params, Params, Params]:
    """(policy, value, cost_value) params; `init_log_std` may be traced (it is an HParams field)."""
    policy_key, value_key, cost_key = jax.random.split(key, 3)
    dummy_obs = jnp.zeros((1, self.obs_size), jnp.float32)
    policy_params = self.policy.init(policy_key, dummy_obs)
    log_std = jnp.full((self.action_size,), init_log_std, jnp.float32)
    policy_params = {"params": {**policy_params["params"], "log_std": log_std}}
    return policy_params, self.critic.init(value_key, dummy_obs), self.critic.init(cost_key, dummy_obs)

  def policy_apply(self, params: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    return self.policy.apply(params, obs)

  def value_apply(self, params: Params, obs: jax.Array) -> jax.Array:
    return self.critic.apply(params, obs)
