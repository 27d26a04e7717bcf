"""The range rules of `TrainConfig`'s fields (focops_jax/config.py): each is the wording of its error and the
test of a value, and a field names its rule once, in its declaration (`metadata["check"]`)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable


@dataclasses.dataclass(frozen=True)
class Rule:
  requirement: str              # the error's words: "TrainConfig.<field> <requirement>, got <value>"
  ok: Callable[[Any], bool]

  def says(self, requirement: str) -> Rule:
    """The same test, worded for one field (e.g. naming what the field is)."""
    return Rule(requirement, self.ok)


def is_int(value: Any) -> bool:
  return isinstance(value, int) and not isinstance(value, bool)


def real(value: Any) -> bool:
  return isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)


def positive(value: Any) -> bool:
  return real(value) and value > 0.0


def one_of(choices: tuple) -> Rule:
  return Rule(f"must be one of {choices}", lambda value: value in choices)


def or_none(rule: Rule) -> Rule:
  """`rule`, or None (the field's default is resolved later, e.g. from the env)."""
  return Rule(f"must be None or {rule.requirement.removeprefix('must be ')}",
              lambda value: value is None or rule.ok(value))


POSITIVE_INT = Rule("must be a positive int", lambda value: is_int(value) and value > 0)
SIZES = Rule("must be a non-empty tuple of positive ints",
             lambda value: isinstance(value, tuple) and len(value) > 0 and all(is_int(h) and h > 0 for h in value))
BOOL = Rule("must be a bool", lambda value: isinstance(value, bool))
SEED = Rule("must be an int in [0, 2**31)", lambda value: is_int(value) and 0 <= value < 2**31)
POSITIVE = Rule("must be > 0", positive)                                 # inf allowed
FINITE_POSITIVE = Rule("must be finite and > 0", lambda value: positive(value) and math.isfinite(value))
NON_NEGATIVE = Rule("must be >= 0 (inf allowed)", lambda value: real(value) and value >= 0.0)
FINITE_NON_NEGATIVE = Rule("must be finite and >= 0",
                           lambda value: real(value) and math.isfinite(value) and value >= 0.0)
FINITE = Rule("must be finite", lambda value: real(value) and math.isfinite(value))
UNIT = Rule("must be in (0, 1]", lambda value: real(value) and 0.0 < value <= 1.0)          # a discount
CLOSED_UNIT = Rule("must be in [0, 1]", lambda value: real(value) and 0.0 <= value <= 1.0)  # a GAE lambda
OPEN_UNIT = Rule("must be in (0, 1)", lambda value: real(value) and 0.0 < value < 1.0)


def check(ok: bool, field: str, requirement: str, value: Any) -> None:
  if not ok:
    raise ValueError(f"TrainConfig.{field} {requirement}, got {value!r}")


def did_you_mean(name: str, known) -> str:
  """The hint ` (did you mean 'x'?)` for the known name x closest to `name` (case and '-' vs '_' ignored), or "".
  (envs_mjx has the same for its own lookups: it imports nothing of focops_jax.)"""
  import difflib

  normal = {k.lower().replace("-", "_"): k for k in known}
  close = difflib.get_close_matches(str(name).lower().replace("-", "_"), list(normal), n=1)
  return f" (did you mean {normal[close[0]]!r}?)" if close else ""


def unknown_name(field: str, name: str, known) -> str:
  """The error for an unknown env or algo name, with the closest known one (case and hyphen/underscore slips)."""
  known = list(known)
  return f"TrainConfig.{field}: unknown {field} {name!r}{did_you_mean(name, known)}; known: {', '.join(known)}"
