"""Task name -> env class, filled by `@register(name)` in each task module. A module of its own so that the
task modules import it, not the package that loads them (`envs_mjx.names()` / `make` import the tasks)."""

from __future__ import annotations

from typing import Callable

from envs_mjx.base import SafeMjxEnv

TASKS: dict[str, type[SafeMjxEnv]] = {}


def register(name: str) -> Callable[[type[SafeMjxEnv]], type[SafeMjxEnv]]:
  def add(env_class: type[SafeMjxEnv]) -> type[SafeMjxEnv]:
    if name in TASKS:
      raise ValueError(f"task {name!r} is registered twice")
    TASKS[name] = env_class
    return env_class

  return add
