"""Every env name, known without importing JAX, MuJoCo or brax, so that a mistyped `--env` is refused at once.

The MJX task and probe names are written out here (tests/test_cli_ux.py checks them against envs_mjx's
registry and probe_envs.PROBES); envs registered at run time (`focops_jax.envs.register_env`) are kept in
`EXTRA`, which `focops_jax.envs` uses as its own table.
"""

from __future__ import annotations

from typing import Any, Callable

MJX_TASKS = ("ant-circle", "ant-speed", "halfcheetah-speed", "hopper-speed", "humanoid-circle", "humanoid-speed",
             "swimmer-speed", "walker2d-speed")
PROBES = ("probe-constant", "probe-constant-timeout", "probe-countdown", "probe-speed")

# name -> factory(**overrides) returning a wrapped env: the probe envs (on first lookup) and any registered.
EXTRA: dict[str, Callable[..., Any]] = {}


def known() -> tuple[str, ...]:
  return tuple(sorted(set(MJX_TASKS) | set(PROBES) | set(EXTRA)))
