"""The FOCOPS paper's eight safe-RL tasks on MuJoCo MJX, behind brax's env API.

    env = envs_mjx.make("hopper-speed")            # wrapped: time limit, episode stats, auto-reset
    raw = envs_mjx.make("hopper-speed", wrap=False) # the bare task: done = termination only
    envs_mjx.names()                                # the registered task names
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Iterable

from envs_mjx import quiet_imports  # noqa: F401  (first: MJX without the notices of its optional parts)
from envs_mjx.base import SafeMjxEnv, TaskConfig
from envs_mjx.registry import TASKS as _REGISTRY, register
from envs_mjx.wrappers import EPISODE_STAT_KEYS, SafeEpisodeWrapper


def names() -> tuple[str, ...]:
  _load_tasks()
  return tuple(sorted(_REGISTRY))


def default_config(name: str) -> TaskConfig:
  return _lookup(name).config_class()


def make_config(name: str, **overrides) -> TaskConfig:
  """The task's default config with `overrides` applied; unknown fields fail listing the valid ones."""
  config_class = _lookup(name).config_class
  valid = tuple(f.name for f in dataclasses.fields(config_class))
  unknown = sorted(set(overrides) - set(valid))
  if unknown:
    raise ValueError(f"unknown override(s) {unknown} for task {name!r}; valid fields: {', '.join(valid)}")
  return config_class(**overrides)


def make(name: str, *, wrap: bool = True, **overrides):
  """Build task `name`; `wrap=True` adds time limit, episode statistics and auto-reset."""
  env_class = _lookup(name)
  config = make_config(name, **overrides)
  env = env_class(config)
  if wrap:
    env = SafeEpisodeWrapper(env, episode_length=config.episode_length, cost_discount=config.cost_discount)
  return env


def did_you_mean(name: str, known: Iterable[str]) -> str:
  """The hint ` (did you mean 'x'?)` for the known name x closest to `name` (case and '-' vs '_' ignored), or ""."""
  normal = {k.lower().replace("-", "_"): k for k in known}
  close = difflib.get_close_matches(str(name).lower().replace("-", "_"), list(normal), n=1)
  return f" (did you mean {normal[close[0]]!r}?)" if close else ""


def _lookup(name: str) -> type[SafeMjxEnv]:
  _load_tasks()
  if name not in _REGISTRY:
    raise ValueError(f"unknown task {name!r}{did_you_mean(name, _REGISTRY)}; "
                     f"valid tasks: {', '.join(sorted(_REGISTRY))}")
  return _REGISTRY[name]


def _load_tasks() -> None:
  # Importing a task module registers it; done lazily so `import envs_mjx` stays cheap.
  from envs_mjx import tasks  # noqa: F401


__all__ = ["EPISODE_STAT_KEYS", "SafeEpisodeWrapper", "SafeMjxEnv", "TaskConfig", "default_config", "did_you_mean",
           "make", "make_config", "names", "register"]
