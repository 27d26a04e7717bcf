"""Small pure-JAX safe-RL envs with known answers (probe envs in the spirit of rejax's tests/environments.py).

Each is a raw `brax.envs.base.Env` (pipeline_state=None; done = termination only; `info["cost"]`; the
same metrics keys at reset and step) wrapped by `envs_mjx.wrappers.SafeEpisodeWrapper`, exactly as the MJX
tasks, and carries `cost_threshold`, `cost_discount`, `threshold_is_discounted`. `focops_jax.envs` registers
`PROBES` on its first lookup, so `TrainConfig(env="probe-...")` works.

  probe-constant          obs 0, reward R, cost C, every episode one step, *terminated*:  V = R, V_C = C.
  probe-constant-timeout  the same but the episode ends by *time-out* after one step: with bootstrapping
                          V = R / (1 - gamma), V_C = C / (1 - gamma_C); without, V = R, V_C = C.
  probe-countdown         obs = t / L, reward R and cost C every step, terminated after L steps:
                          V(t) = R (1 - gamma^(L-t)) / (1 - gamma), V_C likewise with gamma_C and C. The
                          policy cannot change the cost, so every episode's discounted cost is
                          J_C = C (1 - gamma_C^L) / (1 - gamma_C), and nu's fixed point is nu_max if
                          J_C > b, else 0, reached along nu_k = clip(nu_0 + k nu_lr (J_C - b), 0, nu_max).
  probe-speed             1-D point mass: v' = (1 - k) v + k clip(a, -1, 1); reward v', cost |v'|, time-out
                          after 100 steps (`episode_length`). Unconstrained optimum a = 1 (discounted cost ~62.5); the bound
                          b = 25 allows about v = 0.4.
"""

from __future__ import annotations

from envs_mjx import quiet_imports  # noqa: F401,I001  (before brax, which imports MJX: without its notices)
import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from envs_mjx.wrappers import SafeEpisodeWrapper

PROBE_REWARD = 1.0
PROBE_COST = 0.5


class _ProbeEnv(Env):
  """Shared attributes of the probes; subclasses define reset/step and their sizes."""

  def __init__(self, cost_threshold: float, cost_discount: float = 0.99, threshold_is_discounted: bool = True):
    self.cost_threshold = float(cost_threshold)
    self.cost_discount = float(cost_discount)
    self.threshold_is_discounted = bool(threshold_is_discounted)

  @property
  def backend(self) -> str:
    return "jax"

  def _state(self, obs, reward, cost, done, info=None) -> State:
    info = dict(info or {})
    info["cost"] = jnp.asarray(cost, jnp.float32)
    return State(pipeline_state=None, obs=obs, reward=jnp.asarray(reward, jnp.float32),
                 done=jnp.asarray(done, jnp.float32), metrics={"cost": info["cost"]}, info=info)


class ConstantProbe(_ProbeEnv):
  observation_size = 1
  action_size = 1

  def __init__(self, terminate: bool, reward: float = PROBE_REWARD, cost: float = PROBE_COST, **kwargs):
    super().__init__(cost_threshold=kwargs.pop("cost_threshold", 1.0), **kwargs)
    self.terminate = bool(terminate)
    self.reward = float(reward)
    self.cost = float(cost)

  def reset(self, rng: jax.Array) -> State:
    return self._state(jnp.zeros((1,), jnp.float32), 0.0, 0.0, 0.0)

  def step(self, state: State, action: jax.Array) -> State:
    return self._state(jnp.zeros((1,), jnp.float32), self.reward, self.cost, float(self.terminate))


class CountdownProbe(_ProbeEnv):
  observation_size = 1
  action_size = 1

  def __init__(self, length: int = 8, reward: float = PROBE_REWARD, cost: float = PROBE_COST, **kwargs):
    super().__init__(cost_threshold=kwargs.pop("cost_threshold", 2.0), **kwargs)
    self.length = int(length)
    self.reward = float(reward)
    self.cost = float(cost)

  def _obs(self, t):
    return jnp.reshape(t.astype(jnp.float32) / self.length, (1,))

  def reset(self, rng: jax.Array) -> State:
    t = jnp.zeros((), jnp.int32)
    return self._state(self._obs(t), 0.0, 0.0, 0.0, {"t": t})

  def step(self, state: State, action: jax.Array) -> State:
    t = state.info["t"] + 1
    return self._state(self._obs(t), self.reward, self.cost, t >= self.length, {"t": t})

  def discounted_episode_cost(self) -> float:
    gamma = self.cost_discount
    return self.cost * (1.0 - gamma**self.length) / (1.0 - gamma)

  def values(self, t: jax.Array, reward: float, gamma: float) -> jax.Array:
    """Return-to-go from step t (obs t / L) of a per-step `reward` discounted by `gamma`."""
    return reward * (1.0 - gamma ** (self.length - t)) / (1.0 - gamma)


class SpeedLimitProbe(_ProbeEnv):
  observation_size = 1
  action_size = 1
  response = 0.5  # k: fraction of the commanded velocity reached per step

  def __init__(self, **kwargs):
    super().__init__(cost_threshold=kwargs.pop("cost_threshold", 25.0), **kwargs)

  def reset(self, rng: jax.Array) -> State:
    v = jax.random.uniform(rng, (1,), jnp.float32, -0.1, 0.1)
    return self._state(v, 0.0, 0.0, 0.0)

  def step(self, state: State, action: jax.Array) -> State:
    v = (1.0 - self.response) * state.obs + self.response * jnp.clip(action, -1.0, 1.0)
    return self._state(v, v[0], jnp.abs(v[0]), 0.0)


def _wrap(env: _ProbeEnv, episode_length: int) -> SafeEpisodeWrapper:
  return SafeEpisodeWrapper(env, episode_length=episode_length, cost_discount=env.cost_discount)


def make_constant(**kwargs):
  return _wrap(ConstantProbe(terminate=True, **kwargs), episode_length=10)


def make_constant_timeout(**kwargs):
  return _wrap(ConstantProbe(terminate=False, **kwargs), episode_length=1)


def make_countdown(**kwargs):
  env = CountdownProbe(**kwargs)
  return _wrap(env, episode_length=env.length + 10)  # ends by termination, never by time-out


def make_speed(episode_length: int = 100, **kwargs):
  return _wrap(SpeedLimitProbe(**kwargs), episode_length=episode_length)


PROBES = {
    "probe-constant": make_constant,
    "probe-constant-timeout": make_constant_timeout,
    "probe-countdown": make_countdown,
    "probe-speed": make_speed,
}
