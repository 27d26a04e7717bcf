"""What the `focops` commands share about their flags: the exit codes, the check of a count, the one format of a
sample budget, and the parse of a command's flags into its dataclass with a one-line error for a bad value.

Light on purpose (no JAX): the commands parse and check their flags before the heavy imports.
"""

from __future__ import annotations

import math
import sys
import typing
from typing import Annotated, Any, Sequence

import tyro
from tyro.constructors import PrimitiveConstructorSpec

EXIT_BAD_INPUT = 2  # argparse's own code: a flag or file was refused before anything was computed
EXIT_NONFINITE = 3  # a run became non-finite (focops_jax/runner.py)


def check_count(flag: str, value: Any, minimum: int) -> None:
  if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
    raise ValueError(f"{flag}: expected an integer >= {minimum}, got {value!r}")


SAMPLES_FORMAT = "a positive whole number, like 1000000 or 1e6"


def parse_samples(flag: str, text: Any) -> int:
  """A sample budget, written either way: 1000000 or 1e6 (`focops train --total-samples`, `focops sweep`)."""
  text = str(text).strip().replace("_", "")
  try:
    value = int(text)
  except ValueError:
    try:
      number = float(text)
    except ValueError:
      raise ValueError(f"{flag}: expected {SAMPLES_FORMAT}, got {text!r}") from None
    value = int(number) if math.isfinite(number) and number.is_integer() else 0
  if value <= 0:
    raise ValueError(f"{flag}: expected {SAMPLES_FORMAT}, got {text!r}")
  return value


_SAMPLES_SPEC = PrimitiveConstructorSpec(
    nargs=1, metavar="N", instance_from_str=lambda args: parse_samples("samples", args[0]),
    is_instance=lambda value: isinstance(value, int) and not isinstance(value, bool),
    str_from_instance=lambda value: [str(value)])
Samples = Annotated[int, _SAMPLES_SPEC]  # the flag type of a sample budget: 1000000 or 1e6


class BadFlag(ValueError):
  """A flag tyro could not parse, as one line naming it (instead of tyro's boxed report)."""


def parse(args_class: type, argv: Sequence[str], prog: str, **tyro_kwargs: Any) -> Any:
  """`tyro.cli(args_class, args=argv)`, with a bad or missing flag value raised as `BadFlag` (one line naming
  the flag). Other parse errors (an unknown flag: tyro suggests the closest) keep tyro's own report."""
  from tyro import _errors  # tyro's parse-error hook: private, stable across the pinned tyro 1.x

  def one_line(event: Any) -> None:
    argument = getattr(event, "argument", None)
    flag = argument.lowered.name_or_flags[-1] if argument is not None else None
    if isinstance(event, _errors.InvalidChoice):
      choices = ", ".join(sorted(c for c in event.choices if c != "None"))
      raise BadFlag(f"{flag}: expected one of {choices}, got {event.value!r}")
    if isinstance(event, _errors.BadValue):
      raise BadFlag(f"{flag}: expected {_expected(argument.field.type_stripped)}"
                    + (f", got {event.offending_value!r}" if event.offending_value is not None else ""))
    if isinstance(event, _errors.InstantiationFailure):
      if argument is None:
        raise BadFlag(event.message.splitlines()[0])
      raise BadFlag(f"{flag}: expected {_expected(argument.field.type_stripped)}, got "
                    f"{' '.join(given_values(argv, argument.lowered.name_or_flags))!r}")

  if hasattr(_errors, "on_parse_error"):
    with _errors.on_parse_error(one_line):
      return tyro.cli(args_class, args=list(argv), prog=prog, **tyro_kwargs)
  return tyro.cli(args_class, args=list(argv), prog=prog, **tyro_kwargs)  # another tyro: its own reports


def _expected(kind: Any) -> str:
  """What a flag of type `kind` takes, in words."""
  args = [a for a in typing.get_args(kind) if a is not type(None)]
  if typing.get_origin(kind) is typing.Union and len(args) == 1:
    return _expected(args[0])
  if typing.get_origin(kind) is Annotated:
    return SAMPLES_FORMAT if _SAMPLES_SPEC in typing.get_args(kind)[1:] else _expected(args[0])
  if typing.get_origin(kind) is tuple:
    return f"one or more {_expected(args[0]).removeprefix('an ').removeprefix('a ')}s"
  if typing.get_origin(kind) is typing.Literal:
    return "one of " + ", ".join(map(str, typing.get_args(kind)))
  return {bool: "True or False", int: "an integer", float: "a number", str: "a value"}.get(
      kind, getattr(kind, "__name__", str(kind)))


def given_values(argv: Sequence[str], names: Sequence[str]) -> list[str]:
  """The tokens that followed flag `names` on the command line (its last use), before tyro parses it."""
  for i in range(len(argv) - 1, -1, -1):
    token = argv[i]
    if token in names:
      values = []
      for value in argv[i + 1:]:
        if value.startswith("--"):
          break
        values.append(value)
      return values
    flag, sep, value = token.partition("=")
    if sep and flag in names:
      return [value]
  return []


def warn(prog: str, message: str) -> None:
  """One line on stderr: something the user gave is not what they may think it is; the command goes on."""
  print(f"{prog}: warning: {message}", file=sys.stderr, flush=True)
