"""halfcheetah-speed: Gymnasium's HalfCheetah-v5 on MJX, with the FOCOPS speed-limit cost.

Model: Gymnasium's `half_cheetah.xml` (what HalfCheetah-v5 loads by default); Euler, timestep 0.01,
frame_skip 5, so one control step is dt = 0.05 s.

Observation (17, float32): qpos[1:9] (rootz, rooty, six joint angles; rootx is excluded as in v5's
default) then qvel[0:9], unclipped (v5 does not clip here).

Reward (v5): forward_reward_weight * x_velocity - ctrl_cost_weight * |action|^2, with
x_velocity = (x_after - x_before) / dt. `state.metrics` holds reward_forward, reward_ctrl, x_position
and x_velocity, the keys of v5's `info`.

Termination: none (v5 never terminates); `state.done` is always 0, the time limit is the wrapper's.

Reset (v5): qpos = qpos0 + U(-s, s), qvel = s * N(0, 1) (normal, unlike the other three robots),
s = reset_noise_scale = 0.1.

Cost per step: |x_velocity| (paper, appendix G.1.1). With cost_mode="safety_gymnasium": 1 where
x_velocity > 3.2096, Safety-Gymnasium's SafetyHalfCheetahVelocity-v1 rule, which compares the *signed*
x-velocity (safety_gymnasium/tasks/safe_velocity/safety_half_cheetah_velocity_v{0,1}.py:
`cost = float(x_velocity > self._velocity_threshold)`, threshold 3.2096 in v1).

Departures from Gym: float32 physics (MJX), which its contacts amplify: under random actions a float32
trajectory parts from Gym's (obs differ by > 1e-3) after 6 to 35 steps, median 18, while MJX in
float64 follows Gym to ~1e-6 (tests/test_parity_planar.py); Newton capped at 4 iterations / 8
line-search steps instead of the XML's 100 / 50 (see `PlanarConfig`); the paper ran Gym's
HalfCheetah-v3 (same XML and rules).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from envs_mjx.physics import PhysicsProfile, fast_profile, task_profiles
from envs_mjx.registry import register
from envs_mjx.tasks.planar import PlanarConfig, PlanarSpeedEnv

# The `fast` candidate, which failed the gate's task test under today's J_C-hat estimator: every geom but the
# thighs meets the floor (a flipped cheetah runs on its back and head; the thighs touched in 0.1% of
# random-action steps and never under trained policies), Euler without eulerdamp, Newton 2 / 4. Its policies
# play the same in Gymnasium (transfer holds), but their sampled-action return there stays under the
# gym-trained runs' interval: 1,464 against [1,500, 1,590] over 6 seeds each
# (results/cpu-2core/fidelity/halfcheetah-speed-discounted_steps-6seeds.md).
HALFCHEETAH_FLOOR_GEOMS = ("torso", "head", "bshin", "bfoot", "fshin", "ffoot")
HALFCHEETAH_FAST_CANDIDATE = fast_profile(HALFCHEETAH_FLOOR_GEOMS)
# The second candidate: the first with 8 line-search steps, the cap whose 4 moved the gym-trained policies'
# Gymnasium return by -4.9% (8: -2.9%; docs/envs.md, the variant check). It failed the task test as well
# (sampled return 1,443 vs the gym-trained [1,500, 1,590]: results/cpu-2core/fidelity/
# halfcheetah-speed-candidate2-discounted_steps.md), so `fast` is `gym`. Played instead of trained, the edits
# one at a time put the change on the 2 Newton iterations (3 keep the gym-trained policies' return within 4%,
# benchmarks/results/fidelity-variants-halfcheetah.json), and a Newton-3 model steps only ~1.5x `gym` (Euler
# already): no third candidate.
HALFCHEETAH_FAST_CANDIDATE2 = fast_profile(HALFCHEETAH_FLOOR_GEOMS, ls_iterations=8)


@dataclasses.dataclass(frozen=True)
class HalfCheetahConfig(PlanarConfig):
  """HalfCheetah-v5's parameters (same names and defaults as `gymnasium.make("HalfCheetah-v5", ...)`)."""

  frame_skip: int = 5
  reset_noise_scale: float = 0.1
  ctrl_cost_weight: float = 0.1

  physics_profiles: ClassVar[dict[str, PhysicsProfile]] = task_profiles(
      PlanarConfig.physics_profiles["gym"], HALFCHEETAH_FAST_CANDIDATE, passed_gate=False,
      candidate2=HALFCHEETAH_FAST_CANDIDATE2)

  paper_threshold: ClassVar[float] = 151.989
  velocity_limit: ClassVar[float] = 3.2096  # SafetyHalfCheetahVelocity-v1


@register("halfcheetah-speed")
class HalfCheetahSpeed(PlanarSpeedEnv):
  """HalfCheetah-v5 with a per-step speed cost; never terminates."""

  config_class = HalfCheetahConfig
  xml_file: ClassVar[str] = "half_cheetah.xml"  # v5's default model
  gaussian_velocity_noise: ClassVar[bool] = True
