"""Physics profiles: how a task's Gymnasium model is simulated.

    envs_mjx.make("ant-speed", physics="fast")

- `gym`: Gymnasium's XML as shipped (its integrator, every collision it declares), with only the Newton caps
  each task documents. The parity tests against Gymnasium hold for it.
- `fast`: on the tasks whose candidate (`fast_profile`) passed the fidelity gate of docs/envs.md, a cheaper
  model: Euler without implicit joint damping instead of RK4 (one forward pass per substep instead of four),
  Newton with 2 iterations (brax's 1 changed the task), and collisions only between the floor and the geoms
  that touch it in practice (measured: benchmarks/contacts.py, benchmarks/results/contacts.json); on Ant
  (its second candidate) at half the timestep with twice the substeps and 3 Newton iterations, on Walker2d
  (its second candidate) with Newton 3 / 8. On the other tasks `fast` is `gym`'s settings.
- `candidate`: the cheaper model proposed for the task, whether or not it passed the gate (on the tasks that
  passed it is `fast`). It exists so the gate's evidence for a rejected or ungated candidate can be rerun
  by a command; a study should use `gym` or `fast`.
- `candidate2`: a second candidate, on a task whose first one failed the gate (Ant: Euler at half the
  timestep, twice the substeps; HalfCheetah: 8 line-search steps instead of 4; Walker2d: Newton 3 / 8);
  elsewhere the same as `candidate`. A name is never reused for another model, so the runs a rejected
  candidate trained stay reproducible.

A profile is data on the task's config class (`TaskConfig.physics_profiles`, built by `task_profiles`);
`TaskConfig.physics` picks one.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco

PHYSICS = ("gym", "fast", "candidate", "candidate2")
INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}  # the three MJX implements


@dataclasses.dataclass(frozen=True)
class PhysicsProfile:
  """Edits of a loaded MjModel; a None field keeps the XML's value.

  solver_iterations / ls_iterations are the defaults of the task config's fields of the same names (a config
  that sets them wins). substeps: the XML's timestep divided by it and the task's frame skip multiplied by
  it, so the control step dt stays and the integration is finer. floor_geoms: the robot geoms that keep
  colliding, each with the world's geoms (the floor) only; every other robot geom, and every robot-robot pair,
  stops colliding. None keeps the XML's.
  """

  integrator: str | None = None
  solver_iterations: int | None = None
  ls_iterations: int | None = None
  eulerdamp: bool = True  # False: Euler treats joint damping explicitly (no extra solve per substep)
  floor_geoms: tuple[str, ...] | None = None
  substeps: int = 1

  def __post_init__(self):
    if self.integrator is not None and self.integrator not in INTEGRATORS:
      raise ValueError(f"integrator must be None or one of {tuple(INTEGRATORS)}, got {self.integrator!r}")
    for name in ("solver_iterations", "ls_iterations"):
      value = getattr(self, name)
      if value is not None and not (isinstance(value, int) and value > 0):
        raise ValueError(f"{name} must be None or a positive int, got {value!r}")
    if not (isinstance(self.substeps, int) and self.substeps > 0):
      raise ValueError(f"substeps must be a positive int, got {self.substeps!r}")
    if self.floor_geoms is not None:
      object.__setattr__(self, "floor_geoms", tuple(self.floor_geoms))

  def apply(self, model: mujoco.MjModel) -> mujoco.MjModel:
    """Edit `model` in place (integrator, implicit damping, collisions, timestep) and return it; the Newton caps
    are set by `envs_mjx.base.load_mj_model` from the task config, which defaults them to this profile's, and
    the env multiplies its frame skip by `substeps`."""
    model.opt.timestep /= self.substeps
    if self.integrator is not None:
      model.opt.integrator = INTEGRATORS[self.integrator]
    if not self.eulerdamp:
      model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    if self.floor_geoms is not None:
      keep_only_floor_contacts(model, self.floor_geoms)
    return model

  def describe(self) -> dict[str, Any]:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


def geom_names(model: mujoco.MjModel) -> list[str]:
  return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom{i}" for i in range(model.ngeom)]


def keep_only_floor_contacts(model: mujoco.MjModel, floor_geoms: tuple[str, ...]) -> None:
  """Only `floor_geoms` (robot geoms, by name) collide, and only with the world body's geoms.

  MuJoCo collides geoms a, b when (contype_a & conaffinity_b) | (contype_b & conaffinity_a). World geoms get
  bit 1 in both; kept robot geoms contype 0, conaffinity 1 (so they meet world geoms but not each other);
  the other robot geoms 0 / 0. MJX reads these when it builds its static list of candidate pairs."""
  names = geom_names(model)
  robot = [i for i in range(model.ngeom) if model.geom_bodyid[i] != 0]
  unknown = sorted(set(floor_geoms) - {names[i] for i in robot})
  if unknown:
    raise ValueError(f"floor_geoms {unknown} are not robot geoms of this model; its robot geoms: "
                     f"{', '.join(names[i] for i in robot)}")
  for i in range(model.ngeom):
    if model.geom_bodyid[i] == 0:
      model.geom_contype[i] |= 1
      model.geom_conaffinity[i] |= 1
    elif names[i] in floor_geoms:
      model.geom_contype[i], model.geom_conaffinity[i] = 0, 1
    else:
      model.geom_contype[i], model.geom_conaffinity[i] = 0, 0


def colliding_pairs(model: mujoco.MjModel) -> list[tuple[str, str]]:
  """The geom pairs MuJoCo's collision filter lets through (contype/conaffinity, no parent-child or same-body
  pairs unless the model allows them, plus explicit <pair>s): what docs/envs.md lists per profile."""
  names = geom_names(model)
  pairs = set()
  for a in range(model.ngeom):
    for b in range(a + 1, model.ngeom):
      ba, bb = model.geom_bodyid[a], model.geom_bodyid[b]
      if ba == bb:
        continue
      if not ((model.geom_contype[a] & model.geom_conaffinity[b]) or (model.geom_contype[b] & model.geom_conaffinity[a])):
        continue
      # MuJoCo's default filterparent: a body does not collide with its parent (the world's children do).
      if not (model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT):
        pa, pb = model.body_parentid[ba], model.body_parentid[bb]
        if (pa == bb and bb != 0) or (pb == ba and ba != 0):
          continue
      pairs.add(tuple(sorted((names[a], names[b]))))
  for p in range(model.npair):
    pairs.add(tuple(sorted((names[model.pair_geom1[p]], names[model.pair_geom2[p]]))))
  return sorted(pairs)


def fast_profile(floor_geoms: tuple[str, ...] | None, solver_iterations: int = 2,
                 ls_iterations: int = 4, substeps: int = 1) -> PhysicsProfile:
  """The `fast` profile of a robot: Euler without implicit damping (as brax's MJX robots), Newton with 2
  iterations (brax's 1 changed the task: docs/envs.md) and the robot's measured floor-contact geoms (None:
  the XML's collisions)."""
  return PhysicsProfile(integrator="euler", solver_iterations=solver_iterations, ls_iterations=ls_iterations,
                        eulerdamp=False, floor_geoms=floor_geoms, substeps=substeps)


def task_profiles(gym: PhysicsProfile, candidate: PhysicsProfile, passed_gate: bool,
                  candidate2: PhysicsProfile | None = None, candidate2_passed: bool = False
                  ) -> dict[str, PhysicsProfile]:
  """A task's profiles: `fast` is the candidate that passed the fidelity gate (the second one where both are
  given and it passed), else `gym`; `candidate2` is `candidate` where the task has no second one."""
  if candidate2 is None:
    if candidate2_passed:
      raise ValueError("candidate2_passed without a candidate2")
    candidate2 = candidate
  fast = candidate2 if candidate2_passed else candidate if passed_gate else gym
  return {"gym": gym, "fast": fast, "candidate": candidate, "candidate2": candidate2}
