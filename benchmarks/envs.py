"""Env-only stepping speed of every task: `jit(vmap(step))` in a `lax.scan`, auto-reset on.

    python -m benchmarks.envs                       # CPU: widths 1, 8, 64
    python -m benchmarks.envs --widths 1 1024 4096 16384 --steps 1000 --physics gym fast --anchors brax-ant brax-hopper

Actions (`--actions`): "fresh" (default) draws a new uniform random action for every env at every step, as a
policy's exploration does, so the robots keep moving and the solver keeps working; "fixed" keeps one random
vector per env (the robots come to rest, the solver converges early: the older rows, which overstate the bound).
No policy, no learning: the upper bound of training speed. `--physics` measures each task under each physics
profile (envs_mjx/physics.py). `--anchors` steps brax's own MJX robots (brax.envs "ant", "hopper", with brax's
episode and auto-reset wrappers) with the same code in the same process: rows of kind "brax_env_only", env
"brax-ant" / "brax-hopper". Compile time (lower + compile) is reported apart from run time. Rows go to
benchmarks/results/<device-slug>.json with kind "env_only" and their `physics` and `actions`.

`--owed` measures, instead of a grid, the cells benchmarks/coverage.md lists as missing from this card's
results file (issue #46's task x physics x width matrix and the anchors), 1,024 and 4,096 envs first (the
widths the targets' ratios name), one env last (latency-bound: the slowest rows). Under `FOCOPS_STOP_AFTER`
(docs/reliability.md) a row is started only while the longest row so far would still end before the limit;
every row is written as it is measured, so a killed call keeps the rows before it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax

import envs_mjx
from benchmarks import coverage, results_io
from benchmarks.common import exclusive, parse_overrides
from focops_jax import interrupt, metadata


ANCHORS = {"brax-ant": "ant", "brax-hopper": "hopper"}  # brax.envs names of the anchor robots
ACTIONS = ("fresh", "fixed")


def make_anchor(name: str, episode_length: int = 1000):
  """brax's own MJX robot with brax's episode and auto-reset wrappers (unbatched: the caller vmaps)."""
  from brax import envs as brax_envs
  from brax.envs.wrappers import training as brax_wrappers

  if name not in ANCHORS:
    raise ValueError(f"unknown anchor {name!r}; anchors: {', '.join(ANCHORS)}")
  env = brax_envs.get_environment(ANCHORS[name], backend="mjx")
  return brax_wrappers.AutoResetWrapper(brax_wrappers.EpisodeWrapper(env, episode_length, action_repeat=1))


def rollout_program(env, num_envs: int, num_steps: int, actions: str):
  """(initial state, rollout): `num_steps` of `vmap(env.step)` in a scan, with fresh or fixed random actions."""
  if actions not in ACTIONS:
    raise ValueError(f"actions must be one of {ACTIONS}, got {actions!r}")
  keys = jax.random.split(jax.random.key(0), num_envs)
  shape = (num_envs, env.action_size)
  fixed = jax.random.uniform(jax.random.key(1), shape, minval=-1.0, maxval=1.0)
  step = jax.vmap(env.step)

  def rollout(state, key):
    def body(carry, _):
      state, key = carry
      key, action_key = jax.random.split(key)
      action = fixed if actions == "fixed" else jax.random.uniform(action_key, shape, minval=-1.0, maxval=1.0)
      state = step(state, action)
      return (state, key), state.done.sum()
    (state, key), dones = jax.lax.scan(body, (state, key), None, length=num_steps)
    return state, key, dones.sum()

  return jax.jit(jax.vmap(env.reset))(keys), rollout


def prepare(name: str, num_envs: int, num_steps: int, overrides: dict | None = None,
            full_forward_reset: bool = False, newton_loop: str | None = None, physics: str = "gym",
            actions: str = "fresh") -> dict:
  """Builds and compiles one (task or anchor, width) program: the timed part is `time_prepared`'s."""
  if name in ANCHORS:
    return _compile(make_anchor(name), num_steps, num_envs, actions,
                    dict(kind="brax_env_only", env=name, num_envs=num_envs, num_runs=1, unroll_length=num_steps,
                         batch_size=num_envs * num_steps, physics="brax", actions=actions))
  from focops_jax.envs import make_env  # the MJX tasks plus any registered extra env (probe envs)

  overrides = dict(overrides or {})
  env = make_env(name, physics=physics, **overrides)
  if full_forward_reset:  # A/B: the auto-reset runs brax's full mjx.forward (see SafeMjxEnv.pipeline_init)
    env.unwrapped.full_forward_on_reset = True
  if newton_loop is not None:  # A/B: MJX's Newton while_loop as a fixed-length scan (SafeMjxEnv.newton_loop)
    env.unwrapped.newton_loop = newton_loop
  tag = results_io.join_tags("full_forward_reset" if full_forward_reset else None, newton_tag(newton_loop))
  row = dict(kind="env_only", env=name, num_envs=num_envs, num_runs=1, unroll_length=num_steps,
             batch_size=num_envs * num_steps, physics=physics, actions=actions,
             **({"env_overrides": overrides} if overrides else {}),
             **({"tag": tag} if tag else {}))
  return _compile(env, num_steps, num_envs, actions, row)


def _compile(env, num_steps: int, num_envs: int, actions: str, row: dict) -> dict:
  state, rollout = rollout_program(env, num_envs, num_steps, actions)
  key = jax.random.key(2)
  jax.block_until_ready(state)
  t0 = time.perf_counter()
  compiled = jax.jit(rollout).lower(state, key).compile()
  compile_s = time.perf_counter() - t0
  return dict(compiled=compiled, state=state, key=key, row=dict(row, compile_s=compile_s))


def time_prepared(prepared: dict, repeats: int = 2, lock_path: str | None = None) -> dict:
  compiled, state, key, row = prepared["compiled"], prepared["state"], prepared["key"], dict(prepared["row"])
  with exclusive(lock_path):
    state, key, _ = compiled(state, key)  # warm-up
    jax.block_until_ready(state)
    best = float("inf")
    for _ in range(repeats):
      t0 = time.perf_counter()
      state, key, episodes = compiled(state, key)
      jax.block_until_ready(state)
      best = min(best, time.perf_counter() - t0)
  return dict(row, steps_per_sec=row["batch_size"] / best, run_s=best, episodes_ended=int(episodes))


def newton_tag(newton_loop: str | None) -> str | None:
  """The row label of a Newton-loop A/B arm; MJX's own while loop (the default) needs none."""
  return None if newton_loop in (None, "while") else f"newton_{newton_loop}"


def measure(name: str, num_envs: int, num_steps: int, repeats: int = 2, lock_path: str | None = None,
            overrides: dict | None = None, full_forward_reset: bool = False, newton_loop: str | None = None,
            physics: str = "gym", actions: str = "fresh") -> dict:
  return time_prepared(prepare(name, num_envs, num_steps, overrides, full_forward_reset, newton_loop, physics,
                               actions), repeats, lock_path)


OWED_WIDTHS = (1024, 4096, 16384, 1)  # the order --owed measures widths in


def owed_settings(rows, known=None) -> list[tuple[str, int, str]]:
  """(task or anchor, num_envs, physics) of every coverage cell `rows` (this card's) lacks, widths in
  OWED_WIDTHS order and, within a width, the quickest compiles first (the largest compile_s of the cell's
  env and profile in `known`, every card's rows by default; unmeasured ones last): a call's leftover minutes
  then fill more cells. physics "brax" for the anchors."""
  if known is None:
    known = [row for path in coverage.device_files() for row in results_io.read_rows(path)]
  tasks, compile_s = set(envs_mjx.names()), {}
  for row in known:  # any action mode or tag: a program compiles alike
    key = coverage.cell_of(row, tasks) if "compile_s" in row else None
    if key is not None:
      compile_s[key] = max(compile_s.get(key, 0.0), float(row["compile_s"]))
  missing = coverage.owed(rows)
  order = lambda cell: (OWED_WIDTHS.index(cell[2]), compile_s.get(cell[:2], float("inf")))
  return [(env, width, profile) for env, profile, width in sorted(missing, key=order)]


def wait_at_barrier(spec: str, timeout_s: float) -> bool:
  """`DIR:N`: mark this process ready in DIR and wait until N processes are (True), or until timeout_s."""
  folder, _, count = spec.rpartition(":")
  if not folder or not count.isdigit() or int(count) < 1:
    raise ValueError(f"--barrier takes DIR:N with N >= 1, got {spec!r}")
  os.makedirs(folder, exist_ok=True)
  with open(os.path.join(folder, f"{os.getpid()}.ready"), "w"):
    pass
  deadline = time.monotonic() + timeout_s
  while time.monotonic() < deadline:
    if sum(f.endswith(".ready") for f in os.listdir(folder)) >= int(count):
      return True
    time.sleep(0.5)
  return False


def main(argv=None) -> int:
  results_io.without_persistent_cache()  # compile_s is always a real compile
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--envs", nargs="*", default=None, help="task names (default: all)")
  parser.add_argument("--widths", nargs="*", type=int, default=None,
                      help="num_envs values (default: 1 8 64 on CPU, 1 64 1024 4096 16384 on GPU)")
  parser.add_argument("--steps", type=int, default=None, help="steps per scan (default 100 CPU / 1000 GPU)")
  parser.add_argument("--out", default=None, help="results JSON (default benchmarks/results/<device>.json)")
  parser.add_argument("--repeats", type=int, default=2, help="timed runs after the warm-up (best is kept)")
  parser.add_argument("--lock", default=None,
                      help="file lock serialising the timed sections of parallel benchmark processes")
  parser.add_argument("--tag", default=None, help="a label kept in each row (e.g. the XLA flags of an A/B)")
  parser.add_argument("--full-forward-reset", action="store_true",
                      help="auto-resets run the full mjx.forward (the A/B of the light reset; rows tagged)")
  parser.add_argument("--newton-loop", choices=("while", "scan"), default=None,
                      help="MJX's Newton solve as its while_loop or as a fixed-length scan (rows tagged newton_scan)")
  parser.add_argument("--barrier", default=None, metavar="DIR:N",
                      help="compile every program first, then wait until N processes have done so (files in DIR)"
                           " before timing: the timed sections then share the host with no compile")
  parser.add_argument("--barrier-timeout", type=float, default=900.0, help="seconds to wait at the barrier")
  parser.add_argument("--override", nargs="*", default=[], help="task config overrides, NAME=VALUE (in the row)")
  parser.add_argument("--physics", nargs="*", default=["gym"], help="physics profiles to measure (gym, fast, candidate, candidate2)")
  parser.add_argument("--actions", choices=ACTIONS, default="fresh",
                      help="a fresh random action every step (default) or one fixed random action per env")
  parser.add_argument("--anchors", nargs="*", default=[], choices=sorted(ANCHORS),
                      help="brax's own MJX robots stepped by the same code (rows of kind brax_env_only)")
  parser.add_argument("--owed", action="store_true",
                      help="measure the cells benchmarks/coverage.md lists as missing for this card, instead of "
                           "--envs x --physics x --widths and --anchors")
  args = parser.parse_args(argv)
  if args.owed:
    given = [flag for flag, value in (("--envs", args.envs), ("--widths", args.widths), ("--anchors", args.anchors),
                                      ("--override", args.override), ("--tag", args.tag),
                                      ("--full-forward-reset", args.full_forward_reset),
                                      ("--newton-loop", args.newton_loop),
                                      ("--physics", args.physics != ["gym"] or None),
                                      ("--actions fixed", args.actions == "fixed" or None)) if value]
    if given:  # coverage counts only plain fresh-action rows of its own cells
      parser.error(f"--owed chooses its own cells and counts only untagged fresh-action rows: drop {', '.join(given)}")
  from envs_mjx.physics import PHYSICS
  bad = sorted(set(args.physics) - set(PHYSICS))
  if bad:
    parser.error(f"--physics: unknown profile(s) {bad}; profiles: {', '.join(PHYSICS)}")
  overrides = parse_overrides(args.override)
  on_cpu = jax.devices()[0].platform == "cpu"
  names = list(envs_mjx.names()) if args.envs is None else args.envs
  widths = args.widths or ([1, 8, 64] if on_cpu else [1, 64, 1024, 4096, 16384])
  num_steps = args.steps or (100 if on_cpu else 1000)
  out = args.out or results_io.default_results_path()
  results_io.check_writable(out)  # before the compiles, not after them
  print(f"device: {metadata.device_name()}  steps/scan: {num_steps}  -> {out}", flush=True)
  print(f"{'task':<18}{'physics':>8}{'num_envs':>9}{'steps/s':>14}{'compile s':>11}", flush=True)
  if args.owed:
    settings = owed_settings(results_io.read_rows(out))
    print(f"{len(settings)} cells owed on this card: "
          + (", ".join(f"{name} {physics} {width}" for name, width, physics in settings) or "none"), flush=True)
  else:
    settings = [(name, width, physics) for name in names for physics in args.physics for width in widths]
    settings += [(name, width, "brax") for name in args.anchors for width in widths]
  build = lambda name, width, physics: prepare(name, width, num_steps, overrides, args.full_forward_reset,
                                               args.newton_loop, physics, args.actions)
  quiet = None
  if args.barrier:  # compile everything first; time only once every sibling process has compiled too
    prepared = [build(*setting) for setting in settings]
    quiet = wait_at_barrier(args.barrier, args.barrier_timeout)
  deadline, longest = interrupt.deadline_s(), 0.0
  for i, (name, width, physics) in enumerate(settings):
    began = interrupt.process_seconds()
    if deadline is not None and began + longest > deadline:
      left = ", ".join(f"{n} {p} {w}" for n, w, p in settings[i:])
      print(f"{interrupt.DEADLINE_VAR}={deadline:g}: after {began:.0f} s a row as long as the longest so far "
            f"({longest:.0f} s) would end past it; not measured: {left}", file=sys.stderr, flush=True)
      return interrupt.EXIT_STOPPED
    row = time_prepared(prepared[i] if args.barrier else build(name, width, physics), args.repeats, args.lock)
    if args.tag:  # beside prepare's own tag, so a full-forward A/B under other flags stays its own row
      row["tag"] = results_io.join_tags(row.get("tag"), args.tag)
    if quiet is not None:
      row["quiet"] = quiet  # False: the barrier timed out, so other processes may still have been compiling
    print(f"{name:<18}{physics:>8}{width:>9}{row['steps_per_sec']:>14,.0f}{row['compile_s']:>11.1f}", flush=True)
    with exclusive(args.lock):  # parallel processes share one results file
      results_io.merge_rows(out, [row])  # after each row: a killed run keeps what it measured
    longest = max(longest, interrupt.process_seconds() - began)
  return 0


if __name__ == "__main__":
  sys.exit(main())
