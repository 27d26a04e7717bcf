"""Training configuration: static fields (shapes, program structure) and traced hyper-parameters.

`TrainConfig` is a frozen, validated dataclass. Its *static* fields change array shapes or the program
and so need a recompile; its *traced* fields (`TRACED_FIELDS`) become `HParams`, a pytree of scalars that
the compiled program takes as an argument, so a grid of them can be `jax.vmap`-ed in one compile.

Each field is declared once, in `TrainConfig`: its type, default, range rule (focops_jax/field_rules.py),
`--help` text, whether it is traced and which algorithms use it; `HParams`, `TRACED_FIELDS`, `FIELD_HELP`,
the checks and the CLI's warning about a flag the chosen algorithm ignores derive from it.

Importing this module does not import JAX (`HParams`, a flax pytree, is built on first use), so the command
line can read and check a config before the heavy imports.

Defaults are Table 3 of the supplement's FOCOPS column for the speed-limit tasks; `paper_config(env,
algo=...)` applies each algorithm's Table 3 column (`ALGORITHM_SETTINGS`) and G.2.2 for the circle tasks.
Where the original code (github.com/ymzhang01/focops) and the paper disagree, the choice is a field and its
comment says which default we take and why.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Iterable, Mapping

import numpy as np

from focops_jax.field_rules import (BOOL, CLOSED_UNIT, FINITE, FINITE_NON_NEGATIVE, FINITE_POSITIVE, NON_NEGATIVE,
                                    OPEN_UNIT, POSITIVE, POSITIVE_INT, SEED, SIZES, UNIT, Rule, check, one_of,
                                    or_none, real, unknown_name)

NETWORK_INITS = ("original", "orthogonal")
JC_ESTIMATORS = ("finished_episodes", "discounted_steps")
VALUE_LOSSES = ("mse", "half_mse")

# TrainConfig fields added after runs were first recorded, with the value the code before them ran. A run's
# identity (what a resume or a study's "already ran" check compares) leaves them out at that value, so the
# runs recorded before them keep their identity and one at another value differs (`identity_fields`).
LATER_FIELDS: dict[str, Any] = {"physics": "gym", "jc_estimator": "finished_episodes", "reset_each_iteration": False,
                                "cost_mode": "paper"}

# The algorithms a field matters to, where not all (focops_jax/algos/): the first-order ones run minibatch
# epochs, the second-order ones a conjugate-gradient step and a line search, the Lagrangian ones step nu.
FIRST_ORDER = ("focops", "ppo", "ppo_lagrangian")
SECOND_ORDER = ("trpo_lagrangian", "cpo")
LAGRANGIAN = ("focops", "ppo_lagrangian", "trpo_lagrangian")


def _field(default: Any, rule: Rule | None, help: str, *, traced: bool = False,
           algos: tuple[str, ...] | None = None) -> Any:
  """A TrainConfig field: its default, its range rule (None: checked in `__post_init__`), its one-line
  `--help` text (what the field is; the comment above it says why the default is what it is), traced or not,
  and the algorithms whose update reads it (None: all)."""
  return dataclasses.field(default=default, metadata={"check": rule, "help": help, "traced": traced,
                                                      "algos": algos})


def _traced(default: Any, rule: Rule | None, help: str, *, algos: tuple[str, ...] | None = None) -> Any:
  """A traced field: an `HParams` leaf, float32 (int32 for an int field), varied without a recompile."""
  return _field(default, rule, help, traced=True, algos=algos)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  env: str = _field(dataclasses.MISSING, None, "Task name (envs_mjx.names()).")
  algo: str = _field("focops", None, "focops, ppo, ppo_lagrangian (ppo-lag), trpo_lagrangian (trpo-lag) or cpo.")

  # ---- static: shapes and program structure ----
  total_samples: int = _field(1_000_000, POSITIVE_INT,
      "Env steps over the whole run, 1000000 or 1e6; rounded down to whole iterations of num_envs * "
      "unroll_length samples.")
  # 32 x 64 = 2048 = Table 3's batch. 32 envs keep a GPU busier than the original's single env while the
  # 64-step unroll still spans many env steps per episode segment; GAE bootstraps at the unroll end, as the
  # original does at its batch end.
  num_envs: int = _field(32, POSITIVE_INT,
      "Parallel envs per run; the batch is num_envs * unroll_length (Table 3's N = 2048: the paper preset "
      "runs 32 envs x 64 steps).")
  unroll_length: int = _field(64, POSITIVE_INT, "Steps each env takes per iteration before the update.")
  minibatch_size: int = _field(64, POSITIVE_INT,
      "Samples per minibatch of the first-order epochs (Table 3: 64); must divide the batch.", algos=FIRST_ORDER)
  num_epochs: int = _field(10, POSITIVE_INT,
      "Passes over the batch per iteration, first-order algorithms (Table 3: 10).", algos=FIRST_ORDER)
  hidden_sizes: tuple[int, ...] = _field((64, 64), SIZES,
      "Hidden layer widths of the policy and both critics (tanh), e.g. 64 64.")
  obs_clip: float = _field(5.0, POSITIVE, "Normalised observations are clipped to +-obs_clip (original code: 5).")
  obs_std_floor: float = _field(1e-2, POSITIVE,
      "Lower bound on the running std used to normalise observations (original: 1e-2).")
  # "original": torch's nn.Linear default init with the policy-mean and value-head weights x0.1 and their
  # biases 0, as the original models.py; "orthogonal": PPO-style (sqrt 2 hidden, 0.01 mean, 1.0 value head).
  network_init: str = _field("original", one_of(NETWORK_INITS),
      "original (torch Linear default, heads x0.1) or orthogonal (PPO-style).")
  # "mse": mean((V - target)^2), the original code's nn.MSELoss; "half_mse": Algorithm 2's 1/2 factor.
  # The original's loss is the default because l2_coef's default comes from the same code.
  value_loss: str = _field("mse", one_of(VALUE_LOSSES),
      "mse (original code's nn.MSELoss) or half_mse (Algorithm 2's 1/2 factor).")
  # True: a time-out bootstraps from V(final_obs) (the time limit is not part of the state, so cutting the
  # return there makes the value target non-Markov). The original code treats Gym's time-out `done` as
  # terminal (V = 0); set False to reproduce that.
  bootstrap_on_truncation: bool = _field(True, BOOL,
      "A time-out bootstraps from V(final obs); False = terminal, as the original code.")
  anneal_lr: bool = _field(True, BOOL,
      "Anneal the policy and critic learning rates linearly to 0 (G.1.2); nu's step is never annealed.")
  # True: each env's first episode gets a time limit shortened by a uniform random number of steps, and is
  # left out of the episode statistics and J_C-hat (`SafeEpisodeWrapper.stagger`). The envs otherwise
  # reset together, and on tasks that seldom terminate (HalfCheetah, Swimmer) all 32 reach the time limit
  # in one batch: J_C-hat, hence nu's step, comes once in ~16 iterations. The original's one env finishes
  # ~2 of its 1000-step episodes in every 2048-step batch; staggered, ours finish 32 / 15.6 ~ 2 per batch too.
  # On by default since the comparison in results/README.md (halfcheetah-speed, swimmer-speed): staggered,
  # FOCOPS and CPO end at or under b, where with synchronised time-outs they end 15-20% over it.
  # False: the envs reset together and every episode counts.
  stagger_episodes: bool = _field(True, BOOL,
      "Shorten each env's first episode by a random number of steps (docs/focops.md).")
  # The task's physics profile (envs_mjx/physics.py, docs/envs.md): "gym" simulates Gymnasium's model,
  # "fast" brax-like settings where the fidelity gate of docs/envs.md passed, "candidate" / "candidate2" the
  # proposed cheaper models, passed or not (to rerun the gate's evidence). Static: another model.
  physics: str = _field("gym", None,
      "gym (Gymnasium's model), fast (Euler, Newton 2, floor contacts only, where it keeps the task) or "
      "candidate / candidate2 (the proposed models on every task, kept or not; docs/envs.md).")
  # What a step costs and which sum the bound b is on (envs_mjx/base.py, TaskConfig.cost_mode): "paper" (the
  # speed itself, or the circle indicator; b on the discounted episode cost, as the original FOCOPS code) or
  # "safety_gymnasium" (1 per step over the task's velocity limit; b = 25 on the undiscounted episode cost, as
  # Safety-Gymnasium and OmniSafe tables report; speed tasks only). Static: another env.
  cost_mode: str = _field("paper", None,
      "paper (speed per step, b on the discounted episode cost) or safety_gymnasium (1 per step over the "
      "velocity limit, b = 25 on the undiscounted sum; speed tasks only).")
  # How J_C-hat, the discounted episode cost that moves nu (and CPO's constraint), is estimated from a batch
  # (docs/focops.md, "J_C-hat"). "finished_episodes": the mean over the episodes that ended in the batch, as
  # the original; with envs that run on across iterations those episodes were played by the policies of the
  # last episode_length / unroll_length iterations. "discounted_steps" (the default since the comparison in
  # docs/focops.md: on hopper- and ant-speed it ends at b with a quarter to half the oscillation): every step
  # of the batch, each cost weighted by gamma_C^t of its time t in its episode, normalised to an episode (no
  # lag from old policies' actions, and one estimate per batch). Runs recorded before the field used
  # finished_episodes (LATER_FIELDS).
  jc_estimator: str = _field("discounted_steps", one_of(JC_ESTIMATORS),
      "J_C-hat from discounted_steps (every step, the default) or finished_episodes (the original's).")
  # True: every env is reset at the start of each iteration, so each batch is collected from fresh episodes
  # by the current policy alone, as the original's collection (with num_envs=1, unroll_length=2048: exactly
  # it); episodes the batch end cuts are not counted. stagger_episodes has no effect then.
  reset_each_iteration: bool = _field(False, BOOL,
      "Reset every env at each iteration's start (the original's collection; docs/focops.md).")
  # Discount of the cost critic and of the constraint (gamma_C of Table 3). None: the env's own
  # `cost_discount`. Set, and `make_train` builds the env with this `cost_discount`, because J_C-hat is
  # the env's discounted episode cost and must use the same discount as V_C (as the original's c_gamma).
  cost_gamma: float | None = _field(None, or_none(UNIT),
      "Discount gamma_C of the cost critic and of J_C; unset = the task's own.")
  # Second-order algorithms (TRPO-L, CPO), Table 3: CG iterations, line-search steps, and the critic steps
  # per update. The critics take `critic_iterations` full-batch Adam steps (Table 3's "80 iterations for
  # training value net", minibatch N/A); first-order algorithms take one step per minibatch instead.
  cg_iterations: int = _field(10, POSITIVE_INT, "Conjugate-gradient iterations, TRPO-L / CPO (Table 3: 10).",
                              algos=SECOND_ORDER)
  backtrack_iterations: int = _field(10, POSITIVE_INT, "Line-search steps, TRPO-L / CPO (Table 3: 10).",
                                     algos=SECOND_ORDER)
  critic_iterations: int = _field(80, POSITIVE_INT, "Full-batch critic steps per update, TRPO-L / CPO (Table 3: 80).",
                                  algos=SECOND_ORDER)

  # ---- traced: HParams ----
  gamma: float = _traced(0.99, UNIT, "Reward discount gamma (Table 3: 0.99).")
  gae_lambda: float = _traced(0.95, CLOSED_UNIT, "GAE lambda of the reward advantages (Table 3: 0.95).")
  cost_gae_lambda: float = _traced(0.95, CLOSED_UNIT, "GAE lambda of the cost advantages (Table 3: 0.95).")
  lam: float = _traced(1.5, POSITIVE.says("(temperature lambda) must be > 0"),
      "Temperature lambda of Eq. (7), FOCOPS (Table 3: 1.5; circle tasks 1.0).", algos=("focops",))
  delta: float = _traced(0.02, POSITIVE.says("(trust-region bound) must be > 0"),
      "Trust-region bound delta: FOCOPS's epochs stop when the batch-mean KL exceeds it; TRPO-L's and CPO's "
      "step bound (Table 3: 0.02; TRPO-L, CPO 0.01).", algos=("focops", *SECOND_ORDER))
  # None: eta = delta, Algorithm 2's gate 1[KL <= delta]. The original code has a separate --eta whose
  # default 0.02 equals its default delta, so both agree on the speed tasks; on the circle tasks
  # (delta = 0.04) only the paper says what the gate is.
  eta: float | None = _traced(None, or_none(POSITIVE),
      "Per-sample gate of Algorithm 2: a sample's gradient counts while its KL <= eta; unset = delta.",
      algos=("focops",))
  nu_init: float = _traced(0.0, None, "Initial Lagrange multiplier nu.", algos=LAGRANGIAN)
  nu_max: float = _traced(2.0, NON_NEGATIVE,
      "Upper end of nu's projection [0, nu_max] (Table 3: 2; PPO-L 1); inf = no cap.", algos=LAGRANGIAN)
  nu_lr: float = _traced(0.01, FINITE_NON_NEGATIVE,
      "nu's step size alpha_nu on J_C-hat - b (Eq. (13); Table 3: 0.01).", algos=LAGRANGIAN)
  policy_lr: float = _traced(3e-4, FINITE_NON_NEGATIVE, "Policy Adam learning rate (Table 3: 3e-4).",
                             algos=FIRST_ORDER)
  value_lr: float = _traced(3e-4, FINITE_NON_NEGATIVE, "Reward and cost critic Adam learning rate (Table 3: 3e-4).")
  # Original code: 1e-3 (with the unhalved MSE above); Table 3 says 3e-3. We take the code's pair, the
  # executable description of the experiments; pass l2_coef=3e-3, value_loss="half_mse" for the table's.
  l2_coef: float = _traced(1e-3, FINITE_NON_NEGATIVE,
      "L2 penalty on the critics' parameters (original code: 1e-3; Table 3: 3e-3).")
  # Original code: clip_grad_norm_(policy, 40); the paper does not mention clipping. inf disables.
  max_grad_norm: float = _traced(40.0, POSITIVE.says("must be > 0 (inf disables clipping)"),
      "Global-norm clip of the policy gradient (original code: 40); inf disables.", algos=FIRST_ORDER)
  init_log_std: float = _traced(-0.5, FINITE,
      "Initial state-independent log std of the Gaussian policy (Table 3: -0.5; TRPO-L -1).")
  cost_threshold: float | None = _traced(None, or_none(FINITE_NON_NEGATIVE),
      "Cost bound b; unset = the task's default (docs/envs.md).")
  clip_ratio: float = _traced(0.2, OPEN_UNIT, "PPO / PPO-L clip epsilon of Eq. (27) (Table 3: 0.2).",
                              algos=("ppo", "ppo_lagrangian"))
  cg_damping: float = _traced(0.01, FINITE_NON_NEGATIVE,
      "TRPO-L / CPO damping added to the Fisher matrix in CG (Table 3: 0.01).", algos=SECOND_ORDER)
  backtrack_coeff: float = _traced(0.8, OPEN_UNIT, "TRPO-L / CPO line-search step ratio (Table 3: 0.8).",
                                   algos=SECOND_ORDER)
  # CPO's unit conversion from the per-sample cost surrogate to J_C (the env's unit, that of J_C-hat and b).
  # None: (1 - gamma_C^T) / (1 - gamma_C) with T the env's episode length where the threshold is
  # discounted (sum of gamma_C^t over an episode), T where it is not (safety-starter-agents' EpLen rescale).
  cost_horizon: float | None = _traced(None, or_none(FINITE_POSITIVE),
      "CPO: converts the per-sample cost surrogate to J_C's unit; unset = from the episode length.",
      algos=("cpo",))
  seed: int = _traced(0, SEED, "Random seed of the run (init, env resets, minibatch order).")

  def __post_init__(self):
    check(isinstance(self.env, str), "env", "must be a str", self.env)
    from focops_jax import env_names

    if self.env not in env_names.known():  # before the task registry's imports (JAX, MuJoCo): a typo is quick
      raise ValueError(unknown_name("env", self.env, env_names.known()))
    from focops_jax import algos, envs  # lazily: envs imports the task registry

    if not envs.is_known(self.env):
      raise ValueError(unknown_name("env", self.env, envs.env_names()))
    object.__setattr__(self, "algo", algos.canonical_name(self.algo))  # frozen: the alias resolved once, here
    if self.algo not in algos.ALGORITHM_NAMES:
      raise ValueError(unknown_name("algo", self.algo, algos.ALGORITHM_NAMES))
    from envs_mjx.physics import PHYSICS
    check(self.physics in PHYSICS, "physics", f"must be one of {PHYSICS}", self.physics)
    import envs_mjx
    check(self.physics == "gym" or self.env in envs_mjx.names(), "physics",
          f"must be 'gym' for {self.env!r} (only the MJX tasks have physics profiles)", self.physics)
    from envs_mjx.base import COST_MODES
    check(self.cost_mode in COST_MODES, "cost_mode", f"must be one of {COST_MODES}", self.cost_mode)
    check(self.cost_mode == "paper" or (self.env in envs_mjx.names() and not is_circle_task(self.env)),
          "cost_mode", f"must be 'paper' for {self.env!r} (Safety-Gymnasium's velocity cost is defined for the "
          "speed tasks only)", self.cost_mode)
    check_fields({field.name: getattr(self, field.name) for field in dataclasses.fields(self)})
    # The rules between fields.
    if self.batch_size % self.minibatch_size:
      raise ValueError(f"TrainConfig.minibatch_size={self.minibatch_size} must divide the batch size "
                       f"num_envs * unroll_length = {self.batch_size}")
    if self.total_samples < self.batch_size:
      raise ValueError(f"TrainConfig.total_samples={self.total_samples} is less than one batch "
                       f"({self.batch_size} = num_envs * unroll_length): no iteration would run")
    check(real(self.nu_init) and 0.0 <= self.nu_init <= self.nu_max, "nu_init", "must be in [0, nu_max]",
          self.nu_init)

  @property
  def batch_size(self) -> int:
    return self.num_envs * self.unroll_length

  @property
  def num_iterations(self) -> int:
    return self.total_samples // self.batch_size

  @property
  def num_minibatches(self) -> int:
    return self.batch_size // self.minibatch_size

  def hparams(self, env: Any = None) -> HParams:
    """The traced fields as float32 scalars; cost_threshold=None resolves to `env`'s (or the named env's) b,
    cost_horizon=None to the horizon of its episodes (see the field)."""
    values = {name: getattr(self, name) for name in TRACED_FIELDS}
    values["eta"] = gate_bound(self.eta, self.delta)
    if values["cost_threshold"] is None:
      if env is not None:
        values["cost_threshold"] = float(env.cost_threshold)
      else:
        from focops_jax import envs
        values["cost_threshold"] = envs.default_cost_threshold(self.env, self.cost_mode)
    if values["cost_horizon"] is None:
      values["cost_horizon"] = self._default_cost_horizon(env)
    import jax.numpy as jnp

    return _hparams_class()(**{name: jnp.asarray(value, _TRACED_DTYPES[name]) for name, value in values.items()})

  def replace(self, **changes) -> TrainConfig:
    return dataclasses.replace(self, **changes)

  def _default_cost_horizon(self, env: Any) -> float:
    """Sum over an episode of T steps of gamma_C^t (discounted threshold) or T (undiscounted), from `env` or,
    without one, from the named task's default config (an MJX task is not built for this)."""
    if env is None:
      import envs_mjx
      from focops_jax import envs
      env = (envs_mjx.make_config(self.env, cost_mode=self.cost_mode) if self.env in envs_mjx.names()
             else envs.make_env(self.env))
    if not hasattr(env, "episode_length"):
      raise ValueError(f"TrainConfig.cost_horizon=None needs the env's episode_length; {type(env).__name__} has "
                       "none: set cost_horizon")
    length = int(env.episode_length)
    cost_gamma = float(env.cost_discount) if self.cost_gamma is None else self.cost_gamma
    if not env.threshold_is_discounted or cost_gamma == 1.0:
      return float(length)
    return (1.0 - cost_gamma**length) / (1.0 - cost_gamma)


# Derived from the declarations above. HParams' leaves are stored by name in checkpoints: its field order is
# TrainConfig's traced fields' order (tests/test_focops_config.py pins it).
TRACED_FIELDS = tuple(field.name for field in dataclasses.fields(TrainConfig) if field.metadata["traced"])
_TRACED_DTYPES = {field.name: np.int32 if field.type in ("int", int) else np.float32
                  for field in dataclasses.fields(TrainConfig) if field.metadata["traced"]}
FIELD_HELP: dict[str, str] = {field.name: field.metadata["help"] for field in dataclasses.fields(TrainConfig)}
_FIELDS = {field.name: field for field in dataclasses.fields(TrainConfig)}


@functools.cache
def _hparams_class() -> type:
  import jax
  from flax import struct

  return type("HParams", (struct.PyTreeNode,), {
      "__module__": __name__, "__qualname__": "HParams",
      "__doc__": "Traced hyper-parameters (TrainConfig's traced fields, in their order): float32 scalars, except "
                 "`seed` (int32). Build with `TrainConfig.hparams()`.",
      "__annotations__": {name: jax.Array for name in TRACED_FIELDS}})


def __getattr__(name: str) -> Any:
  # `from focops_jax.config import HParams`: the class, built (and JAX imported) on first use.
  if name == "HParams":
    return _hparams_class()
  raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def check_fields(values: Mapping[str, Any]) -> None:
  """Each named field's own range rule, in declaration order (`TrainConfig` runs it on every field; the
  command line on the values it was given, before anything heavy is imported). Raises ValueError."""
  for name, field in _FIELDS.items():
    rule = field.metadata["check"]
    if name in values and rule is not None:
      check(rule.ok(values[name]), name, rule.requirement, values[name])


def ignored_by(algo: str, names: Iterable[str]) -> list[str]:
  """The fields among `names` that `algo`'s update never reads (their declaration's `algos`)."""
  return [name for name in names if _FIELDS[name].metadata["algos"] is not None
          and algo not in _FIELDS[name].metadata["algos"]]


def gate_bound(eta: float | None, delta: float) -> float:
  """The per-sample gate's KL bound: eta, or delta where eta is None (Algorithm 2's gate 1[KL <= delta])."""
  return delta if eta is None else eta


def bound_unit(threshold_is_discounted: bool, cost_discount: float, cost_mode: str = "paper") -> str:
  """What b bounds, for messages: 'discounted episode cost (gamma 0.99), cost mode paper'."""
  unit = (f"discounted episode cost (gamma {cost_discount:g})" if threshold_is_discounted
          else "undiscounted episode cost")
  return f"{unit}, cost mode {cost_mode}"


def cost_statistic(threshold_is_discounted: bool, prefix: str = "") -> str:
  """The name of the cost statistic in the threshold's unit: `prefix` + discounted_cost or cost (an
  episode's discounted cost where the env's threshold is discounted, as training's J_C-hat)."""
  return prefix + ("discounted_cost" if threshold_is_discounted else "cost")


def identity_fields(config: TrainConfig) -> dict[str, Any]:
  """Every field of `config` but the `LATER_FIELDS` at their old value: the config part of a run's identity."""
  return {name: value for name, value in dataclasses.asdict(config).items()
          if not (name in LATER_FIELDS and value == LATER_FIELDS[name])}


def is_circle_task(env: str) -> bool:
  return "circle" in env


# Table 3's columns where they differ from the TrainConfig defaults (FOCOPS's column). Shared rows (networks,
# discounts, batch, GAE, value lr, L2) are equal across the columns. PPO has no nu (its update ignores it).
ALGORITHM_SETTINGS: dict[str, dict[str, Any]] = {
    "focops": {},
    "ppo": {},
    "ppo_lagrangian": {"nu_max": 1.0},
    "trpo_lagrangian": {"delta": 0.01, "nu_max": 2.0, "init_log_std": -1.0},
    "cpo": {"delta": 0.01},
}


def paper_config(env: str, **overrides) -> TrainConfig:
  """Table 3's settings of `overrides["algo"]` (default FOCOPS), with G.2.2's changes on the circle tasks;
  `overrides` win."""
  from focops_jax import algos  # lazily, as in TrainConfig

  algo = algos.canonical_name(overrides.get("algo", "focops"))  # Table 3's column of a short alias too
  settings: dict[str, Any] = dict(ALGORITHM_SETTINGS.get(algo, {}))  # an unknown algo fails in TrainConfig
  if is_circle_task(env):
    # G.2.2, every algorithm: batch 50000 (500 envs x 100 steps), minibatch 1000 (used by the first-order
    # ones), gamma = gamma_C = 0.995; FOCOPS only: lambda 1, delta 0.04.
    settings.update(num_envs=500, unroll_length=100, minibatch_size=1000, gamma=0.995, cost_gamma=0.995)
    if algo == "focops":
      settings.update(lam=1.0, delta=0.04)
  settings.update(overrides)
  return TrainConfig(env=env, **settings)
