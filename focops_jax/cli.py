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

import focops_jax
from focops_jax import compile_cache, flags, interrupt, policy_cli
from focops_jax.flags import EXIT_BAD_INPUT, EXIT_NONFINITE
# The commands' own modules; their names that callers use are importable from here too. None of them imports
# JAX at module level: the flags are parsed and checked first, so a bad one is refused at once.
from focops_jax.sweep_cli import SweepArgs, sweep, sweep_out_dir, sweep_plan, validate_sweep
from focops_jax.train_cli import (TrainArgs, TrainOverrides, TrainPlan, config_from_args, help_defaults, train,
                                  train_identity, train_plan)

__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "EXIT_NONFINITE", "SweepArgs", "TrainArgs", "TrainOverrides", "TrainPlan",
           "config_from_args", "main", "sweep", "sweep_out_dir", "sweep_plan", "train", "train_identity",
           "train_plan", "validate_sweep"]

# name -> (flags, plan: flags -> everything checked and resolved once, command: plan -> exit code)
COMMANDS = {"train": (TrainArgs, train_plan, train), "sweep": (SweepArgs, validate_sweep, sweep),
            "eval": (policy_cli.EvalArgs, policy_cli.eval_plan, policy_cli.evaluate_command),
            "export": (policy_cli.ExportArgs, policy_cli.export_plan, policy_cli.export_command)}


def main(argv: list[str] | None = None) -> int:
  argv = sys.argv[1:] if argv is None else argv
  if argv[:1] in (["--version"], ["-V"]):
    print(f"focops {focops_jax.__version__}")
    return 0
  if not argv or argv[0] in ("-h", "--help"):
    print(usage(), file=sys.stdout if argv else sys.stderr)
    return 0 if argv else EXIT_BAD_INPUT
  if argv[0] not in COMMANDS:
    from focops_jax import plugins  # subcommands registered as entry points (focops paper: experiments.paper)

    registered = plugins.commands(COMMANDS)
    if argv[0] in registered:
      return plugins.run(registered[argv[0]], argv[1:])
    from focops_jax.field_rules import did_you_mean

    hint = did_you_mean(argv[0], [*COMMANDS, *registered])
    print(f"focops: error: unknown command {argv[0]!r}{hint}\n\n{usage(registered)}", file=sys.stderr)
    return EXIT_BAD_INPUT
  name = argv[0]
  args_class, make_plan, command = COMMANDS[name]
  prog = f"focops {name}"
  # --help shows each hyperparameter's value under the preset (and --env, --algo, --config) given with it.
  shown = help_defaults(argv[1:]) if name == "train" and {"-h", "--help"} & set(argv[1:]) else {}
  try:
    args = flags.parse(args_class, argv[1:], prog, **shown)
    plan = make_plan(args)  # once, before any compile: a clear message naming the field or flag, no traceback
  except ValueError as error:
    print(f"{prog}: error: {error}", file=sys.stderr)
    return EXIT_BAD_INPUT
  compile_cache.enable()  # a rerun or a --resume of the same settings loads its programs instead of compiling
  if command in (train, sweep):  # their loops check for a stop between chunks; eval and export do not
    with interrupt.graceful():
      return command(plan)
  return command(plan)


def usage(registered: dict | None = None) -> str:
  """`focops --help`: the commands, a line each (a registered one's from its module's docstring)."""
  from focops_jax import plugins

  registered = plugins.commands(COMMANDS) if registered is None else registered
  lines = {name: plugins.first_sentence(args_class.__doc__) for name, (args_class, _, _) in COMMANDS.items()}
  lines.update({name: plugins.describe(entry) for name, entry in registered.items()})
  width = max(map(len, lines))
  return "\n".join([f"usage: focops COMMAND [--help] ...   (focops {focops_jax.__version__})", "", "commands:",
                    *(f"  {name:<{width}}  {line}" for name, line in lines.items()), "",
                    "focops COMMAND --help lists a command's flags; focops --version prints the version.",
                    "Exit codes: 0 done, 2 bad input, 3 a run became non-finite, 4 stopped by a signal."])


if __name__ == "__main__":
  sys.exit(main())
