"""What a cap on MJX's Newton solver changes: one-step deviation from a nearly uncapped solve, per task.

    python -m benchmarks.solver_caps --envs hopper-speed ant-speed --caps 4/8 2/4 1/4

On a GPU, a vmapped MJX step costs about (Newton iterations x line-search steps) kernel launches per
substep (see benchmarks/README.md), so the caps set the speed; this script measures what they cost in
physics. States come from random-action rollouts of the reference (100 Newton / 50 line-search
iterations, the XMLs' setting), from Gym's reset distribution; from each, every capped variant and the
reference take one env step with the same action and the same warm start. Deviation of a state's next
observation: max |capped - reference| / (1 + |reference|), the measure of the Gym parity tests. Rows go to
benchmarks/results/solver-caps.json (a separate file: no speed in it).
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

import envs_mjx
from benchmarks import results_io
from focops_jax import metadata

REFERENCE = (100, 50)


def _parse_caps(text: str) -> tuple[int, int]:
  newton, _, line_search = text.partition("/")
  caps = (int(newton), int(line_search))
  if min(caps) < 1:
    raise argparse.ArgumentTypeError(f"caps must be positive NEWTON/LINESEARCH, got {text!r}")
  return caps


def _one_step(name: str, caps: tuple[int, int]):
  env = envs_mjx.make(name, wrap=False, solver_iterations=caps[0], ls_iterations=caps[1])

  def step(state, qpos, qvel, warmstart, action):
    placed = state.replace(pipeline_state=state.pipeline_state.replace(qpos=qpos, qvel=qvel,
                                                                       qacc_warmstart=warmstart))
    return env.step(placed, action).obs

  return jax.jit(jax.vmap(step))


def sample_states(name: str, num_envs: int, num_steps: int, seed: int = 0):
  """(qpos, qvel, qacc_warmstart, state template, actions) at every step of reference rollouts."""
  env = envs_mjx.make(name, wrap=False, solver_iterations=REFERENCE[0], ls_iterations=REFERENCE[1])
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(seed), num_envs))
  actions = jax.random.uniform(jax.random.key(seed + 1), (num_steps, num_envs, env.action_size), minval=-1.0,
                               maxval=1.0)

  def body(state, action):
    data = state.pipeline_state
    return env.step(state, action), (data.qpos, data.qvel, data.qacc_warmstart)

  _, (qpos, qvel, warm) = jax.jit(lambda s, a: jax.lax.scan(jax.vmap(body), s, a))(state, actions)
  flat = lambda x: x.reshape((-1,) + x.shape[2:])
  template = jax.tree.map(lambda x: jnp.repeat(x, num_steps, axis=0), state)
  return flat(qpos), flat(qvel), flat(warm), template, flat(actions)


def measure(name: str, caps_list: list[tuple[int, int]], num_envs: int, num_steps: int) -> list[dict]:
  qpos, qvel, warm, template, actions = sample_states(name, num_envs, num_steps)
  reference_step = _one_step(name, REFERENCE)
  reference = np.asarray(reference_step(template, qpos, qvel, warm, actions), np.float64)
  rows = []
  for caps in caps_list:
    capped_step = _one_step(name, caps)
    obs = np.asarray(capped_step(template, qpos, qvel, warm, actions), np.float64)
    deviation = np.max(np.abs(obs - reference) / (1.0 + np.abs(reference)), axis=1)
    finite = np.isfinite(deviation)
    rows.append(dict(env=name, solver_iterations=caps[0], ls_iterations=caps[1], reference=list(REFERENCE),
                     states=int(deviation.size), nonfinite=int((~finite).sum()),
                     median=float(np.median(deviation[finite])), p99=float(np.quantile(deviation[finite], 0.99)),
                     max=float(np.max(deviation[finite])), frac_above_1e3=float(np.mean(deviation > 1e-3)),
                     frac_above_1e5=float(np.mean(deviation > 1e-5))))
    print(f"{name:<18} {caps[0]:>3}/{caps[1]:<3} median {rows[-1]['median']:.1e}  p99 {rows[-1]['p99']:.1e}  "
          f"max {rows[-1]['max']:.1e}  >1e-3: {100 * rows[-1]['frac_above_1e3']:.2f}%", flush=True)
  return rows


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--envs", nargs="+", default=["hopper-speed"])
  parser.add_argument("--caps", nargs="+", type=_parse_caps, default=[(4, 8), (2, 4), (1, 4)],
                      help="NEWTON/LINESEARCH iteration caps to compare with 100/50")
  parser.add_argument("--num-envs", type=int, default=16)
  parser.add_argument("--steps", type=int, default=40, help="rollout steps per env (states = envs x steps)")
  parser.add_argument("--out", default=f"{results_io.RESULTS_DIR}/solver-caps.json")
  args = parser.parse_args(argv)
  for name in args.envs:
    envs_mjx.make(name)  # a bad name fails here, before any compile
  rows = []
  for name in args.envs:
    rows += measure(name, args.caps, args.num_envs, args.steps)
  previous = []
  try:
    with open(args.out) as f:
      previous = json.load(f)["rows"]
  except (OSError, ValueError, KeyError):
    pass
  key = lambda r: (r["env"], r["solver_iterations"], r["ls_iterations"])
  measured = {key(r) for r in rows}
  keep = [r for r in previous if key(r) not in measured]
  metadata.write_atomic(args.out, json.dumps(dict(device=metadata.device_name(), commit=metadata.git_commit(),
                                                    versions=metadata.versions(), rows=keep + rows), indent=1) + "\n")
  return 0


if __name__ == "__main__":
  sys.exit(main())
