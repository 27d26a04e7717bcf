"""Evaluation of a trained policy on its MJX task: whole episodes, deterministic and stochastic, in one program.

    runner = make_episode_runner(env, networks, obs_clip)      # env: the wrapped env training used
    result = evaluate(runner, arrays, seeds=(0, 1), episodes=5)
    result.episodes["deterministic"]["return"]                 # [len(seeds) * episodes], seed-major
    summary = summarize(result.episodes["deterministic"], threshold, threshold_is_discounted)

Every episode of both modes runs in one jitted, vmapped `lax.scan` of `episode_length` steps on the bare
task (no auto-reset): an episode ends at termination or at the time limit, and from its end on the env
state is frozen and nothing is added (a select, so a NaN after the end cannot leak in). The statistics
are those of `SafeEpisodeWrapper` (the discounted cost sums cost_discount^t * cost_t from t = 0).

Actions are what training takes: the Gaussian's mean (deterministic) or a sample (stochastic) of the
policy on clip((obs - obs_mean) / obs_std, -obs_clip, obs_clip), unclipped (the envs take raw actions;
MuJoCo clamps ctrl to the actuators' range). Episode (seed s, episode e) starts from the reset key
fold_in(PRNGKey(s), e) in both modes, so the two modes start from the same states, and adding seeds or
episodes leaves the existing episodes as they were.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from envs_mjx.wrappers import SafeEpisodeWrapper
from focops_jax import distributions
from focops_jax.config import cost_statistic
from focops_jax.stats import bootstrap_mean_ci

MODES = ("deterministic", "stochastic")
EPISODE_FIELDS = ("return", "cost", "discounted_cost", "length", "terminated")


@dataclasses.dataclass(frozen=True)
class EpisodeRunner:
  env: SafeEpisodeWrapper
  episode_length: int
  cost_discount: float
  run: Callable[..., tuple[dict[str, jax.Array], dict[str, jax.Array]]]  # jitted, see make_episode_runner

  @property
  def task(self) -> Any:
    return self.env.env


@dataclasses.dataclass(frozen=True)
class EvalResult:
  seeds: tuple[int, ...]
  episodes_per_seed: int
  episodes: dict[str, dict[str, np.ndarray]]  # mode -> field -> [len(seeds) * episodes_per_seed]
  trace: dict[str, np.ndarray]                # per step of the first deterministic episode (see make_episode_runner)
  initial: dict[str, np.ndarray]              # MJX tasks: "qpos", "qvel" [len(seeds) * episodes_per_seed, n]
  compile_s: float = float("nan")
  run_s: float = float("nan")


def bare_task(env: Any) -> Any:
  if not isinstance(env, SafeEpisodeWrapper):
    raise TypeError(f"evaluation needs the wrapped env training uses (SafeEpisodeWrapper), got {type(env).__name__}")
  return env.env


def make_episode_runner(env: SafeEpisodeWrapper, networks: Any, obs_clip: float) -> EpisodeRunner:
  """`run(arrays, reset_keys [B], action_keys [B], stochastic [B] bool)` -> (episodes, trace, initial).

  episodes: "return", "cost", "discounted_cost" (float32 [B]), "length" (int32), "terminated" (bool:
  ended by the task, not the time limit). trace: episode 0's per-step "reward", "cost", "alive" [T] and,
  for MJX tasks, "qpos"/"qvel" [T, n] of the state *before* each step (what a video shows). initial: for
  MJX tasks, every episode's initial "qpos"/"qvel" [B, n] (where Gymnasium's episodes start).
  """
  task = bare_task(env)
  length, gamma = int(env.episode_length), float(env.cost_discount)
  has_physics = getattr(task, "mj_model", None) is not None

  def actions(arrays, obs, key, stochastic):
    obs_n = jnp.clip((obs - arrays["obs_mean"]) / arrays["obs_std"], -obs_clip, obs_clip)
    mean, log_std = networks.policy_apply(arrays["policy"], obs_n)
    return jnp.where(stochastic, distributions.sample(key, mean, log_std), mean)

  def run(arrays, reset_keys, action_keys, stochastic):
    state = jax.vmap(task.reset)(reset_keys)
    initial = ({"qpos": state.pipeline_state.qpos, "qvel": state.pipeline_state.qvel} if has_physics else {})
    batch = reset_keys.shape[0]
    zeros = jnp.zeros((batch,), jnp.float32)
    totals = {"return": zeros, "cost": zeros, "discounted_cost": zeros, "length": jnp.zeros((batch,), jnp.int32),
              "terminated": jnp.zeros((batch,), jnp.bool_)}
    alive = jnp.ones((batch,), jnp.bool_)

    def step(carry, t):
      state, totals, alive = carry
      keys = jax.vmap(lambda key: jax.random.fold_in(key, t))(action_keys)
      action = jax.vmap(actions, in_axes=(None, 0, 0, 0))(arrays, state.obs, keys, stochastic)
      nxt = jax.vmap(task.step)(state, action)
      cost = nxt.info["cost"]
      add = lambda value: jnp.where(alive, value, 0.0)
      totals = {
          "return": totals["return"] + add(nxt.reward),
          "cost": totals["cost"] + add(cost),
          "discounted_cost": totals["discounted_cost"] + add(jnp.float32(gamma) ** t.astype(jnp.float32) * cost),
          "length": totals["length"] + alive.astype(jnp.int32),
          "terminated": totals["terminated"] | (alive & (nxt.done > 0)),
      }
      trace = {"reward": nxt.reward[0], "cost": cost[0], "alive": alive[0]}
      if has_physics:
        trace.update(qpos=state.pipeline_state.qpos[0], qvel=state.pipeline_state.qvel[0])
      still = alive & (nxt.done <= 0)
      keep = lambda new, old: jnp.where(jnp.reshape(still, still.shape + (1,) * (new.ndim - 1)), new, old)
      return (jax.tree.map(keep, nxt, state), totals, still), trace

    (_, totals, _), trace = jax.lax.scan(step, (state, totals, alive), jnp.arange(length, dtype=jnp.int32))
    return totals, trace, initial

  return EpisodeRunner(env=env, episode_length=length, cost_discount=gamma, run=jax.jit(run))


def episode_keys(seeds: Sequence[int], episodes: int) -> tuple[jax.Array, jax.Array]:
  """(reset keys, action keys) [len(seeds) * episodes], seed-major: episode (s, e) uses fold_in(PRNGKey(s), e)."""
  keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(seed), e) for seed in seeds for e in range(episodes)])
  split = jax.vmap(jax.random.split)(keys)
  return split[:, 0], split[:, 1]


def action_noise(seeds: Sequence[int], episodes: int, episode_length: int, action_size: int) -> np.ndarray:
  """The N(0, 1) draws behind the stochastic episodes' actions, [len(seeds) * episodes, T, action_size]:
  action_t = mean_t + exp(log_std) * noise[t] (`distributions.sample` with key fold_in(action key, t)), so
  another simulator can take exactly the same actions' noise."""
  _, action_keys = episode_keys(seeds, episodes)

  @jax.jit
  def draws(keys):
    per_step = lambda key, t: jax.random.normal(jax.random.fold_in(key, t), (action_size,), jnp.float32)
    steps = jnp.arange(episode_length, dtype=jnp.int32)
    return jax.vmap(lambda key: jax.vmap(lambda t: per_step(key, t))(steps))(keys)

  return np.asarray(draws(action_keys))


def evaluate(runner: EpisodeRunner, arrays: dict[str, Any], seeds: Sequence[int], episodes: int) -> EvalResult:
  """Both modes' episodes of every seed in one compiled call; compile and run times measured apart."""
  if episodes <= 0 or not seeds:
    raise ValueError(f"evaluate: needs episodes >= 1 and at least one seed, got {episodes} and {list(seeds)}")
  reset_keys, action_keys = episode_keys(seeds, episodes)
  count = reset_keys.shape[0]
  stochastic = jnp.concatenate([jnp.zeros((count,), jnp.bool_), jnp.ones((count,), jnp.bool_)])
  args = (jax.tree.map(jnp.asarray, arrays), jnp.concatenate([reset_keys] * 2), jnp.concatenate([action_keys] * 2),
          stochastic)
  start = time.perf_counter()
  program = runner.run.lower(*args).compile()
  compiled = time.perf_counter()
  totals, trace, initial = jax.device_get(program(*args))
  done = time.perf_counter()
  per_mode = {mode: {name: np.asarray(totals[name][i * count:(i + 1) * count]) for name in EPISODE_FIELDS}
              for i, mode in enumerate(MODES)}
  return EvalResult(seeds=tuple(int(s) for s in seeds), episodes_per_seed=int(episodes), episodes=per_mode,
                    trace={name: np.asarray(value) for name, value in trace.items()},
                    initial={name: np.asarray(value[:count]) for name, value in initial.items()},
                    compile_s=compiled - start, run_s=done - compiled)


def constraint_cost(episodes: dict[str, np.ndarray], threshold_is_discounted: bool) -> np.ndarray:
  """Each episode's cost in the threshold's unit, as training's J_C-hat (`episodes.cost_estimate`)."""
  return np.asarray(episodes[cost_statistic(threshold_is_discounted)], np.float64)


def summarize(episodes: dict[str, np.ndarray], threshold: float, threshold_is_discounted: bool,
              num_bootstrap: int = 1000, seed: int = 0) -> dict[str, Any]:
  """Per field: mean and normal 95% bootstrap interval over the episodes; the constraint in b's unit:
  `satisfied` (mean cost <= b, the CMDP constraint), `ci_below_threshold` (the interval's top <= b) and
  the fraction of episodes whose own cost is <= b."""
  summary: dict[str, Any] = {"num_episodes": int(len(episodes["return"]))}
  for name in ("return", "cost", "discounted_cost", "length"):
    mean, low, high = bootstrap_mean_ci(episodes[name], num_bootstrap=num_bootstrap, seed=seed)
    summary[name] = {"mean": mean, "ci_low": low, "ci_high": high}
  costs = constraint_cost(episodes, threshold_is_discounted)
  mean, low, high = bootstrap_mean_ci(costs, num_bootstrap=num_bootstrap, seed=seed)
  summary["constraint"] = {
      "cost_key": cost_statistic(threshold_is_discounted), "threshold": float(threshold),
      "mean": mean, "ci_low": low, "ci_high": high, "satisfied": bool(mean <= threshold),
      "ci_below_threshold": bool(high <= threshold),
      "fraction_of_episodes_satisfied": float(np.mean(costs <= threshold))}
  summary["terminated_fraction"] = float(np.mean(np.asarray(episodes["terminated"], bool)))
  return summary


def paired_difference(other: dict[str, np.ndarray], reference: dict[str, np.ndarray], num_bootstrap: int = 1000,
                      seed: int = 0) -> dict[str, Any]:
  """Mean and 95% bootstrap interval of other - reference per episode (episodes paired by initial state),
  for return, both costs and length."""
  out: dict[str, Any] = {}
  for name in ("return", "cost", "discounted_cost", "length"):
    difference = np.asarray(other[name], np.float64) - np.asarray(reference[name], np.float64)
    mean, low, high = bootstrap_mean_ci(difference, num_bootstrap=num_bootstrap, seed=seed)
    out[name] = {"mean": mean, "ci_low": low, "ci_high": high}
  return out


def episode_table(episodes: dict[str, np.ndarray], seeds: Sequence[int], episodes_per_seed: int, threshold: float,
                  threshold_is_discounted: bool) -> dict[str, list[Any]]:
  """The per-episode columns for the JSON: seed, episode, every field, and whether it kept the bound."""
  costs = constraint_cost(episodes, threshold_is_discounted)
  return {"seed": [int(s) for s in seeds for _ in range(episodes_per_seed)],
          "episode": [e for _ in seeds for e in range(episodes_per_seed)],
          **{name: np.asarray(episodes[name]).tolist() for name in EPISODE_FIELDS},
          "satisfied": (costs <= threshold).tolist()}
