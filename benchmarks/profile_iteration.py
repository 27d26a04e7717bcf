"""Where a training iteration's time goes: physics, auto-reset, acting, and the update, phase by phase.

    python -m benchmarks.profile_iteration --env hopper-speed --runs 1 5 32
    XLA_FLAGS=... python -m benchmarks.profile_iteration --tag cmdbuf ...   # compare compiler settings

Each phase is its own compiled program on the same state, timed after a warm-up (best of --repeats):
  env_raw      the bare task's vmapped step, `unroll_length` steps in a scan (no time limit, no reset)
  env_wrapped  the same through SafeEpisodeWrapper (time limit, episode statistics, fresh auto-reset)
  rollout      rollout.collect with the policy acting (network + sampling + wrapped step)
  iteration    the whole training iteration (rollout, GAE, minibatch epochs, nu step, guards)
  update       iteration - rollout (derived)
All at the paper's per-run settings (`paper_config`), `--runs` runs vmapped, KL early stop off so every
epoch runs. Rows go to benchmarks/results/profile-<device-slug>.json (a separate file: not the schema
that other tools read).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax

from benchmarks import results_io
from benchmarks.common import exclusive, parse_overrides
from focops_jax import metadata


LOCK: str | None = None  # see common.exclusive: parallel processes compile together, time one at a time


def _best_time(compiled, args, repeats: int) -> float:
  with exclusive(LOCK):
    return _timed(compiled, args, repeats)


def _timed(compiled, args, repeats: int) -> float:
  out = compiled(*args)
  jax.block_until_ready(out)
  best = float("inf")
  for _ in range(repeats):
    t0 = time.perf_counter()
    out = compiled(*args)
    jax.block_until_ready(out)
    best = min(best, time.perf_counter() - t0)
  return best


def _compile(fn, *args):
  t0 = time.perf_counter()
  compiled = jax.jit(fn).lower(*args).compile()
  return compiled, time.perf_counter() - t0


def profile(env_name: str, num_runs: int, iterations: int, repeats: int, env_overrides: dict,
            config_overrides: dict) -> dict:
  from focops_jax import distributions, envs, grid, normalization, rollout
  from focops_jax.config import paper_config
  from focops_jax.train import make_train

  cfg = paper_config(env_name, delta=1e9, eta=1e9, **config_overrides)
  env = envs.make_env(env_name, **env_overrides)
  trainer = make_train(cfg, env=env)
  hp = grid.stack_hparams(trainer.hparams(), [{"seed": i} for i in range(num_runs)])
  state = jax.jit(jax.vmap(lambda h: trainer.init(None, h)))(hp)
  jax.block_until_ready(state)
  width = num_runs * cfg.num_envs
  steps = cfg.unroll_length
  times, compiles = {}, {}

  # Physics alone, on all runs' envs as one flat batch of width num_runs * num_envs.
  raw = getattr(env, "unwrapped", None)  # the bare task inside the wrapper (brax's Wrapper.unwrapped)
  actions = jax.random.uniform(jax.random.key(1), (width, env.action_size), minval=-1.0, maxval=1.0)
  for phase, stepper in (("env_raw", raw), ("env_wrapped", env)):
    if stepper is None:
      continue
    env_state = jax.jit(jax.vmap(stepper.reset))(jax.random.split(jax.random.key(0), width))

    def scan_steps(s, stepper=stepper):
      return jax.lax.scan(lambda s, _: (jax.vmap(stepper.step)(s, actions), None), s, None, length=steps)[0]

    compiled, compiles[phase] = _compile(scan_steps, env_state)
    times[phase] = _best_time(compiled, (env_state,), repeats)

  normalize = lambda stats, obs: normalization.normalize(stats, obs, cfg.obs_clip, cfg.obs_std_floor)

  def collect(st):
    def sample_actions(obs, key):
      means, log_stds = trainer.networks.policy_apply(st.agent.policy_params, normalize(st.obs_stats, obs))
      return distributions.sample(key, means, log_stds)
    return rollout.collect(env, sample_actions, st.env_state, st.key, steps)

  compiled, compiles["rollout"] = _compile(jax.vmap(collect), state)
  times["rollout"] = _best_time(compiled, (state,), repeats)

  run = jax.vmap(lambda st, h: trainer.run(st, h, num_iterations=iterations))
  compiled, compiles["iteration"] = _compile(run, state, hp)
  times["iteration"] = _best_time(compiled, (state, hp), repeats) / iterations
  times["update"] = times["iteration"] - times["rollout"]
  ms = {f"{k}_ms": 1e3 * v for k, v in times.items()}
  return dict(kind="profile", env=env_name, num_envs=cfg.num_envs, num_runs=num_runs, unroll_length=steps,
              batch_size=cfg.batch_size, width=width, num_devices=1,
              steps_per_sec=num_runs * cfg.batch_size / times["iteration"],
              env_only_steps_per_sec=width * steps / times.get("env_wrapped", float("nan")),
              compile_s=compiles["iteration"], compiles_s=compiles, **ms,
              env_overrides=env_overrides, config_overrides=config_overrides,
              xla_flags=os.environ.get("XLA_FLAGS", ""))


def main(argv=None) -> int:
  results_io.without_persistent_cache()  # compile_s is always a real compile
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--env", default="hopper-speed")
  parser.add_argument("--runs", nargs="*", type=int, default=[1, 5])
  parser.add_argument("--iterations", type=int, default=4)
  parser.add_argument("--repeats", type=int, default=2)
  parser.add_argument("--env-override", nargs="*", default=[], help="task config overrides, NAME=VALUE")
  parser.add_argument("--config-override", nargs="*", default=[], help="TrainConfig overrides, NAME=VALUE")
  parser.add_argument("--tag", default="", help="label stored in the row (e.g. the XLA flags' name)")
  parser.add_argument("--out", default=None)
  parser.add_argument("--lock", default=None, help="file lock serialising the timed sections of processes")
  args = parser.parse_args(argv)
  global LOCK
  LOCK = args.lock
  out = args.out or os.path.join(results_io.RESULTS_DIR, f"profile-{results_io.device_slug()}.json")
  results_io.check_writable(out)  # before the compiles, not after them
  print(f"device: {metadata.device_name()} -> {out}", flush=True)
  for runs in args.runs:
    row = profile(args.env, runs, args.iterations, args.repeats, parse_overrides(args.env_override),
                  parse_overrides(args.config_override))
    row["tag"] = args.tag
    row["kind"] = f"profile:{args.tag}:{','.join(args.env_override)}:{','.join(args.config_override)}"
    with exclusive(args.lock):
      results_io.merge_rows(out, [row])
    phases = "  ".join(f"{k[:-3]} {row[k]:.1f}" for k in row if k.endswith("_ms"))
    print(f"{args.env} runs {runs:>3} width {row['width']:>5} [{args.tag}] ms/iteration: {phases}  "
          f"-> {row['steps_per_sec']:,.0f} samples/s (compile {row['compile_s']:.0f} s)", flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
