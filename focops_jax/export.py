"""Export a trained policy as plain arrays that `focops_jax/numpy_policy.py` (NumPy only) acts with.

    policy = numpy_policy_from_saved(load_saved_policy("runs/hopper"))
    write_policy("policy.npz", policy, env="hopper-speed", algo="focops")

The flax parameters of `networks.GaussianPolicy` map one to one: MLPTorso_0/Dense_i -> hidden_i (tanh),
the top-level Dense_0 -> the mean head, log_std as is; the observation normaliser's resolved mean and std
(`Trainer.policy_params`) and the config's obs_clip go beside them.
"""

from __future__ import annotations

import os
import re
from typing import Any

import numpy as np

from focops_jax.numpy_policy import NumpyPolicy
from focops_jax.saved_policy import SavedPolicy


def _layer_index(name: str) -> int:
  match = re.fullmatch(r"Dense_(\d+)", name)
  if match is None:
    raise ValueError(f"unexpected layer {name!r} in the policy parameters")
  return int(match.group(1))


def numpy_policy_from_params(arrays: dict[str, Any], obs_clip: float) -> NumpyPolicy:
  """`Trainer.policy_params`-shaped arrays ({"policy": flax params, "obs_mean", "obs_std"}) as a NumpyPolicy."""
  params = arrays["policy"]["params"]
  f32 = lambda x: np.asarray(x, np.float32)
  torso = params.get("MLPTorso_0", {})
  hidden = tuple((f32(torso[name]["kernel"]), f32(torso[name]["bias"])) for name in sorted(torso, key=_layer_index))
  heads = [name for name in params if name.startswith("Dense_")]
  if heads != ["Dense_0"] or "log_std" not in params:
    raise ValueError(f"expected one mean head Dense_0 and log_std beside MLPTorso_0, got {sorted(params)}")
  return NumpyPolicy(hidden=hidden, mean_layer=(f32(params["Dense_0"]["kernel"]), f32(params["Dense_0"]["bias"])),
                     log_std=f32(params["log_std"]), obs_mean=f32(arrays["obs_mean"]), obs_std=f32(arrays["obs_std"]),
                     obs_clip=float(obs_clip), activation="tanh")


def numpy_policy_from_saved(saved: SavedPolicy) -> NumpyPolicy:
  return numpy_policy_from_params(saved.arrays, saved.config.obs_clip)


def write_policy(path: str, policy: NumpyPolicy, **labels: str) -> None:
  """The policy's arrays (+ string labels such as env, algo) as an .npz, atomically."""
  arrays = policy.to_arrays()
  arrays.update({name: np.asarray(str(value)) for name, value in labels.items()})
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  tmp = os.path.join(folder, f".tmp-{os.getpid()}-{os.path.basename(path)}")
  try:
    with open(tmp, "wb") as f:
      np.savez(f, **arrays)
    os.replace(tmp, path)
  finally:
    if os.path.exists(tmp):
      os.unlink(tmp)
