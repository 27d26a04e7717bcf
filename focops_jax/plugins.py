"""Subcommands of `focops` that live outside the package, found through entry points (no import of theirs).

A distribution registers one in its pyproject.toml under the entry-point group `focops.commands`:

    [project.entry-points."focops.commands"]
    paper = "experiments.paper:main"      # `focops paper STUDY ...` = `python -m experiments.paper STUDY ...`

The target is called as `target(argv, prog="focops NAME")` and returns the exit code. Entry points are
installed metadata: after a change to them, `pip install -e .` must run again before `focops` sees it.
This keeps the package free of imports of experiments/ and benchmarks/ (tests/test_layout.py) while the
project's own studies are still a `focops` subcommand.
"""

from __future__ import annotations

from importlib import metadata
from typing import Callable, Iterable, Sequence

GROUP = "focops.commands"


def commands(builtin: Iterable[str] = ()) -> dict[str, metadata.EntryPoint]:
  """Name -> entry point of every registered subcommand; a built-in name is never shadowed."""
  builtin = set(builtin)
  found: dict[str, metadata.EntryPoint] = {}
  for entry in metadata.entry_points(group=GROUP):
    if entry.name not in builtin:
      found.setdefault(entry.name, entry)
  return found


def run(entry: metadata.EntryPoint, argv: Sequence[str]) -> int:
  command: Callable[..., int] = entry.load()
  return command(list(argv), prog=f"focops {entry.name}")


def describe(entry: metadata.EntryPoint) -> str:
  """A line for `focops --help`: the first sentence of the target's module docstring (loading it: --help only)."""
  try:
    import importlib

    doc = importlib.import_module(entry.module).__doc__ or ""
  except Exception as error:  # a broken plugin still gets its line in the list, and says why
    return f"({entry.value}: cannot be loaded: {error})"
  return first_sentence(doc) or entry.value


def first_sentence(doc: str | None) -> str:
  """A docstring's opening, up to its first colon or full stop: a command's line in `focops --help`."""
  text = " ".join((doc or "").split())
  return text.split(": ")[0].split(". ")[0].rstrip(".")
