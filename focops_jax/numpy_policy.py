"""A trained focops-jax policy in plain NumPy: no JAX, importable on its own (copy this one file anywhere).

    from numpy_policy import load          # or: from focops_jax.numpy_policy import load
    policy = load("policy.npz")            # written by `focops export RUN_DIR policy.npz`
    action = policy.act(obs)               # the mean action (what `focops eval` calls deterministic)
    action = policy.act(obs, deterministic=False, rng=np.random.default_rng(0))

It computes what training computes: obs_n = clip((obs - obs_mean) / obs_std, -obs_clip, obs_clip), then
tanh hidden layers and a linear mean head; the Gaussian's log std is state-independent. Actions are not
clipped (training does not clip them either: MuJoCo clamps ctrl to the actuators' ctrlrange itself).
Everything runs in float32, as the JAX policy does.

The .npz holds plain arrays: `hidden_{i}_kernel` [in, out] / `hidden_{i}_bias` per hidden layer,
`mean_kernel` / `mean_bias`, `log_std` [act], `obs_mean` / `obs_std` [obs], `obs_clip` (scalar),
`activation` ("tanh"), `format_version` (1), and, for the reader, `env` and `algo` (strings).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np

FORMAT_VERSION = 1
_ACTIVATIONS = {"tanh": np.tanh}


@dataclasses.dataclass(frozen=True)
class NumpyPolicy:
  hidden: tuple[tuple[np.ndarray, np.ndarray], ...]  # (kernel [in, out], bias [out]) per hidden layer
  mean_layer: tuple[np.ndarray, np.ndarray]
  log_std: np.ndarray
  obs_mean: np.ndarray
  obs_std: np.ndarray
  obs_clip: float
  activation: str = "tanh"

  def __post_init__(self):
    if self.activation not in _ACTIVATIONS:
      raise ValueError(f"unknown activation {self.activation!r}; known: {', '.join(_ACTIVATIONS)}")
    size = self.obs_mean.shape[-1]
    if self.obs_std.shape != (size,) or self.obs_mean.shape != (size,):
      raise ValueError(f"obs_mean and obs_std must both be [{size}], got {self.obs_mean.shape}, {self.obs_std.shape}")
    for kernel, bias in (*self.hidden, self.mean_layer):
      if kernel.ndim != 2 or bias.shape != (kernel.shape[1],) or kernel.shape[0] != size:
        raise ValueError(f"layer kernel {kernel.shape} / bias {bias.shape} do not chain from input size {size}")
      size = kernel.shape[1]
    if self.log_std.shape != (size,):
      raise ValueError(f"log_std must be [{size}] (the action size), got {self.log_std.shape}")

  @property
  def observation_size(self) -> int:
    return int(self.obs_mean.shape[0])

  @property
  def action_size(self) -> int:
    return int(self.log_std.shape[0])

  @classmethod
  def from_arrays(cls, arrays: Mapping[str, Any]) -> "NumpyPolicy":
    """From the exported arrays (an open .npz or a dict with the same keys)."""
    version = int(np.asarray(arrays["format_version"]))
    if version != FORMAT_VERSION:
      raise ValueError(f"policy file format version {version}, this reader knows version {FORMAT_VERSION}")
    f32 = lambda name: np.asarray(arrays[name], np.float32)
    count = sum(1 for name in arrays if name.startswith("hidden_") and name.endswith("_kernel"))
    hidden = tuple((f32(f"hidden_{i}_kernel"), f32(f"hidden_{i}_bias")) for i in range(count))
    return cls(hidden=hidden, mean_layer=(f32("mean_kernel"), f32("mean_bias")), log_std=f32("log_std"),
               obs_mean=f32("obs_mean"), obs_std=f32("obs_std"), obs_clip=float(np.asarray(arrays["obs_clip"])),
               activation=str(np.asarray(arrays["activation"])))

  def to_arrays(self) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {"format_version": np.asarray(FORMAT_VERSION, np.int32)}
    for i, (kernel, bias) in enumerate(self.hidden):
      arrays[f"hidden_{i}_kernel"], arrays[f"hidden_{i}_bias"] = kernel, bias
    arrays["mean_kernel"], arrays["mean_bias"] = self.mean_layer
    arrays.update(log_std=self.log_std, obs_mean=self.obs_mean, obs_std=self.obs_std,
                  obs_clip=np.asarray(self.obs_clip, np.float32), activation=np.asarray(self.activation))
    return arrays

  def normalize(self, obs: np.ndarray) -> np.ndarray:
    obs = np.asarray(obs, np.float32)
    return np.clip((obs - self.obs_mean) / self.obs_std, -self.obs_clip, self.obs_clip).astype(np.float32)

  def mean_action(self, obs: np.ndarray) -> np.ndarray:
    """The Gaussian's mean for raw observations [..., obs_size] (any leading shape)."""
    activation = _ACTIVATIONS[self.activation]
    x = self.normalize(obs)
    for kernel, bias in self.hidden:
      x = activation(x @ kernel + bias)
    kernel, bias = self.mean_layer
    return (x @ kernel + bias).astype(np.float32)

  def act(self, obs: np.ndarray, deterministic: bool = True, rng: np.random.Generator | None = None) -> np.ndarray:
    """The mean action, or (deterministic=False) a sample mean + exp(log_std) * N(0, 1) drawn from `rng`."""
    mean = self.mean_action(obs)
    if deterministic:
      return mean
    if rng is None:
      raise ValueError("act(deterministic=False) needs rng, e.g. np.random.default_rng(seed)")
    noise = rng.standard_normal(mean.shape).astype(np.float32)
    return (mean + np.exp(self.log_std) * noise).astype(np.float32)


def load(path: str) -> NumpyPolicy:
  """The policy in an .npz written by `focops export`."""
  with np.load(path, allow_pickle=False) as arrays:
    return NumpyPolicy.from_arrays({name: arrays[name] for name in arrays.files})
