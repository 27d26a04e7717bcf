"""`focops` command line: `focops train --env hopper-speed ...` (run `focops train --help`).

Training runs as one compiled program per chunk of iterations (the same program is reused for every
chunk), so the host only prints progress and writes files between chunks. Every file is written atomically;
the whole training state is checkpointed every `--checkpoint-every` iterations and `--resume` continues a
killed run or sweep, bit for bit on the same device (docs/reliability.md); SIGTERM or Ctrl-C stops a run
or sweep after the chunk in flight, with a checkpoint (focops_jax/interrupt.py). Exit codes: 0 done,
2 bad input (nothing computed), 3 a run became non-finite (frozen; the last good checkpoint is kept),
4 stopped by a signal (checkpointed: --resume continues).
"""

from __future__ import annotations

import sys

import tyro

from focops_jax import compile_cache, interrupt, policy_cli
from focops_jax.flags import EXIT_BAD_INPUT
from focops_jax.runner import EXIT_NONFINITE
# The commands' own modules; their names that callers use are importable from here too.
from focops_jax.sweep_cli import SweepArgs, sweep, sweep_out_dir, sweep_plan, validate_sweep
from focops_jax.train_cli import (TrainArgs, TrainOverrides, TrainPlan, config_from_args, train, train_identity,
                                  train_plan)

__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "EXIT_NONFINITE", "SweepArgs", "TrainArgs", "TrainOverrides", "TrainPlan",
           "config_from_args", "main", "sweep", "sweep_out_dir", "sweep_plan", "train", "train_identity",
           "train_plan", "validate_sweep"]

# name -> (flags, plan: flags -> everything checked and resolved once, command: plan -> exit code)
COMMANDS = {"train": (TrainArgs, train_plan, train), "sweep": (SweepArgs, validate_sweep, sweep),
            "eval": (policy_cli.EvalArgs, policy_cli.eval_plan, policy_cli.evaluate_command),
            "export": (policy_cli.ExportArgs, policy_cli.export_plan, policy_cli.export_command)}


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else argv
  if not argv or argv[0] not in COMMANDS:
    from focops_jax import plugins  # subcommands registered as entry points (focops paper: experiments.paper)

    registered = plugins.commands(COMMANDS)
    if argv and argv[0] in registered:
      return plugins.run(registered[argv[0]], argv[1:])
    print(f"usage: focops {{{','.join([*COMMANDS, *registered])}}} [--help]", file=sys.stderr)
    return 2
  args_class, make_plan, command = COMMANDS[argv[0]]
  args = tyro.cli(args_class, args=argv[1:], prog=f"focops {argv[0]}")
  try:
    plan = make_plan(args)  # once, before any compile: a clear message naming the field or flag, no traceback
  except ValueError as error:
    print(f"focops {argv[0]}: error: {error}", file=sys.stderr)
    return EXIT_BAD_INPUT
  compile_cache.enable()  # a rerun or a --resume of the same settings loads its programs instead of compiling
  if command in (train, sweep):  # their loops check for a stop between chunks; eval and export do not
    with interrupt.graceful():
      return command(plan)
  return command(plan)


if __name__ == "__main__":
  sys.exit(main())
