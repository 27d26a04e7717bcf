"""Grids of traced hyperparameters × seeds: parsing CLI lists, the Cartesian product, stacking for vmap.

JAX is imported where arrays are made, so that the sweep command parses and checks its lists without it."""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any, Mapping, Sequence

import numpy as np

from focops_jax.config import TRACED_FIELDS

SWEEPABLE = tuple(name for name in TRACED_FIELDS if name != "seed")  # a grid's axes: the seeds are its own


def parse_number_list(flag: str, text: str, *, positive: bool = False, nonnegative: bool = False,
                      allow_inf: bool = False) -> tuple[float, ...]:
  """'0.1,0.5,inf' -> (0.1, 0.5, inf), with a message naming the flag for every bad entry."""
  items = [item.strip() for item in str(text).split(",")]
  if not items or any(item == "" for item in items):
    raise ValueError(f"{flag}: expected a comma-separated list of numbers, got {text!r}")
  values = []
  for item in items:
    try:
      value = float(item)
    except ValueError:
      raise ValueError(f"{flag}: {item!r} is not a number (in {text!r})") from None
    if math.isnan(value):
      raise ValueError(f"{flag}: nan is not allowed (in {text!r})")
    if math.isinf(value) and not (allow_inf and value > 0):
      raise ValueError(f"{flag}: {item!r} is not allowed; " + ("only +inf may be infinite" if allow_inf else "values must be finite"))
    if positive and not value > 0:
      raise ValueError(f"{flag}: {item!r} must be > 0")
    if nonnegative and not value >= 0:
      raise ValueError(f"{flag}: {item!r} must be >= 0")
    values.append(value)
  if len(set(values)) != len(values):
    raise ValueError(f"{flag}: duplicate values in {text!r}")
  return tuple(values)


def parse_layout(text: str) -> tuple[int, int]:
  """ "256x8" -> (256 envs, 8 unroll steps): a rollout layout, num_envs x unroll_length."""
  try:
    num_envs, unroll = (int(part) for part in text.lower().split("x"))
  except ValueError:
    raise ValueError(f"expected NUM_ENVSxUNROLL (e.g. 256x8), got {text!r}") from None
  if num_envs < 1 or unroll < 1:
    raise ValueError(f"expected positive sizes, got {text!r}")
  return num_envs, unroll


def parse_seeds(flag: str, text: str) -> tuple[int, ...]:
  """'10' -> seeds 0..9; '3,7,11' -> those seeds."""
  text = str(text).strip()
  try:
    if "," not in text:
      count = int(text)
      if count <= 0:
        raise ValueError
      return tuple(range(count))
    seeds = tuple(int(s) for s in text.split(","))
  except ValueError:
    raise ValueError(f"{flag}: expected a positive count (e.g. 10) or a list of non-negative integers "
                     f"(e.g. 0,1,2), got {text!r}") from None
  if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
    raise ValueError(f"{flag}: seeds must be distinct non-negative integers, got {text!r}")
  return seeds


def cartesian(axes: Mapping[str, Sequence[Any]], seeds: Sequence[int]) -> list[dict[str, Any]]:
  """Every combination of the axes' values, each with every seed; seed varies fastest."""
  names = list(axes)
  points = []
  for values in itertools.product(*(axes[n] for n in names)):
    for seed in seeds:
      points.append({**dict(zip(names, values)), "seed": seed})
  return points


def stack_hparams(base: Any, points: Sequence[Mapping[str, Any]]) -> Any:
  """One HParams pytree with a leading runs axis: `base` with each point's fields replaced."""
  import jax
  import jax.numpy as jnp

  per_run = [base.replace(**{k: jnp.asarray(v, dtype=getattr(base, k).dtype)
                              for k, v in p.items() if k in _field_names(base)}) for p in points]
  return jax.tree.map(lambda *xs: jnp.stack(xs), *per_run)


def _field_names(hparams: Any) -> set[str]:
  return {f.name for f in dataclasses.fields(hparams)}


def pad_to_multiple(points: list[dict[str, Any]], multiple: int) -> tuple[list[dict[str, Any]], int]:
  """Repeat the last point so len is a multiple (for chunks / devices); returns the real count."""
  count = len(points)
  padded = points + [points[-1]] * ((-count) % multiple)
  return padded, count


def chunks(seq: Sequence[Any], size: int) -> list[Sequence[Any]]:
  return [seq[i:i + size] for i in range(0, len(seq), size)]


def run_keys(seeds: Sequence[int]) -> jax.Array:
  import jax
  import jax.numpy as jnp

  return jax.vmap(jax.random.key)(jnp.asarray(np.asarray(seeds, dtype=np.uint32)))
