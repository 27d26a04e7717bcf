"""What the `focops` commands share about their flags: the check of a count, the exit code of bad input."""

from __future__ import annotations

from typing import Any

EXIT_BAD_INPUT = 2  # argparse's own code: a flag or file was refused before anything was computed


def check_count(flag: str, value: Any, minimum: int) -> None:
  if not (isinstance(value, int) and not isinstance(value, bool) and value >= minimum):
    raise ValueError(f"{flag}: expected an integer >= {minimum}, got {value!r}")
