"""The supplement's studies, one command each: the sweeps they need, then the figure or table.

    focops paper thresholds   # App. E: unconstrained PPO -> 25/50/75% cost thresholds
    focops paper figure1      # PPO-L, TRPO-L, CPO, FOCOPS learning curves, 10 seeds
    focops paper figure3      # FOCOPS at the three App. E thresholds
    focops paper table4       # App. H: best constraint-satisfying seed, 10 unseen seeds
    focops paper table5 ... table8   # App. I: lambda / nu_max sensitivity, normalised by PPO
    (--envs, --seeds, --samples scale a study down; --algos runs only some algorithms' sweeps; --out is the
    study root, default results/paper; --config FILE a TOML config file as for `focops sweep`, --set
    NAME=VALUE a TrainConfig field)

`python -m experiments.paper STUDY ...` is the same command (`focops paper` reaches this module through the
"focops.commands" entry point of pyproject.toml). This module is the command line only: the sweeps and
their scheduling are experiments/studies.py, reading them back and their statistics
experiments/sweep_results.py, the builders experiments/tables.py and experiments/figures.py.

Every sweep a study needs runs with `focops_jax.sweep.run_sweep` into `<out>/sweeps/<env>-<algo>-<what>`,
checkpointed: a study killed part way (or cut at a time limit) continues where it stopped when the same
command runs again, and a sweep that finished is read back, not rerun; studies share sweeps (Table 4
evaluates Figure 1's runs, Tables 5-8 and App. E share the unconstrained PPO runs, and a Figure 1 sweep is
read out of a finished Tables 5-8 grid of the root that ran its runs, unless --no-grid-slices). Builders write CSV,
PNG and Markdown next to `<out>/sweeps`, with the paper's numbers (experiments/paper_values.py) beside ours.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Sequence

from envs_mjx.physics import PHYSICS
from experiments.figures import build_figure1, build_figure3, with_drawn_tasks
from experiments.studies import (CIRCLE_TASKS, SENSITIVITY, SPEED_TASKS, STUDIES, Scale, figure1_specs,
                                 figure3_specs, run_specs, sensitivity_specs, study_config, thresholds_specs)
from experiments.tables import build_sensitivity, build_table4, build_thresholds, with_tabled_tasks
from focops_jax import compile_cache, interrupt, presets, xla_flags
from focops_jax.algos import canonical_name

PROG = "python -m experiments.paper"


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
  """The study command line; `prog` names it in messages and provenance (`focops paper` passes its own)."""
  prog = prog or PROG
  argv = _old_config_overrides(list(sys.argv[1:] if argv is None else argv), prog)
  parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n")[0])
  parser.add_argument("study", choices=STUDIES)
  parser.add_argument("--envs", nargs="*", default=None, help="tasks (default: the paper's for the study)")
  parser.add_argument("--seeds", type=int, default=10)
  parser.add_argument("--samples", type=float, default=None,
                      help="samples per run (default: the --config file's total_samples, else 1e6 on the speed "
                           "tasks and 1e7 on the circle tasks, where 1e6 does not learn the circle)")
  parser.add_argument("--values", type=float, nargs="*", default=None,
                      help="table5-8: the grid's values (default the paper's)")
  parser.add_argument("--out", default="results/paper", help="study root: sweeps/ and the figures/tables")
  parser.add_argument("--runs-per-group", type=int, default=None)
  parser.add_argument("--progress-every", type=int, default=10)
  parser.add_argument("--checkpoint-every", type=int, default=25)
  parser.add_argument("--write-registry", action="store_true",
                      help="thresholds: also write experiments/thresholds.json (read by --cost-threshold calibrated)")
  parser.add_argument("--config", default=None, metavar="FILE",
                      help="TOML file of TrainConfig fields (and `preset`), as `focops sweep --config FILE` reads "
                           "it, for every sweep; --set, --physics and the study's own env, algo and samples "
                           "override it")
  parser.add_argument("--set", nargs="*", action="extend", default=[], metavar="NAME=VALUE", dest="overrides",
                      help="TrainConfig overrides for every sweep (e.g. num_envs=4 for a CPU smoke run)")
  parser.add_argument("--build-only", action="store_true", help="do not run sweeps: build from what exists")
  parser.add_argument("--physics", choices=PHYSICS, default=None,
                      help="the tasks' physics profile (docs/envs.md; default gym, or the --config file's); "
                           "give a fast study its own --out root")
  parser.add_argument("--algos", nargs="+", default=None, metavar="ALGO",
                      help="run only these algorithms' sweeps of the study (e.g. to split it over processes or "
                           "calls); the figure or table is built from whatever sweeps the root has")
  parser.add_argument("--no-grid-slices", action="store_false", dest="grid_slices",
                      help="train a Figure 1 sweep even where a finished Tables 5-8 grid of the root ran its runs "
                           "(by default they are read out of it: experiments/grid_slices.py)")
  parser.add_argument("--keep-other-tasks", action="store_true",
                      help="table4: keep the rows table4.json has for tasks not in --envs (checked against their "
                           "sweeps) and evaluate only --envs; figure1/figure3: keep the panels of the tasks the "
                           "figure already draws, redrawn from their sweeps; table5-8: keep the table's other "
                           "task columns, recomputed from their sweeps")
  parser.add_argument("--gymnasium", action="store_true",
                      help="table4: also play each chosen policy's episodes in Gymnasium's CPU MuJoCo (the model "
                           "as shipped, same starts): the sim-to-sim table of docs/evaluation.md")
  parser.add_argument("--distributed", choices=("off", "env", "auto"), default=None,
                      help="run the study's sweeps as one job of several processes (docs/multihost.md)")
  parser.add_argument("--coordinator", default=None, help="HOST:PORT of process 0 (implies --distributed env)")
  parser.add_argument("--num-processes", type=int, default=None, help="processes in the job")
  parser.add_argument("--process-id", type=int, default=None, help="this process's index; 0 writes the files")
  args = parser.parse_args(argv)
  if args.keep_other_tasks and args.study == "thresholds":
    parser.error("--keep-other-tasks applies to table4, table5-8, figure1 and figure3 only")
  if args.gymnasium and args.study != "table4":
    parser.error("--gymnasium applies to table4 only")
  file_values: dict[str, Any] = {}
  if args.config is not None:
    try:
      file_values = presets.read_config_file(args.config)
    except ValueError as error:
      parser.error(str(error))
  samples = args.samples if args.samples is not None else file_values.get("total_samples")  # None: per task
  if args.seeds < 1 or (samples is not None and (samples <= 0 or not float(samples).is_integer())):
    parser.error("--seeds must be >= 1 and --samples a positive whole number")
  overrides = tuple(_parse_override(item, parser) for item in args.overrides)
  unknown = sorted({name for name, _ in overrides} - set(presets.FIELD_NAMES))
  if unknown:
    parser.error(f"--set: not TrainConfig fields: {', '.join(unknown)}")
  if args.physics is not None and (args.physics != "gym" or args.config is not None):
    overrides += (("physics", args.physics),)
  default_envs = SPEED_TASKS + CIRCLE_TASKS if args.study == "figure1" else SPEED_TASKS
  envs = tuple(args.envs or default_envs)
  scale = Scale(seeds=args.seeds, samples=None if samples is None else int(samples), runs_per_group=args.runs_per_group,
                progress_every=args.progress_every, checkpoint_every=args.checkpoint_every,
                config_overrides=overrides, config_file=args.config, grid_slices=args.grid_slices)
  try:
    specs = {"thresholds": lambda: thresholds_specs(envs), "figure1": lambda: figure1_specs(envs),
             "figure3": lambda: figure3_specs(envs, args.out), "table4": lambda: figure1_specs(envs)}
    specs.update({t: (lambda t=t: sensitivity_specs(t, envs, args.values)) for t in SENSITIVITY})
    needed = specs[args.study]()
    if args.algos is not None:
      needed = _only_algos(needed, args.algos, args.study)
    if not args.build_only and args.config is not None:
      for spec in needed:  # the file's values checked as TrainConfig checks them, before anything compiles
        study_config(spec, scale)
  except ValueError as error:
    print(f"{_name(prog)} {args.study}: error: {error}", file=sys.stderr)
    return 2
  if not args.build_only:
    from focops_jax import multihost

    xla_flags.avoid_cpu_hang(envs)  # before JAX's backend starts (focops_jax/xla_flags.py)

    try:  # several processes of one job (docs/multihost.md): joined before anything touches a device
      multihost.initialize(multihost.launch_from(args.distributed, args.coordinator, args.num_processes,
                                                 args.process_id))
    except ValueError as error:
      print(f"{_name(prog)} {args.study}: error: {error}", file=sys.stderr)
      return 2
    compile_cache.enable()  # a study run again after a kill loads its sweeps' programs instead of compiling
    try:
      with interrupt.graceful():  # SIGTERM / Ctrl-C: the sweep in flight checkpoints, the study stops
        run_specs(needed, args.out, scale, study=args.study, program=prog)
    except interrupt.Stopped as stopped:
      print(f"{_name(prog)} {args.study}: stopped {interrupt.reason()} at {stopped.where}; run the same command "
            "again to go on", file=sys.stderr, flush=True)
      return interrupt.EXIT_STOPPED
    except multihost.PeerLost as lost:  # ended at once: JAX's own shutdown would wait for the lost process
      multihost.exit_now(f"{_name(prog)} {args.study}: error: {lost}")
    if not multihost.is_writer():  # process 0 builds the figures and tables from the folder it wrote
      return 0
  if args.study == "thresholds":
    build_thresholds(args.out, envs, write_registry=args.write_registry)
  elif args.study in ("figure1", "figure3"):
    drawn = with_drawn_tasks(args.out, args.study, envs) if args.keep_other_tasks else envs
    try:
      (build_figure1 if args.study == "figure1" else build_figure3)(args.out, drawn)
    except ValueError as error:
      print(f"{_name(prog)} {args.study}: error: {error}", file=sys.stderr)
      return 2
  elif args.study == "table4":
    try:
      build_table4(args.out, envs, keep_other_tasks=args.keep_other_tasks, gymnasium=args.gymnasium)
    except ValueError as error:
      print(f"{_name(prog)} table4: error: {error}", file=sys.stderr)
      return 2
  else:
    tabled = with_tabled_tasks(args.out, args.study, envs) if args.keep_other_tasks else envs
    build_sensitivity(args.out, args.study, tabled, args.values)
  print(f"{args.study}: written under {args.out}", flush=True)
  return 0


def _only_algos(needed, algos: Sequence[str], study: str):
  """The study's sweeps of `algos` (aliases such as ppo-lag accepted); an algorithm the study has none of is
  refused, so a typo does not silently run nothing."""
  wanted = [canonical_name(algo) for algo in algos]
  present = sorted({spec.algo for spec in needed})
  missing = [algo for algo, name in zip(algos, wanted) if name not in present]
  if missing:
    raise ValueError(f"--algos: {', '.join(missing)} not in {study}'s sweeps (it has: {', '.join(present)})")
  return [spec for spec in needed if spec.algo in wanted]


def _name(prog: str) -> str:
  """The name messages start with: experiments.paper (as before) or the prog given (focops paper)."""
  return "experiments.paper" if prog == PROG else prog


def _old_config_overrides(argv: list[str], prog: str) -> list[str]:
  """`--config NAME=VALUE ...` (the old form of --set) rewritten as --set, with a deprecation message; a
  --config whose value has no '=' is a config file."""
  rewritten, warned = [], False
  for i, item in enumerate(argv):
    if item == "--":
      return rewritten + argv[i:]
    old = (item == "--config" and i + 1 < len(argv) and "=" in argv[i + 1] and not argv[i + 1].startswith("-")) \
        or (item.startswith("--config=") and "=" in item[len("--config="):])
    if old:
      item = "--set" + item[len("--config"):]
      if not warned:
        print(f"{_name(prog)}: --config NAME=VALUE is deprecated, use --set NAME=VALUE (--config FILE is now a "
              "TOML config file, as for `focops sweep --config FILE`)", file=sys.stderr, flush=True)
        warned = True
    rewritten.append(item)
  return rewritten


def _parse_override(item: str, parser: argparse.ArgumentParser) -> tuple[str, Any]:
  name, sep, text = item.partition("=")
  if not sep:
    parser.error(f"--set: expected NAME=VALUE, got {item!r}")
  for cast in (int, float):
    try:
      return name, cast(text)
    except ValueError:
      pass
  return name, text


if __name__ == "__main__":
  sys.exit(main())
