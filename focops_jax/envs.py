"""Environment lookup by name: the `envs_mjx` tasks plus extra envs registered at run time (probe envs).

Every env a trainer consumes is *wrapped* (`envs_mjx.wrappers.SafeEpisodeWrapper` contract: done =
termination or time-out, `info["truncation"]`, `info["final_obs"]`, `info["cost"]`, `info["episode_*"]`)
and has `cost_threshold`, `cost_discount`, `threshold_is_discounted`, `observation_size`, `action_size`.
"""

from __future__ import annotations

from typing import Any, Callable

import envs_mjx

from focops_jax import env_names

# name -> factory(**overrides) returning a wrapped env: the probe envs and any registered at run time.
_EXTRA_ENVS: dict[str, Callable[..., Any]] = env_names.EXTRA

REQUIRED_ENV_ATTRS = ("cost_threshold", "cost_discount", "threshold_is_discounted", "observation_size",
                      "action_size")


def register_env(name: str, factory: Callable[..., Any], *, replace: bool = False) -> None:
  """Makes `name` usable in `TrainConfig.env`; `factory(**overrides)` must return a wrapped env."""
  if not replace and name in _EXTRA_ENVS and _EXTRA_ENVS[name] is not factory:
    raise ValueError(f"env {name!r} is registered twice (pass replace=True to redefine it)")
  _EXTRA_ENVS[name] = factory


def _load_probe_envs() -> None:
  # The probe envs (focops_jax/probe_envs.py) join on the first lookup, so that `focops train --env
  # probe-speed` works from the command line; an env registered under the same name first is kept.
  # probe_envs does not import this module: the dependency is one-way.
  global _PROBES_LOADED
  if not _PROBES_LOADED:
    from focops_jax import probe_envs

    for name, factory in probe_envs.PROBES.items():
      _EXTRA_ENVS.setdefault(name, factory)
    _PROBES_LOADED = True


_PROBES_LOADED = False


def env_names() -> tuple[str, ...]:
  _load_probe_envs()
  return tuple(sorted(set(_EXTRA_ENVS) | set(envs_mjx.names())))


def is_known(name: str) -> bool:
  _load_probe_envs()
  return name in _EXTRA_ENVS or name in envs_mjx.names()


def make_env(name: str, physics: str = "gym", cost_mode: str = "paper", **overrides) -> Any:
  """The wrapped env `name` under `physics` (envs_mjx/physics.py) and `cost_mode` (TaskConfig.cost_mode);
  `overrides` go to its config (e.g. `cost_discount`). Extra envs have one model and one cost only: they take
  physics "gym" and cost_mode "paper" and refuse any other."""
  _load_probe_envs()
  if name in _EXTRA_ENVS:
    for field, value in (("physics", physics), ("cost_mode", cost_mode)):
      default = "gym" if field == "physics" else "paper"
      if value != default:
        raise ValueError(f"{field} must be {default!r} for {name!r} (only the MJX tasks have physics profiles and "
                         f"cost modes), got {value!r}")
    return _EXTRA_ENVS[name](**overrides)
  return envs_mjx.make(name, physics=physics, cost_mode=cost_mode, **overrides)


def default_cost_threshold(name: str, cost_mode: str = "paper") -> float:
  """The task's own cost bound b under `cost_mode` (in the unit of its `threshold_is_discounted`), without
  building MJX."""
  _load_probe_envs()
  if name in _EXTRA_ENVS:
    return float(_EXTRA_ENVS[name]().cost_threshold)
  return float(envs_mjx.make_config(name, cost_mode=cost_mode).threshold)


def check_env(env: Any) -> None:
  missing = [attr for attr in REQUIRED_ENV_ATTRS if not hasattr(env, attr)]
  if missing:
    raise TypeError(f"env {type(env).__name__} lacks {missing}; trainers need {REQUIRED_ENV_ATTRS}")
  if not isinstance(env.observation_size, int):
    raise TypeError(f"only flat observations are supported, got observation_size={env.observation_size!r}")
