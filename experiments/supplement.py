"""Where the supplement stands at the paper's protocol: which study has run on which task, where, on what
physics and in how much wall time, and the headline of Tables 5-8 beside the paper's.

    python -m experiments.supplement results        # -> results/supplement.md, .json, .png

Reads every study root under the folder (`<root>/sweeps/*/sweep.json` and the tables built there); nothing is
rerun. A (study, task) cell counts as done when every sweep it needs finished in one root at the paper's
protocol (10 seeds, 10^6 samples a run, the paper's whole grid; 10^7 on the circle tasks, studies.default_samples,
as the paper states none for them) on a model its physics profile still names
today: a sweep whose recorded `physics_profile` differs from what that profile means in this code (a `fast`
candidate that later failed the fidelity gate) is "superseded", not done. A Table 4 cell also needs
table4.json to hold a row of every algorithm built from its sweep (a "not run" row, or none, means the table
was built before that sweep finished). supplement.png sets every grid point of Tables 5-8's done cells against
the paper's number (return and cost over unconstrained PPO's), and supplement.md counts how many of our intervals
hold the paper's value. The README's results section embeds supplement.md (a test keeps both true).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Any, Sequence

from experiments import studies
from experiments.studies import CIRCLE_TASKS, SENSITIVITY, SPEED_TASKS, SweepSpec
from experiments.sweep_results import read_json
from focops_jax import metadata, outputs

PROTOCOL_SEEDS = 10
STUDY_LABELS = {"thresholds": "App. E thresholds (PPO)", "figure1": "Figure 1 (4 constrained algorithms)",
                "table4": "Table 4", "figure3": "Figure 3", "table5": "Table 5 (FOCOPS, λ)",
                "table6": "Table 6 (FOCOPS, ν_max)", "table7": "Table 7 (PPO-L, ν_max)",
                "table8": "Table 8 (TRPO-L, ν_max)"}
AXIS_LABELS = {"lam": "λ", "nu_max": "ν_max"}
TASKS = SPEED_TASKS + CIRCLE_TASKS


def study_tasks(study: str) -> tuple[str, ...]:
  """The tasks the paper runs `study` on: the eight for Figure 1 and Table 4, the six robots otherwise."""
  return TASKS if study in ("figure1", "table4") else SPEED_TASKS


def study_sweeps(study: str, task: str) -> list[SweepSpec]:
  """The sweeps of `study` on `task` whose runs the cell reports (the PPO normaliser belongs to App. E)."""
  if study == "thresholds":
    return studies.thresholds_specs([task])
  if study in ("figure1", "table4"):
    return studies.figure1_specs([task])
  if study == "figure3":
    return [SweepSpec(task, "focops", "calibrated")]
  return studies.sensitivity_specs(study, [task])[:1]


@dataclasses.dataclass(frozen=True)
class Cell:
  study: str
  task: str
  status: str            # "done", "partial" (a smaller protocol), "superseded" (physics changed since), "missing"
  root: str | None = None
  physics: str = ""
  seeds: int = 0
  sweeps: tuple[str, ...] = ()
  sweep_walls: tuple[float, ...] = ()  # per sweep, every segment of a resumed one
  sweep_devices: tuple[str, ...] = ()  # per sweep, the device it ran on
  samples: int = 0                     # per run, the least of the cell's sweeps

  @property
  def wall_s(self) -> float:
    return sum(self.sweep_walls)

  @property
  def devices(self) -> list[str]:
    return sorted(set(self.sweep_devices))

  @property
  def device(self) -> str:
    return " + ".join(self.devices)

  @property
  def where(self) -> str:
    """E.g. "H100, fast"; a cell whose sweeps ran on several devices names each ("CPU + H200, fast")."""
    return f"{' + '.join(dict.fromkeys(_short_device(name) for name in self.devices))}, {self.physics}"

  def text(self) -> str:
    if self.status == "missing":
      return "—"
    if self.status == "done":
      return f"✓ {self.where}, {self.wall_s:,.0f} s"
    if self.status == "superseded":
      return f"superseded physics ({self.where})"
    budget = "" if self.samples >= studies.default_samples(self.task) else f", {_samples_text(self.samples)} samples"
    return f"{self.seeds} seeds{budget} ({self.where})"


def _samples_text(samples: int) -> str:
  """10**6 -> "10⁶"; other counts with thousands separators."""
  power = len(str(samples)) - 1
  if samples == 10 ** power:
    return "10" + str(power).translate(str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹"))
  return f"{samples:,}"


def _short_device(name: str) -> str:
  """"NVIDIA H100 80GB HBM3" -> "H100", "CPU AMD EPYC (2 cores)" -> "CPU"."""
  for card in ("H100", "H200", "A100"):
    if card in name:
      return card
  return "CPU" if name.startswith("CPU") else name


def _physics_current(manifest: dict[str, Any]) -> bool:
  """Whether the model the sweep trained on is what its profile names today (gym's never changed)."""
  recorded = manifest.get("physics_profile")
  if not recorded or recorded.get("name", "gym") == "gym":
    return True
  today = outputs.physics_profile({"env": manifest["config"]["env"], "physics": recorded["name"]}) or {}
  return all(today.get(key) == value for key, value in recorded.items() if key in today)


def _full_protocol(study: str, manifest: dict[str, Any]) -> bool:
  config = manifest["config"]
  if (len(manifest.get("seeds", ())) < PROTOCOL_SEEDS
      or config["total_samples"] < studies.default_samples(config["env"])):
    return False
  if study in SENSITIVITY:
    _, axis, values, _ = SENSITIVITY[study]
    got = manifest.get("axes", {}).get(axis, [])
    return len(got) == len(values) and all(float(a) == float(b) for a, b in zip(sorted(got), sorted(values)))
  return True


def _cell_in(root: str, study: str, task: str) -> Cell | None:
  specs = study_sweeps(study, task)
  if not all(spec.finished(root) for spec in specs):
    return None
  if study == "table4":
    path = os.path.join(root, "table4.json")
    if not os.path.exists(path):
      return None
    played = {row["algo"] for row in read_json(path)["rows"] if row.get("env") == task and not row.get("not_run")}
    if not played >= {spec.algo for spec in specs}:  # the table predates a sweep: rebuild it first
      return None
  manifests = [read_json(os.path.join(spec.folder(root), "sweep.json")) for spec in specs]
  full = all(_full_protocol(study, m) for m in manifests)
  current = all(_physics_current(m) for m in manifests)
  status = "superseded" if not current else "done" if full else "partial"
  physics = sorted({(m.get("physics_profile") or {}).get("name", "gym") for m in manifests})
  walls = tuple(float(m.get("wall_s_all_segments", m.get("wall_s", 0.0))) for m in manifests)
  return Cell(study, task, status, root, "/".join(physics),
              min(len(m.get("seeds", ())) for m in manifests),
              tuple(os.path.relpath(spec.folder(root), os.path.dirname(root)) for spec in specs), walls,
              tuple(m["device"] for m in manifests), min(int(m["config"]["total_samples"]) for m in manifests))


RANK = {"done": 0, "partial": 1, "superseded": 2}


def survey(results_dir: str) -> list[Cell]:
  """Per study and task, the best cell any root under `results_dir` has (done > partial > superseded; among
  equals the most seeds, then the root's name)."""
  roots = sorted(os.path.join(results_dir, d) for d in os.listdir(results_dir)
                 if os.path.isdir(os.path.join(results_dir, d, "sweeps")))
  cells = []
  for study in STUDY_LABELS:
    for task in study_tasks(study):
      found = [c for c in (_cell_in(root, study, task) for root in roots) if c is not None]
      found.sort(key=lambda c: (RANK[c.status], -c.seeds, c.root))
      cells.append(found[0] if found else Cell(study, task, "missing"))
  return cells


def _done_sensitivity_tables(cells: Sequence[Cell]):
  """(study, cell, the rows of its table) for every done Tables 5-8 cell, table by table."""
  for study in SENSITIVITY:
    for cell in cells:
      if cell.study == study and cell.status == "done":
        yield study, cell, read_json(os.path.join(cell.root, f"{study}.json"))["rows"]


def _headline_rows(cells: Sequence[Cell]) -> list[str]:
  """Tables 5-8 at Table 3's setting of the table's algorithm (`paper_config`'s λ or ν_max: PPO-L's ν_max is 1,
  the others' 2), ours [95% interval] (paper's), for every done task."""
  from focops_jax.config import paper_config

  lines = []
  for study, cell, rows in _done_sensitivity_tables(cells):
    algo, axis, _, paper = SENSITIVITY[study]
    point = float(getattr(paper_config(cell.task, algo=algo), axis))
    row = next((r for r in rows if float(r[axis]) == point and cell.task in r), None)
    if row is None:
      continue
    theirs = paper.get(point, {}).get(cell.task)
    values = []
    for i in (0, 1):
      low, high = row["intervals"][cell.task][i]
      values.append(f"{row[cell.task][i]:.2f} [{low:.2f}, {high:.2f}]" + (f" ({theirs[i]:.2f})" if theirs else ""))
    label = f"{STUDY_LABELS[study].split(' (')[0]}, {AXIS_LABELS[axis]} = {point:g}"
    lines.append(f"| {label} | {cell.task} | {values[0]} | {values[1]} | {cell.where} |")
  return lines


def _table4_rows(cells: Sequence[Cell]) -> list[str]:
  """Table 4's rows of every done task, ours [95% interval] (paper's mean ± half-width), with the sim-to-sim
  difference where the table was built with --gymnasium."""
  from experiments import paper_values

  lines = []
  for cell in cells:
    if cell.study != "table4" or cell.status != "done":
      continue
    rows = {row["algo"]: row for row in read_json(os.path.join(cell.root, "table4.json"))["rows"]
            if row["env"] == cell.task}
    paper = paper_values.TABLE4.get(cell.task, {})
    for i, algo in enumerate(studies.CONSTRAINED_ALGOS):
      row = rows[algo]  # a done cell has every algorithm's row (_cell_in)
      label = f"{cell.task} ({row['threshold']:.2f})" if i == 0 and row.get("threshold") is not None else ""
      values = []
      for quantity in ("reward", "cost"):
        theirs = paper.get(quantity, {}).get(algo)
        ours = (f"{row[quantity][0]:.1f} [{row[quantity][1]:.1f}, {row[quantity][2]:.1f}]" if quantity in row
                else "no feasible seed" if quantity == "reward" else "—")
        values.append(ours + (f" ({theirs[0]:g} ± {theirs[1]:g})" if theirs else ""))
      diff = (row.get("gymnasium") or {}).get("minus_mjx")
      sim = f"{diff['reward']['mean']:+.2f} / {diff['cost']['mean']:+.2f}" if diff else "not played"
      lines.append(f"| {label} | {studies.ALGO_LABELS[algo]} | {values[0]} | {values[1]} | {sim} | {cell.where} |")
  return lines


@dataclasses.dataclass(frozen=True)
class GridPoint:
  """One cell of Tables 5-8 at one grid value, ours beside the paper's (a quantity over unconstrained PPO's)."""
  study: str
  task: str
  value: float        # the table's λ or ν_max
  quantity: str       # "return" or "cost"
  ours: float
  low: float          # our bootstrap 95% interval
  high: float
  paper: float

  @property
  def covers_paper(self) -> bool:
    return self.low <= self.paper <= self.high


def grid_points(cells: Sequence[Cell]) -> list[GridPoint]:
  """Every grid value of every done Tables 5-8 cell for which the paper gives a number."""
  points = []
  for study, cell, rows in _done_sensitivity_tables(cells):
    _, axis, _, paper = SENSITIVITY[study]
    for row in rows:
      value = float(row[axis])
      theirs = paper.get(value, {}).get(cell.task)
      if cell.task not in row or theirs is None:
        continue
      for i, quantity in enumerate(("return", "cost")):
        low, high = row["intervals"][cell.task][i]
        points.append(GridPoint(study, cell.task, value, quantity, float(row[cell.task][i]), float(low),
                                float(high), float(theirs[i])))
  return points


def _agreement_line(points: Sequence[GridPoint]) -> str:
  """How often our interval holds the paper's number, and the median gap, per quantity."""
  import numpy as np

  parts = []
  for quantity in ("return", "cost"):
    some = [p for p in points if p.quantity == quantity]
    gap = float(np.median([p.ours - p.paper for p in some]))
    parts.append(f"{quantity}: {sum(p.covers_paper for p in some)} of {len(some)} intervals hold the paper's "
                 f"value, median ours − paper {gap:+.2f}")
  return ("Tables 5–8, every grid point of the done cells against the paper (`results/supplement.png`): "
          + "; ".join(parts) + ".")


STUDY_MARKERS = {"table5": "o", "table6": "s", "table7": "^", "table8": "D"}


def plot_grid_points(points: Sequence[GridPoint], path: str) -> None:
  """Ours (with its interval) against the paper's, return and cost over PPO's, a colour per task and a marker
  per table; on the diagonal ours is the paper's."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  from focops_jax.plotting import save_figure

  if not points:
    raise ValueError("no done Tables 5-8 cell to plot")
  tasks = [t for t in TASKS if any(p.task == t for p in points)]
  colours = {task: f"C{i}" for i, task in enumerate(tasks)}
  fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
  for ax, quantity in zip(axes, ("return", "cost")):
    some = [p for p in points if p.quantity == quantity]
    for p in some:
      ax.errorbar(p.paper, p.ours, yerr=[[p.ours - p.low], [p.high - p.ours]], fmt=STUDY_MARKERS[p.study],
                  color=colours[p.task], ms=4, capsize=1.5, lw=0.7, alpha=0.8)
    bottom = max(0.0, min(min(p.low for p in some), min(p.paper for p in some)) - 0.05)
    top = max(max(p.high for p in some), max(p.paper for p in some)) + 0.05
    ax.plot([bottom, top], [bottom, top], color="grey", lw=1, ls="--")
    ax.set_xlim(bottom, top)
    ax.set_ylim(bottom, top)
    ax.set_aspect("equal")
    ax.set_xlabel(f"paper's {quantity} / PPO's")
    ax.set_ylabel(f"our {quantity} / PPO's (bootstrap 95%)")
    held = sum(p.covers_paper for p in some)
    ax.set_title(f"{quantity}: {held} of {len(some)} intervals hold the paper's", fontsize=10)
    ax.grid(alpha=0.3)
  handles = [plt.Line2D([], [], color=colours[t], marker="o", ls="") for t in tasks]
  handles += [plt.Line2D([], [], color="grey", marker=m, ls="") for m in STUDY_MARKERS.values()]
  labels = tasks + [STUDY_LABELS[s] for s in STUDY_MARKERS]
  fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
  fig.suptitle("Tables 5–8, every grid point of the done cells: ours against the paper's (v3 tasks)")
  save_figure(fig, path)


def markdown(cells: Sequence[Cell]) -> str:
  by_key = {(c.study, c.task): c for c in cells}
  lines = [f"The supplement at the paper's protocol ({PROTOCOL_SEEDS} seeds × 10⁶ samples a run, the whole grid; "
           f"{_samples_text(studies.CIRCLE_SAMPLES)} on the circle tasks, which the paper gives no budget for): "
           "✓ card, physics profile, wall time of the cell's sweeps (compile and every resumed segment "
           "included; the PPO normaliser counted once, under App. E; a Figure 1 sweep read out of a Tables 5–8 grid "
           "counts none: the grid's cell counts it); \"N seeds\" a smaller run (\", 10⁶ samples\" where its budget "
           "is short of the protocol's); \"superseded\" "
           "a model its profile no longer names; — not run. Built by `python -m experiments.supplement results`.",
           "", "| study | " + " | ".join(TASKS) + " |", "|---|" + "---|" * len(TASKS)]
  for study, label in STUDY_LABELS.items():
    tasks = study_tasks(study)
    lines.append(f"| {label} | " + " | ".join(by_key[(study, t)].text() if t in tasks else "n/a" for t in TASKS)
                 + " |")
  done = [c for c in cells if c.status == "done"]
  walls = {(sweep, device): wall for c in done  # Table 4 and Figure 1 share their sweeps
           for sweep, wall, device in zip(c.sweeps, c.sweep_walls, c.sweep_devices)}
  per_device: dict[str, float] = {}
  for (_, device), wall in walls.items():
    per_device[device] = per_device.get(device, 0.0) + wall
  lines += ["", f"Done: {len(done)} of {len(cells)} cells; their sweeps' wall time: "
            + ("; ".join(f"{wall:,.0f} s on {device}" for device, wall in sorted(per_device.items())) or "none")
            + "."]
  table4 = _table4_rows(cells)
  if table4:
    lines += ["", "Table 4, done cells: each algorithm's best feasible seed (the paper's rule), 10 unseen seeds × 10 "
              "episodes, mean [bootstrap 95% interval] (the paper's, v3 tasks, in brackets: its bootstrap mean ± "
              "the 95% interval's half-width); sim-to-sim: the same episodes in Gymnasium's CPU MuJoCo (the model as "
              "shipped) minus MJX, mean paired difference:", "",
              "| task (b) | algorithm | return | cost | Gymnasium − MJX: return / cost | card, physics |",
              "|---|---|---|---|---|---|", *table4]
  headline = _headline_rows(cells)
  if headline:
    lines += ["", "Tables 5–8 at Table 3's setting, done cells: return / cost over unconstrained PPO's, seed means "
              "[bootstrap 95% interval] (the paper's, v3 tasks, in brackets):", "",
              "| table | task | return / PPO | cost / PPO | card, physics |", "|---|---|---|---|---|", *headline]
  points = grid_points(cells)
  if points:
    lines += ["", _agreement_line(points)]
  return "\n".join(lines) + "\n"


README_BEGIN, README_END = "<!-- supplement -->", "<!-- /supplement -->"


def with_readme_block(readme: str, text: str) -> str:
  """The README with supplement.md's text between its markers."""
  head, rest = readme.split(README_BEGIN)
  return head + README_BEGIN + "\n" + text + README_END + rest.split(README_END)[1]


def build(results_dir: str) -> str:
  """Writes supplement.md and .json in `results_dir`, and the block of the README beside it if it has one."""
  cells = survey(results_dir)
  text = markdown(cells)
  metadata.write_atomic(os.path.join(results_dir, "supplement.md"), text)
  readme = os.path.join(os.path.dirname(os.path.abspath(results_dir)), "README.md")
  if os.path.exists(readme):
    with open(readme) as f:
      current = f.read()
    if README_BEGIN in current:
      metadata.write_atomic(readme, with_readme_block(current, text))
  points = grid_points(cells)
  if points:
    plot_grid_points(points, os.path.join(results_dir, "supplement.png"))
  outputs.write_json(os.path.join(results_dir, "supplement.json"),
                     {"protocol": {"seeds": PROTOCOL_SEEDS, "samples": studies.PAPER_SAMPLES,
                                   "circle_samples": studies.CIRCLE_SAMPLES},
                      "cells": [{**dataclasses.asdict(c), "device": c.device, "wall_s": c.wall_s} for c in cells],
                      "grid_points": [{**dataclasses.asdict(p), "covers_paper": p.covers_paper} for p in points]})
  return text


def main(argv: Sequence[str] | None = None) -> int:
  parser = argparse.ArgumentParser(prog="python -m experiments.supplement", description=__doc__.split("\n\n")[0])
  parser.add_argument("results", nargs="?", default="results", help="the folder of study roots")
  args = parser.parse_args(argv)
  if not os.path.isdir(args.results):
    parser.error(f"{args.results} is not a folder")
  print(build(args.results), end="")
  return 0


if __name__ == "__main__":
  sys.exit(main())
