"""Which env-only rows the results files hold, per card: the task x physics x width matrix of issue #46's
benchmark rows (fresh random actions; 1 / 1,024 / 4,096 / 16,384 envs; both profiles of every task and brax's
anchors), and the rows still owed on each card.

    python -m benchmarks.coverage      # -> benchmarks/coverage.md (a test keeps it current)
    python -m benchmarks.envs --owed   # on a card: measures the cells its results file still lacks

A task needs `gym` and, where its `fast` is another model, `fast` (docs/envs.md). A row counts as today's
`fast` where it records that model (`physics_model`), else by its label: "fast" where the task's `fast` is
not its `gym` (a row labelled before a candidate failed its gate can name a model `fast` no longer means:
halfcheetah-speed's), or the candidate's own name ("candidate2" is walker2d's and ant's `fast`). Rows of
fixed actions (the older ones) are left out: a robot at rest lets the solver stop early (benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
from typing import Any, Iterable

from benchmarks.results_io import RESULTS_DIR
from focops_jax import metadata

WIDTHS = (1, 1024, 4096, 16384)
ANCHORS = ("brax-ant", "brax-hopper")
OUT = os.path.join(os.path.dirname(__file__), "coverage.md")


def device_files(results_dir: str = RESULTS_DIR) -> list[str]:
  """The per-card results files (those with a GPU device), sorted."""
  return [os.path.join(results_dir, name) for name in sorted(os.listdir(results_dir))
          if name.startswith("nvidia-") and name.endswith(".json")]


@functools.cache  # asked per row and per table line; a task's profiles are fixed in this code
def fast_name(env: str) -> str | None:
  """What `fast` is for `env` today: None where it is the `gym` model, else the candidate it resolves to."""
  import envs_mjx

  profiles = type(envs_mjx.make_config(env)).physics_profiles
  if profiles["fast"] == profiles["gym"]:
    return None
  return next(name for name in ("candidate", "candidate2") if profiles[name] == profiles["fast"])


def profile_of(row: dict[str, Any]) -> str | None:
  """"gym", "fast" (today's), or None (a model today's profiles do not need) for an MJX task's row."""
  from focops_jax.outputs import physics_profile

  label = row.get("physics", "gym")
  today_fast = fast_name(row["env"])
  if "physics_model" in row:
    if row["physics_model"] == physics_profile({"env": row["env"], "physics": "gym"}):
      return "gym"
    return "fast" if today_fast and row["physics_model"] == physics_profile(
        {"env": row["env"], "physics": "fast"}) else None
  if label == "gym":
    return "gym"
  return "fast" if today_fast and label in ("fast", today_fast) else None


def cell_of(row: dict[str, Any], tasks: set[str]) -> tuple[str, str] | None:
  """The (env, "gym" / "fast" / "brax") cell an env-only row of an MJX task in `tasks` or of an anchor
  measures; None for other rows and for models today's profiles do not need."""
  if row.get("kind") == "brax_env_only" and row["env"] in ANCHORS:
    return row["env"], "brax"
  if row.get("kind") == "env_only" and row["env"] in tasks:
    profile = profile_of(row)
    return None if profile is None else (row["env"], profile)
  return None


def matrix(rows: Iterable[dict[str, Any]]) -> dict[tuple[str, str], dict[int, float]]:
  """(env, "gym" / "fast" / "brax") -> {num_envs: steps/s} over one file's fresh-action env-only rows."""
  import envs_mjx

  tasks = set(envs_mjx.names())
  cells: dict[tuple[str, str], dict[int, float]] = {}
  for row in rows:
    if row.get("actions") != "fresh" or row.get("num_runs", 1) != 1 or row.get("tag") or row.get("env_overrides"):
      continue
    key = cell_of(row, tasks)
    if key is not None and row["num_envs"] in WIDTHS:
      cells.setdefault(key, {})[row["num_envs"]] = float(row["steps_per_sec"])
  return cells


def needed() -> list[tuple[str, str]]:
  """Every (env, profile) issue #46 asks a row of: each task's gym, its fast where that is another model,
  and the two anchors."""
  import envs_mjx

  out = []
  for env in envs_mjx.names():
    out.append((env, "gym"))
    if fast_name(env) is not None:
      out.append((env, "fast"))
  return out + [(anchor, "brax") for anchor in ANCHORS]


def owed(rows: Iterable[dict[str, Any]]) -> list[tuple[str, str, int]]:
  """(env, "gym" / "fast" / "brax", num_envs) of every cell `rows` (one card's) lacks, in `needed()` order."""
  return missing_cells(matrix(rows))


def missing_cells(cells: dict[tuple[str, str], dict[int, float]]) -> list[tuple[str, str, int]]:
  """`owed` of a `matrix` already built."""
  return [(env, profile, w) for env, profile in needed() for w in WIDTHS if w not in cells.get((env, profile), {})]


def markdown(files: Iterable[str]) -> str:
  lines = ["Env-only rows of the results files, per card (steps/s; fresh random actions, one run; — none yet). "
           "`fast` is listed where it is another model than `gym` (docs/envs.md), with the candidate it is today. "
           "Built by `python -m benchmarks.coverage` from `benchmarks/results/`; compare numbers within one "
           "card's table only, and ratios only between rows of one process (benchmarks/README.md).", ""]
  targets = needed()
  for path in files:
    with open(path) as f:
      doc = json.load(f)
    cells = matrix(doc.get("rows", []))
    missing = missing_cells(cells)
    lines += [f"## {doc['device']} (`{os.path.basename(path)}`)", "",
              "| task | physics | " + " | ".join(f"{w:,} env{'s' if w > 1 else ''}" for w in WIDTHS) + " |",
              "|---|---|" + "---:|" * len(WIDTHS)]
    for env, profile in targets:
      label = f"fast ({fast_name(env)})" if profile == "fast" else profile
      row = cells.get((env, profile), {})
      lines.append(f"| {env} | {label} | " + " | ".join(f"{row[w]:,.0f}" if w in row else "—" for w in WIDTHS) + " |")
    lines += ["", f"{len(missing)} of {len(targets) * len(WIDTHS)} cells owed on this card.", ""]
  return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--out", default=OUT)
  args = parser.parse_args(argv)
  text = markdown(device_files())
  metadata.write_atomic(args.out, text)
  print(text, flush=True)
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
