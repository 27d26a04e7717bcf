"""A grid of runs as one compiled program: `jax.vmap` over the traced hyperparameters (and seeds).

    result = run_sweep(paper_config("ant-speed", total_samples=10**6), axes={"lam": (0.5, 1.5)}, seeds=range(10),
                       out_dir="runs/sweep")

The grid is vmapped over its runs axis and stepped through in chunks of iterations (one compiled program
for every chunk, driven by focops_jax/runner.py), so progress is printed and the tidy CSV rewritten between
chunks. A grid that does not fit the device's memory is split into equal groups of runs (padded), which
reuse the same program.

With several devices (all of `jax.devices()` unless `num_devices` says fewer) the runs axis of each group is
split over a 1-D mesh by `jax.shard_map`: every run stays on one device, each device steps its own slice of
the vmapped grid with no communication, and a group holds a multiple of the device count (padded).
Checkpoints hold the gathered arrays, so a sweep resumes on another device count.

As N processes of one job (several hosts; `focops_jax.multihost.initialize` first, docs/multihost.md) the
mesh spans every process's devices: each process steps the runs on its own devices, the metrics are gathered
after each chunk, and process 0 alone writes the folder (checkpoints of full arrays included), which is
then exactly a one-process sweep's and resumes on any process count. A group whose runs the processes cannot
split evenly (a resume on another process count) is padded with copies of its last run, dropped again.
A process that died makes the next chunk's gather fail on the others: `multihost.PeerLost`.

With `checkpoint_every` > 0 the group's state and every metric so far are checkpointed (orbax) under
`<out_dir>/checkpoints` at least every that many iterations and after each group; `resume=True` continues
from the newest complete one and ends with exactly the files of an uninterrupted sweep. A run whose
results turn non-finite is frozen by the trainer's guard while the others go on; `SweepResult.failures`
lists it. Once `focops_jax.interrupt.requested()` (SIGTERM or Ctrl-C under `interrupt.graceful()`), the sweep
checkpoints after the chunk in flight and raises `interrupt.Stopped`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from typing import Any, Callable, Mapping, Sequence

import jax
import numpy as np

from focops_jax import checkpoint, grid, interrupt, metadata, multihost, names, outputs, progress, runner, saved_policy
from focops_jax.config import TrainConfig, gate_bound
from focops_jax.saved_policy import load_run_policy  # noqa: F401  (also imported from here)
from focops_jax.stats import last_episodes_mean  # noqa: F401  (also imported from here)
from focops_jax.sweep_files import RESULTS, ResultsTable, hparam_rows, plot_sweep, write_summary
from focops_jax.train import make_train, nonfinite_quantities

POLICIES_DIR = saved_policy.POLICIES_DIR  # <out_dir>/policies/group_XXX.npz: a group's final policies, stacked

# Traced fields a sweep may vary (everything in HParams); `seed` comes from the seeds list.
SWEEPABLE = grid.SWEEPABLE


@dataclasses.dataclass
class SweepResult:
  points: list[dict[str, Any]]            # one dict per run: the varied values and the seed
  hparams: list[dict[str, float]]         # every traced hyperparameter of each run
  metrics: dict[str, np.ndarray]          # name -> [runs, iterations]
  wall_s: float
  compile_s: float
  runs_per_group: int
  traces: int                             # times the per-chunk program was traced (1 = one compile)
  # runs frozen by the non-finite guard: {"run", "label", "point", "iteration", "quantities"}
  failures: list[dict[str, Any]] = dataclasses.field(default_factory=list)
  resumed_from_step: int | None = None    # the checkpoint this process started from


def sweep_identity(config: TrainConfig, axes: Mapping[str, Sequence[float]], seeds: Sequence[int]) -> dict[str, Any]:
  """What a sweep checkpoint must match to be resumed: the config (`config.identity_fields`), the axes and the
  seeds."""
  from focops_jax.config import identity_fields

  return {"kind": "sweep", "config": identity_fields(config), "axes": {k: [float(v) for v in vs] for k, vs in axes.items()},
          "seeds": [int(s) for s in seeds], **outputs.physics_model_identity(config)}


def recorded_sweep_identity(config: TrainConfig, axes: Mapping[str, Sequence[float]],
                            seeds: Sequence[int]) -> dict[str, Any]:
  """`sweep_identity` as a sweep.json records it (through JSON: tuples become lists), to compare with one."""
  return json.loads(json.dumps(checkpoint.jsonable(sweep_identity(config, axes, seeds))))


def point_label(point: Mapping[str, Any]) -> str:
  return ", ".join(f"{k}={v:g}" for k, v in point.items())


def find_failures(points: Sequence[Mapping[str, Any]], nonfinite: np.ndarray) -> list[dict[str, Any]]:
  """Runs whose `nonfinite` mask ([runs, iterations]) became non-zero: where first, and what."""
  failures = []
  for run, masks in enumerate(np.asarray(nonfinite)):
    bad = np.flatnonzero(masks)
    if bad.size:
      failures.append({"run": run, "label": point_label(points[run]), "point": dict(points[run]),
                       "iteration": int(bad[0]) + 1, "quantities": nonfinite_quantities(int(masks[bad[0]]))})
  return failures


def fit_runs_per_group(compile_for: Callable[[int], Any], num_runs: int, memory_limit: int | None,
                       fraction: float = 0.8, multiple: int = 1) -> tuple[int, Any]:
  """Largest runs-per-group (halving from the whole grid, rounded up to a multiple of `multiple`: the
  device count) whose compiled program fits `fraction` of one device's memory by XLA's own memory
  analysis (per device for a sharded program); returns it with its compiled program, so the program that
  was measured is the one that runs. No known limit (CPU): the whole grid, compiled once."""
  round_up = lambda n: -(-n // multiple) * multiple
  runs = round_up(num_runs)
  while True:
    program = compile_for(runs)
    analysis = program.memory_analysis() if memory_limit is not None else None
    if analysis is None or runs <= multiple:
      return runs, program
    needed = (analysis.argument_size_in_bytes + analysis.output_size_in_bytes + analysis.temp_size_in_bytes
              - analysis.alias_size_in_bytes)
    if needed <= fraction * memory_limit:
      return runs, program
    runs = round_up((runs + 1) // 2)


def runs_devices(num_devices: int | None) -> list[Any]:
  """The first `num_devices` devices (default all) that a sweep spreads its runs over. Several processes:
  `num_devices` counts all of theirs, the same number from each (process 0's first)."""
  available = jax.devices()
  count = len(available) if num_devices is None else num_devices
  if not 1 <= count <= len(available):
    raise ValueError(f"num_devices must be in [1, {len(available)}] (the devices JAX sees), got {num_devices}")
  by_process = _by_process(available)
  if len(by_process) == 1:
    return available[:count]
  each = count // len(by_process)
  if count % len(by_process) or any(len(local) < each for local in by_process.values()):
    raise ValueError(f"num_devices must be a multiple of the {len(by_process)} processes, each with that many "
                     f"devices (they have {sorted(len(v) for v in by_process.values())}), got {num_devices}")
  return [d for local in by_process.values() for d in local[:each]]


def _by_process(devices: Sequence[Any]) -> dict[int, list[Any]]:
  by_process: dict[int, list[Any]] = {}
  for device in devices:
    by_process.setdefault(device.process_index, []).append(device)
  return dict(sorted(by_process.items()))


def mesh_for_group(devices: Sequence[Any], runs_per_group: int) -> jax.sharding.Mesh | None:
  """A 1-D "runs" mesh over the largest prefix of `devices` whose size divides `runs_per_group` (a resumed
  sweep keeps its groups, whatever the device count now); None for one device."""
  count = max(d for d in range(1, len(devices) + 1) if runs_per_group % d == 0)
  return None if count == 1 else jax.sharding.Mesh(np.array(devices[:count]), ("runs",))


def group_layout(devices: Sequence[Any], runs_per_group: int) -> tuple[jax.sharding.Mesh | None, int]:
  """The mesh a group runs on, and its lanes: the runs it is stepped as (`runs_per_group`, or more where
  padded). One process: `mesh_for_group`. Several: the same number of devices from every process (all of
  them must step), as many as divide the group; where the processes cannot split it evenly, the group is
  padded to a multiple of their count, one device each."""
  by_process = _by_process(devices)
  if len(by_process) == 1:
    return mesh_for_group(devices, runs_per_group), runs_per_group
  processes, most = len(by_process), min(len(local) for local in by_process.values())
  each = max((k for k in range(1, most + 1) if runs_per_group % (processes * k) == 0), default=None)
  lanes = runs_per_group if each is not None else -(-runs_per_group // processes) * processes
  chosen = [d for local in by_process.values() for d in local[:each or 1]]
  return jax.sharding.Mesh(np.array(chosen), ("runs",)), lanes


def _pad_runs(tree: Any, lanes: int) -> Any:
  """Each leaf's runs axis padded to `lanes` with copies of its last run (typed keys too)."""
  def pad(x):
    runs = x.shape[0]
    return x if runs == lanes else x[np.minimum(np.arange(lanes), runs - 1)]

  return jax.tree.map(pad, tree)


def device_memory_limit() -> int | None:
  device = jax.local_devices()[0]
  stats = device.memory_stats() if device.platform != "cpu" else None
  return int(stats["bytes_limit"]) if stats and "bytes_limit" in stats else None


def run_sweep(config: TrainConfig, axes: Mapping[str, Sequence[float]], seeds: Sequence[int], *,
              out_dir: str | None = None, progress_every: int = 10, runs_per_group: int | None = None,
              checkpoint_every: int = 0, resume: bool = False, num_devices: int | None = None,
              log: Callable[[str], None] = print,
              on_progress: Callable[[float, float | None], None] | None = None) -> SweepResult:
  """The grid `axes` x `seeds`, vmapped in groups of runs; `log` gets the progress lines, `on_progress`
  (fraction of the sweep done, seconds left or None) is called after each chunk, on process 0."""
  unknown = sorted(set(axes) - set(SWEEPABLE))
  if unknown:
    raise ValueError(f"cannot sweep {unknown}: sweepable hyperparameters are {', '.join(SWEEPABLE)}")
  if checkpoint_every < 0:
    raise ValueError(f"checkpoint_every must be >= 0 (0 = no checkpoints), got {checkpoint_every}")
  if (checkpoint_every > 0 or resume) and out_dir is None:
    raise ValueError("checkpoints (checkpoint_every > 0 or resume) need an out_dir")
  if resume and checkpoint_every == 0:
    raise ValueError("resume needs checkpoints to go on writing: checkpoint_every must be > 0")
  devices = runs_devices(num_devices)
  writer = multihost.is_writer()  # process 0 (or the only one): the only one to touch out_dir
  if not writer:
    log, on_progress = (lambda line: None), None  # process 0 shows the job's progress
  points = grid.cartesian(axes, list(seeds))
  if config.eta is None and "delta" in axes and "eta" not in axes:
    points = [{**p, "eta": gate_bound(config.eta, p["delta"])} for p in points]
  identity = sweep_identity(config, axes, seeds)
  checkpoints, resume_meta = None, None
  if checkpoint_every > 0:
    checkpoint_dir = os.path.join(out_dir, "checkpoints")
    resume_meta = multihost.agreed(lambda: checkpoint.check_run_folder(
        checkpoint_dir, resume=resume, expected=identity, out_flag="out_dir"))
    if resume_meta is not None:
      if runs_per_group is not None and runs_per_group != resume_meta["runs_per_group"]:
        raise ValueError(f"runs_per_group: the checkpointed sweep ran {resume_meta['runs_per_group']} runs per "
                         f"group; resume it with that, not {runs_per_group}")
      runs_per_group = int(resume_meta["runs_per_group"])  # the same groups: the same vmapped programs
    checkpoints = checkpoint.Checkpointer(checkpoint_dir) if writer else None
  trainer = make_train(config)
  base = trainer.hparams()
  num_iterations = config.num_iterations
  resumed_group_iterations = 0 if resume_meta is None else int(resume_meta["group_iterations"]) % num_iterations
  chunk = runner.chunk_size(num_iterations, progress_every, checkpoint_every, resumed_group_iterations)
  traces = {"count": 0}

  def run_chunk(state, hp):
    traces["count"] += 1  # Python side effect: runs once per trace, i.e. once per compile
    return jax.vmap(lambda s, h: trainer.run(s, h, num_iterations=chunk))(state, hp)

  def programs(group_mesh):
    """(init, run) for groups spread over `group_mesh` (None: one device). Sharded, each device runs the
    vmapped program on its slice of the runs; nothing crosses devices."""
    init = jax.vmap(lambda hp: trainer.init(None, hp))
    if group_mesh is None:
      return jax.jit(init), jax.jit(run_chunk, donate_argnums=0), None
    runs = jax.sharding.PartitionSpec("runs")
    sharding = jax.sharding.NamedSharding(group_mesh, runs)
    # check_vma off: the program has no collectives, and its loops start from per-device constants (zeros)
    # that the check would want cast to "varying" one by one.
    sharded_run = jax.shard_map(run_chunk, mesh=group_mesh, in_specs=(runs, runs), out_specs=(runs, runs),
                                check_vma=False)
    return (jax.jit(init, in_shardings=sharding, out_shardings=sharding),
            jax.jit(sharded_run, in_shardings=(sharding, sharding), out_shardings=(sharding, sharding),
                    donate_argnums=0), sharding)

  group_programs: dict[int, tuple] = {}

  def programs_for(runs: int):
    """(init, run, sharding, lanes) for groups of `runs` runs."""
    group_mesh, lanes = group_layout(devices, runs)
    key = 1 if group_mesh is None else group_mesh.devices.size
    if key not in group_programs:
      group_programs[key] = programs(group_mesh)
    return (*group_programs[key], lanes)

  def compile_for(runs: int):
    init_runs, run_runs, _, lanes = programs_for(runs)
    hp = grid.stack_hparams(base, points[:1] * lanes)
    state = jax.eval_shape(init_runs, hp)
    return run_runs.lower(state, hp).compile()

  def trim(tree: Any) -> Any:
    """The group's runs of a gathered tree (the padding lanes dropped)."""
    return tree if lanes == runs_per_group else jax.tree.map(lambda x: x[:runs_per_group], tree)

  several = multihost.active()
  run = runner.Run(checkpoints, identity, checkpoint_every,
                   to_host=(lambda state: trim(multihost.gather(state, "the gather of a checkpoint"))) if several
                   else None,
                   stop_requested=(lambda: multihost.any_process(interrupt.requested())) if several
                   else interrupt.requested, writer=writer)
  if runs_per_group is None:
    # Whole multiples of the device count, so that every device gets the same number of runs.
    runs_per_group, program = fit_runs_per_group(compile_for, len(points), device_memory_limit(),
                                                 multiple=len(devices))
  else:
    if resume_meta is None:  # a resumed sweep keeps its groups (padded to its device count then)
      runs_per_group = max(1, min(runs_per_group, len(points)))
    program = compile_for(runs_per_group)
  compile_s = run.seconds()
  init_runs, _, sharding, lanes = programs_for(runs_per_group)
  place = (lambda tree: tree) if sharding is None else (lambda tree: multihost.put(tree, sharding))
  group_devices = 1 if sharding is None else sharding.mesh.devices.size
  num_processes = jax.process_count() if several else 1
  padded, num_real = grid.pad_to_multiple(points, runs_per_group)
  groups = grid.chunks(padded, runs_per_group)
  log(f"sweep {config.algo} on {config.env}: {num_real} runs ({len(groups)} group(s) of {runs_per_group}) x "
      f"{num_iterations} iterations x {config.batch_size} samples; device {metadata.device_name()}"
      + (f" x {group_devices}" if group_devices > 1 else "")
      + (f" over {num_processes} processes" if num_processes > 1 else "")
      + (f" (each group stepped as {lanes} runs: padded to split over the processes)" if lanes > runs_per_group
         else ""))
  cost_key = names.threshold_cost(trainer.env.threshold_is_discounted)  # the per-iteration cost in b's unit

  all_metrics: list[dict[str, np.ndarray]] = []   # finished groups
  start_group, restored_state, resumed_step = 0, None, None
  if resume_meta is not None:
    template = jax.eval_shape(jax.vmap(lambda hp: trainer.init(None, hp)), grid.stack_hparams(base, groups[0]))
    if several:  # process 0 reads the checkpoint; every process gets it
      step, leaves, history, meta = multihost.agreed(lambda: _portable_restore(run.restore(template, log=log)),
                                                     "sharing the checkpoint process 0 restored")
      restored = checkpoint.Restored(step=step, state=multihost.from_portable(leaves, template), history=history,
                                     meta=meta)
    else:
      restored = run.restore(template, log=log)
    resumed_step, meta = restored.step, restored.meta
    group, group_iterations = int(meta["group"]), int(meta["group_iterations"])
    all_metrics = [restored.history[saved_policy.group_key(g)] for g in range(group)]
    if group_iterations == num_iterations:
      all_metrics.append(restored.history[saved_policy.group_key(group)])
      start_group = group + 1
    else:
      current = restored.history[saved_policy.group_key(group)]
      start_group, restored_state = group, (_pad_runs(restored.state, lanes), current, group_iterations)
    log(f"resuming from checkpoint step {resumed_step}: group {group + 1}/{len(groups)} at iteration "
        f"{group_iterations}/{num_iterations}")
  hparams = hparam_rows(base, points)
  table = ResultsTable(os.path.join(out_dir, RESULTS), config, points, hparams) if out_dir is not None else None
  reported: set[int] = set()
  position = {"group": start_group, "done": 0 if restored_state is None else restored_state[2]}
  pace = progress.Pace(total=len(groups) * num_iterations)  # its clock starts after the compile, below

  def report(g: int, c: runner.Chunk) -> None:
    """Progress, newly failed runs, results.csv.gz so far, and the group's policies once it is done."""
    position.update(group=g, done=c.done)
    # The summary's statistic (last 100 episodes so far), not the last chunk's: with long episodes a
    # chunk often ends none, and one episode is noise.
    episodes = np.asarray(c.history["episodes_finished"])
    ret = [last_episodes_mean(r, e) for r, e in zip(c.history[names.RETURN_ITER_MEAN], episodes)]
    cost = [last_episodes_mean(v, e) for v, e in zip(c.history[cost_key], episodes)]
    step = g * num_iterations + c.done
    left = "" if step >= pace.total else f", about {progress.format_seconds(pace.left(step))} left"
    log(f"group {g + 1}/{len(groups)} iter {c.done}/{num_iterations}: {names.RETURN_LAST100} {_spread(ret)}, "
        f"{names.last100(cost_key)} {_spread(cost)} ({names.SPREAD_MEANING}), "
        f"nu mean {np.mean(c.metrics['nu'][:, -1]):.3f}, {run.seconds():.0f} s{left}")
    if on_progress is not None:
      on_progress(step / pace.total, pace.left(step))
    for r in np.flatnonzero(np.asarray(c.metrics["nonfinite"])[:, -1]):
      index = g * runs_per_group + int(r)
      if index < num_real and index not in reported:
        reported.add(index)
        failure = find_failures([points[index]], c.history["nonfinite"][r:r + 1])[0]
        log(f"run {index} ({failure['label']}): non-finite {', '.join(failure['quantities'])} at iteration "
            f"{failure['iteration']}; frozen there, the other runs go on")
    if out_dir is not None and writer:  # finished groups in full, the current one up to this iteration
      table.extend(all_metrics + [c.history])
    if out_dir is not None and c.done >= num_iterations:  # before the group's last checkpoint: a resume
      # past this group never comes back here. Each run's final policy, for evaluation (e.g. Table 4).
      if several:  # the gather is a collective: every process comes here
        policies = trim(multihost.gather(jax.jit(jax.vmap(trainer.policy_params))(c.state), "the gather of policies"))
      else:
        policies = jax.device_get(jax.vmap(trainer.policy_params)(c.state))
      if writer:
        outputs.save_params(os.path.join(out_dir, POLICIES_DIR, f"{saved_policy.group_key(g)}.npz"), policies)

  def snapshot(g: int, done: int, current: dict[str, np.ndarray]) -> tuple[int, dict[str, Any], dict[str, Any]]:
    """The checkpoint after `done` iterations of group `g`: every group's metrics so far."""
    history = {saved_policy.group_key(i): m for i, m in enumerate(all_metrics + [current])}
    return g * num_iterations + done, history, {
        "runs_per_group": runs_per_group, "group": g, "group_iterations": done, "num_groups": len(groups),
        "iteration": done}

  def step(state, hp):
    """One chunk; its metrics gathered from every process (where a lost process is noticed) and trimmed."""
    state, metrics = program(state, hp)
    return state, (trim(multihost.gather(metrics)) if several else metrics)

  checkpoint_dir = None if out_dir is None else os.path.join(out_dir, "checkpoints")
  for g in range(start_group, len(groups)):
    hp = place(grid.stack_hparams(base, list(groups[g]) + list(groups[g][-1:]) * (lanes - runs_per_group)))
    if restored_state is not None and g == start_group:
      state, history, first = restored_state
      state, history = place(state), [history]  # gathered on the host in the checkpoint: spread over the devices
    else:
      state, history, first = init_runs(hp), [], 0
    if g == start_group:  # the program is compiled and the first state built: the pace is timed from here
      jax.block_until_ready(state)
      pace.start(g * num_iterations + first)
    try:
      segment = run.drive(lambda s, hp=hp: step(s, hp), state, total=num_iterations, chunk=chunk,
                          first=first, history=history, axis=1, final=g == len(groups) - 1,
                          on_chunk=functools.partial(report, g), snapshot=functools.partial(snapshot, g))
    except multihost.PeerLost as lost:
      run.close()
      saved = run.last_saved_step if run.last_saved_step is not None else resumed_step
      newest = ("no checkpoint was written yet: a rerun starts over" if saved is None or not run.saving else
                f"the newest complete checkpoint is step {saved} in {checkpoint_dir}" if writer else
                f"process 0's newest checkpoint is step {saved} (or the one before, had it died writing it) in "
                f"its {checkpoint_dir}")
      raise multihost.PeerLost(
          f"{lost}; stopped after group {position['group'] + 1}/{len(groups)} iteration "
          f"{position['done']}/{num_iterations}; {newest}"
          + ("; run the job again with --resume (on any number of processes) to continue from it"
             if saved is not None and run.saving else "")) from lost
    if segment.end == "stopped":
      run.close()
      resumable = (f"checkpoint step {g * num_iterations + segment.done} in {checkpoint_dir}; "
                   "--resume continues" if run.saving
                   else "no checkpoint (checkpoint_every 0): a rerun with --force starts over")
      raise interrupt.Stopped(f"group {g + 1}/{len(groups)} iteration {segment.done}/{num_iterations} "
                              f"({out_dir}/{RESULTS} holds the iterations so far; {resumable})")
    all_metrics.append(segment.history)
  run.close()
  metrics = _concat_groups(all_metrics, num_real)
  wall = run.seconds()
  result = SweepResult(points=points, hparams=hparams, metrics=metrics, wall_s=wall,
                       compile_s=compile_s, runs_per_group=runs_per_group, traces=traces["count"],
                       failures=find_failures(points, metrics["nonfinite"]), resumed_from_step=resumed_step)
  if out_dir is not None and writer:
    table.extend(all_metrics)  # every row is there already, unless no chunk ran in this process
    write_summary(os.path.join(out_dir, "summary.csv"), config, result.hparams, metrics, result.failures,
                  swept=[*axes, "seed"])
    plot_sweep(os.path.join(out_dir, "curves.png"), config, points, metrics, float(base.cost_threshold),
               trainer.env.threshold_is_discounted)
    outputs.write_json(os.path.join(out_dir, "sweep.json"), outputs.run_manifest(config, {
        "axes": {k: list(v) for k, v in axes.items()}, "seeds": list(seeds), "num_runs": num_real,
        "runs_per_group": runs_per_group, "num_devices": group_devices, "num_processes": num_processes,
        "wall_s": wall, "compile_s": compile_s,
        "wall_s_all_segments": run.elapsed_s(wall),
        "total_samples_all_runs": int(num_real * num_iterations * config.batch_size),
        "resumed_from_step": resumed_step,
        "failures": [{k: v for k, v in f.items() if k != "point"} for f in result.failures]}))
  return result




def _portable_restore(restored: checkpoint.Restored) -> tuple[int, Any, dict[str, Any], dict[str, Any]]:
  """A restored checkpoint as plain picklable data, for `multihost.agreed`."""
  return restored.step, multihost.portable(restored.state), restored.history, restored.meta


def _concat_groups(groups: list[Mapping[str, np.ndarray]], num_real: int) -> dict[str, np.ndarray]:
  return {k: v[:num_real] for k, v in outputs.concat_metrics(groups).items()}  # the padding runs dropped


def _spread(values: Sequence[float]) -> str:
  """'mean [min, max]' over runs (`names.SPREAD_MEANING`), ignoring runs without a finished episode."""
  finite = [v for v in values if math.isfinite(v)]
  if not finite:
    return "n/a (no episode ended)"
  return f"{np.mean(finite):.2f} [{min(finite):.2f}, {max(finite):.2f}]"
