"""The training program: init, one iteration (rollout -> batch -> update), and the loops over iterations.

    trainer = make_train(cfg)                  # or make_train(cfg, env=<any wrapped env>)
    hp = cfg.hparams()                         # or trainer.hparams(): resolves b from trainer.env
    state = trainer.init(key, hp)
    state, metrics = trainer.run(state, hp, num_iterations)   # static count; compiled once per count
    state, metrics = trainer.train(key, hp)    # init + all cfg.num_iterations in one compiled program
    actions = trainer.act(state, obs, key, deterministic=False)
    arrays = trainer.policy_params(state)  # what acting needs, for saving: policy params + normaliser

`key=None` in `init`/`train` derives the run's key from `hp.seed` (so a grid over seeds vmaps `hp` alone).
All four are `jax.jit`-ed pure functions and compose with `jax.jit(...).lower`, `jax.vmap` over `hp`.
`metrics` is a dict of arrays whose leading axis is the iteration (see `METRIC_NAMES`); it stays on device.

Non-finite guard (inside the program): after each iteration the new state and metrics are checked for
NaN/Inf (`NONFINITE_QUANTITIES`). A run that fails is frozen at its last finite state: `state.guard` records
what failed and in which iteration, every later iteration leaves the state as it is, and its metrics are
NaN (ints 0, `samples` stays) with `metrics["nonfinite"]` set. Under `vmap` each run is guarded on its own.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import chex
import jax
import jax.numpy as jnp

from focops_jax import algos, distributions, envs, episodes, names, normalization, optim, rollout
from focops_jax.algos.base import ConstraintEstimate
from focops_jax.batch import make_batch
from focops_jax.config import HParams, TrainConfig
from focops_jax.networks import Networks
from focops_jax.state import AgentState, Guard, TrainState

METRIC_NAMES = (
    "samples",                  # env steps so far, this iteration's included (int32)
    "episodes_finished",        # episodes that ended (termination or time-out) in this iteration's batch
    names.RETURN_ITER_MEAN,     # means over those episodes; NaN where none ended (focops_jax/names.py)
    names.COST_UNDISCOUNTED_ITER_MEAN,
    names.COST_DISCOUNTED_ITER_MEAN,
    names.LENGTH_ITER_MEAN,
    "jc_hat",                   # J_C-hat given to the nu step (NaN where none ended: nu kept)
    "nu",                       # after this iteration's step
    "kl",                       # batch-mean KL(pi_theta || pi_theta_k) after the last epoch performed
    "epochs",                   # epochs performed (< num_epochs where the KL early stop fired)
    "policy_loss",              # means over the minibatch steps performed
    "value_loss",               # mean squared error of V (no L2 term), before each step
    "cost_value_loss",
    "gate_fraction",            # fraction of samples with KL <= eta, i.e. with a policy gradient
    "policy_grad_norm",         # before clipping
    "policy_lr",
    "value_lr",
    "step_reward",              # mean reward and cost per env step of the batch
    "step_cost",
    "nonfinite",                # int32 bit mask of NONFINITE_QUANTITIES (sticky); 0 while the run is healthy
)

# What the guard checks after each iteration; bit i of the mask is quantity i.
NONFINITE_QUANTITIES = (
    "observations",  # the envs' current observations or the running observation statistics
    "reward_cost",   # the batch's mean reward or cost
    "loss",          # any metric named *_loss (policy, value, cost value)
    "params",        # network parameters and optimiser states
    "nu",            # the Lagrange multiplier
)


def nonfinite_quantities(mask: int) -> list[str]:
  """The names of the bits set in a `nonfinite` mask."""
  return [name for bit, name in enumerate(NONFINITE_QUANTITIES) if int(mask) & (1 << bit)]


def _any_nonfinite(tree: Any) -> jax.Array:
  leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
  if not leaves:
    return jnp.zeros((), jnp.bool_)
  return jnp.logical_not(jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves])))


def nonfinite_mask(state: TrainState, metrics: dict[str, jax.Array]) -> jax.Array:
  """Bit mask (int32) of the NONFINITE_QUANTITIES that are NaN/Inf in an iteration's new state and metrics."""
  agent = state.agent
  checks = {
      "observations": _any_nonfinite((state.env_state.obs, state.obs_stats)),
      "reward_cost": _any_nonfinite((metrics["step_reward"], metrics["step_cost"])),
      "loss": _any_nonfinite([value for name, value in metrics.items() if name.endswith("_loss")]),
      "params": _any_nonfinite([getattr(agent, f.name) for f in dataclasses.fields(agent) if f.name != "nu"]),
      "nu": _any_nonfinite(agent.nu),
  }
  return sum(jnp.where(checks[name], jnp.int32(1 << bit), jnp.int32(0))
             for bit, name in enumerate(NONFINITE_QUANTITIES))


@dataclasses.dataclass(frozen=True)
class Trainer:
  config: TrainConfig
  env: Any
  networks: Networks
  init: Callable[[jax.Array | None, HParams], TrainState]
  run: Callable[[TrainState, HParams, int], tuple[TrainState, dict[str, jax.Array]]]
  train: Callable[[jax.Array | None, HParams], tuple[TrainState, dict[str, jax.Array]]]
  act: Callable[..., jax.Array]

  def hparams(self) -> HParams:
    """`config.hparams()` with cost_threshold=None resolved from this trainer's env."""
    return self.config.hparams(self.env)

  def policy_params(self, state: TrainState) -> dict[str, Any]:
    """Everything the policy needs to act, as arrays: {"policy": flax params, "obs_mean", "obs_std"}.

    mean_action = policy.apply(params["policy"], clip((obs - obs_mean) / obs_std, -obs_clip, obs_clip))[0]
    """
    return {"policy": state.agent.policy_params, "obs_mean": normalization.mean(state.obs_stats),
            "obs_std": normalization.std(state.obs_stats, self.config.obs_std_floor)}


def make_train(cfg: TrainConfig, env: Any = None) -> Trainer:
  if env is None:
    overrides = {} if cfg.cost_gamma is None else {"cost_discount": cfg.cost_gamma}
    env = envs.make_env(cfg.env, physics=cfg.physics, cost_mode=cfg.cost_mode, **overrides)
  envs.check_env(env)
  cost_gamma = float(env.cost_discount)
  if cfg.cost_gamma is not None and abs(cfg.cost_gamma - cost_gamma) > 1e-12:
    raise ValueError(f"TrainConfig.cost_gamma={cfg.cost_gamma} differs from the env's cost_discount="
                     f"{cost_gamma}, which its discounted episode cost (J_C-hat) uses; build the env with "
                     f"cost_discount={cfg.cost_gamma} or leave cost_gamma None")
  threshold_is_discounted = bool(env.threshold_is_discounted)
  networks = Networks(obs_size=int(env.observation_size), action_size=int(env.action_size),
                      hidden_sizes=tuple(cfg.hidden_sizes), init_scheme=cfg.network_init)
  update = algos.make_update(cfg, networks)
  num_iterations = cfg.num_iterations
  normalize = lambda stats, obs: normalization.normalize(stats, obs, cfg.obs_clip, cfg.obs_std_floor)
  stagger = cfg.stagger_episodes and not cfg.reset_each_iteration  # resets each iteration start all envs at t = 0
  # J_C-hat's discount: gamma_C where the bound is on the discounted cost, else 1 (jc_estimator discounted_steps)
  estimate_gamma = cost_gamma if threshold_is_discounted else 1.0
  episode_length = getattr(env, "episode_length", None)
  if cfg.jc_estimator == "discounted_steps" and episode_length is None:
    raise ValueError(f"jc_estimator='discounted_steps' needs the env's episode_length; {type(env).__name__} has none")

  def init(key: jax.Array | None, hp: HParams) -> TrainState:
    key = jax.random.PRNGKey(hp.seed) if key is None else key
    net_key, env_key, loop_key = jax.random.split(key, 3)
    policy_params, value_params, cost_value_params = networks.init_params(net_key, hp.init_log_std)
    agent = AgentState(
        policy_params=policy_params, value_params=value_params, cost_value_params=cost_value_params,
        policy_opt_state=optim.adam_init(policy_params), value_opt_state=optim.adam_init(value_params),
        cost_value_opt_state=optim.adam_init(cost_value_params), nu=jnp.asarray(hp.nu_init, jnp.float32))
    return TrainState(agent=agent, obs_stats=normalization.init(networks.obs_size),
                      env_state=rollout.reset(env, env_key, cfg.num_envs, stagger=stagger), key=loop_key,
                      iteration=jnp.zeros((), jnp.int32),
                      guard=Guard(nonfinite=jnp.zeros((), jnp.int32), failed_iteration=jnp.zeros((), jnp.int32)),
                      discounted_length=episodes.discounted_length(jnp.float32(episode_length or 0), estimate_gamma))

  def iteration(state: TrainState, hp: HParams) -> tuple[TrainState, dict[str, jax.Array]]:
    key, rollout_key, update_key = jax.random.split(state.key, 3)
    env_state = state.env_state
    if cfg.reset_each_iteration:  # the original's collection: fresh episodes of the current policy only
      env_state = rollout.reset(env, jax.random.fold_in(rollout_key, 1), cfg.num_envs)

    def sample_actions(obs, action_key):
      means, log_stds = networks.policy_apply(state.agent.policy_params, normalize(state.obs_stats, obs))
      return distributions.sample(action_key, means, log_stds)

    env_state, transitions = rollout.collect(env, sample_actions, env_state, rollout_key, cfg.unroll_length)
    chex.assert_shape(transitions.reward, (cfg.unroll_length, cfg.num_envs))
    summary = episodes.summarize(transitions)
    discounted_length = state.discounted_length
    if cfg.jc_estimator == "discounted_steps":
      cost_estimate, discounted_length = episodes.discounted_steps_estimate(transitions, estimate_gamma,
                                                                            state.discounted_length)
      constraint = ConstraintEstimate(cost_estimate=cost_estimate, known=jnp.ones((), jnp.bool_))
    else:
      constraint = ConstraintEstimate(cost_estimate=episodes.cost_estimate(summary, threshold_is_discounted),
                                      known=summary.episodes_finished > 0)
    # One iteration sees one normalisation: the statistics the rollout acted under.
    batch = make_batch(networks, state.agent, transitions, state.obs_stats, obs_clip=cfg.obs_clip,
                       obs_std_floor=cfg.obs_std_floor, gamma=hp.gamma, gae_lambda=hp.gae_lambda,
                       cost_gamma=cost_gamma, cost_gae_lambda=hp.cost_gae_lambda,
                       bootstrap_on_truncation=cfg.bootstrap_on_truncation)
    lr_scale = optim.linear_anneal(state.iteration, num_iterations) if cfg.anneal_lr else jnp.float32(1.0)
    agent, update_metrics = update(state.agent, batch, constraint, hp, lr_scale, update_key)

    next_state = state.replace(agent=agent, obs_stats=normalization.update(state.obs_stats, transitions.obs),
                               env_state=env_state, key=key, iteration=state.iteration + 1,
                               discounted_length=discounted_length)
    metrics = {
        "samples": (state.iteration + 1) * cfg.batch_size,
        "episodes_finished": summary.episodes_finished,
        names.RETURN_ITER_MEAN: summary.episode_return,
        names.COST_UNDISCOUNTED_ITER_MEAN: summary.episode_cost,
        names.COST_DISCOUNTED_ITER_MEAN: summary.episode_discounted_cost,
        names.LENGTH_ITER_MEAN: summary.episode_length,
        "jc_hat": constraint.cost_estimate,
        "step_reward": jnp.mean(transitions.reward),
        "step_cost": jnp.mean(transitions.cost),
        **update_metrics,
    }
    return next_state, metrics

  def guarded_iteration(state: TrainState, hp: HParams) -> tuple[TrainState, dict[str, jax.Array]]:
    next_state, metrics = iteration(state, hp)
    found = nonfinite_mask(next_state, metrics)
    healthy = state.guard.nonfinite == 0
    advance = healthy & (found == 0)
    guard = Guard(nonfinite=jnp.where(healthy, found, state.guard.nonfinite),
                  failed_iteration=jnp.where(healthy & (found != 0), state.iteration + 1,
                                             state.guard.failed_iteration))
    # A select, not a cond: under vmap a cond becomes one anyway, and a healthy run's state passes unchanged.
    kept = jax.tree.map(lambda new, old: jnp.where(advance, new, old), next_state, state).replace(guard=guard)

    def frozen(name: str, value: jax.Array) -> jax.Array:
      if name == "samples":
        return state.iteration * cfg.batch_size
      return jnp.full_like(value, jnp.nan) if jnp.issubdtype(value.dtype, jnp.inexact) else jnp.zeros_like(value)

    metrics = {name: jnp.where(advance, value, frozen(name, value)) for name, value in metrics.items()}
    metrics["nonfinite"] = guard.nonfinite
    return kept, metrics

  def run_loop(state: TrainState, hp: HParams, length: int):
    return jax.lax.scan(lambda s, _: guarded_iteration(s, hp), state, None, length=length)

  def run(state: TrainState, hp: HParams, num_iterations: int):
    return run_loop(state, hp, num_iterations)

  def train(key: jax.Array | None, hp: HParams):
    return run_loop(init(key, hp), hp, num_iterations)

  def act(state: TrainState, obs: jax.Array, key: jax.Array | None = None, deterministic: bool = False):
    """Actions for raw observations [..., obs_size]: the mean if `deterministic`, else a sample (needs key)."""
    means, log_stds = networks.policy_apply(state.agent.policy_params, normalize(state.obs_stats, obs))
    if deterministic:
      return means
    if key is None:
      raise ValueError("act needs a key unless deterministic=True")
    return distributions.sample(key, means, log_stds)

  return Trainer(config=cfg, env=env, networks=networks, init=jax.jit(init),
                 run=jax.jit(run, static_argnames="num_iterations"), train=jax.jit(train),
                 act=jax.jit(act, static_argnames="deterministic"))
