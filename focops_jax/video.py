"""A video of one evaluation episode (MuJoCo's OpenGL renderer) and a plot of its per-step cost.

    write_episode_video("episode.mp4", task.mj_model, trace, dt, VideoSettings(), overlay=...)
    plot_episode_cost("episode-cost.png", trace, ...)

Frames are drawn with MuJoCo's own rendering calls (what `mujoco.Renderer` does: mjv_updateScene,
mjr_render, mjr_readPixels into an offscreen buffer) plus `mjr_overlay` for the running return and cost.
The OpenGL backend is chosen when the video is made, from MUJOCO_GL (default "egl", which runs headless on
NVIDIA GPUs and on CPU through Mesa; "osmesa" needs libOSMesa; "glfw" needs a display), so it does not
depend on what `import mujoco` picked. .mp4 needs the imageio-ffmpeg package (in requirements.lock);
.gif is written with Pillow.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import math
import os
import warnings
from typing import Any, Callable

import numpy as np

GL_BACKENDS = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw"}
VIDEO_SUFFIXES = (".mp4", ".gif")


class RenderError(RuntimeError):
  """No OpenGL context or no video writer: the message says what to set or install."""


@dataclasses.dataclass(frozen=True)
class VideoSettings:
  width: int = 640
  height: int = 480
  max_fps: float = 60.0  # frames are skipped to stay at or below this (hopper's control rate is 125 Hz)

  def __post_init__(self):
    for name in ("width", "height"):
      value = getattr(self, name)
      if not (isinstance(value, int) and 16 <= value <= 4096 and value % 2 == 0):
        raise ValueError(f"--video-{name}: expected an even integer in [16, 4096] (H.264 needs even sizes), "
                         f"got {value!r}")
    if not (math.isfinite(self.max_fps) and self.max_fps > 0):
      raise ValueError(f"max_fps must be > 0, got {self.max_fps!r}")


def check_video_path(path: str) -> str:
  suffix = os.path.splitext(path)[1].lower()
  if suffix not in VIDEO_SUFFIXES:
    raise ValueError(f"--video: expected a path ending in {' or '.join(VIDEO_SUFFIXES)}, got {path!r}")
  if suffix == ".mp4":
    try:
      import imageio_ffmpeg  # noqa: F401
    except ImportError:
      raise ValueError("--video: writing .mp4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg, "
                       "pinned in requirements.lock); or give a .gif path") from None
  return path


def cost_plot_path(video_path: str) -> str:
  return os.path.splitext(video_path)[0] + "-cost.png"


def gl_backend() -> str:
  backend = os.environ.get("MUJOCO_GL", "").strip().lower() or "egl"
  if backend not in GL_BACKENDS:
    raise RenderError(f"MUJOCO_GL={backend!r}: rendering a video needs one of {', '.join(GL_BACKENDS)} "
                      "(egl for headless machines)")
  return backend


def _open_gl_context(width: int, height: int) -> Any:
  backend = gl_backend()
  try:
    context = importlib.import_module(GL_BACKENDS[backend]).GLContext(width, height)
    context.make_current()
  except Exception as error:  # noqa: BLE001 - any GL failure becomes one clear message
    raise RenderError(f"cannot open an OpenGL context with MUJOCO_GL={backend} ({type(error).__name__}: {error}). "
                      "Headless machines need MUJOCO_GL=egl (NVIDIA driver, or Mesa's libEGL on CPU) or "
                      "MUJOCO_GL=osmesa (libOSMesa); glfw needs a display") from None
  return context


class FrameRenderer:
  """Offscreen frames of `model` at given (qpos, qvel), a camera tracking the root body, text top left."""

  def __init__(self, model: Any, settings: VideoSettings):
    import mujoco

    self._mujoco = mujoco
    model = copy.deepcopy(model)  # the framebuffer size is a model setting; leave the task's model alone
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, settings.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, settings.height)
    self.model, self.data = model, mujoco.MjData(model)
    self._gl = _open_gl_context(settings.width, settings.height)
    self._context = None
    try:
      self._scene = mujoco.MjvScene(model, maxgeom=10000)
      font = mujoco.mjtFontScale.mjFONTSCALE_150 if settings.height >= 720 else mujoco.mjtFontScale.mjFONTSCALE_100
      self._context = mujoco.MjrContext(model, font.value)
      mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
    except Exception:
      self.close()
      raise
    self._rect = mujoco.MjrRect(0, 0, settings.width, settings.height)
    self._option, self._perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
    self._camera = mujoco.MjvCamera()
    self._camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    self._camera.trackbodyid = 1  # the root body (torso) of every task
    self._camera.distance = 1.0 * float(model.stat.extent)
    self._camera.elevation, self._camera.azimuth = -20.0, 90.0  # from the side: the planar robots move along x
    self._pixels = np.empty((settings.height, settings.width, 3), np.uint8)

  def render(self, qpos: np.ndarray, qvel: np.ndarray, text_left: str = "", text_right: str = "") -> np.ndarray:
    mujoco = self._mujoco
    self._gl.make_current()
    self.data.qpos[:], self.data.qvel[:] = qpos, qvel
    mujoco.mj_forward(self.model, self.data)
    mujoco.mjv_updateScene(self.model, self.data, self._option, self._perturb, self._camera,
                           mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
    mujoco.mjr_render(self._rect, self._scene, self._context)
    if text_left or text_right:
      mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL.value, mujoco.mjtGridPos.mjGRID_TOPLEFT.value, self._rect,
                         text_left, text_right, self._context)
    mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
    return np.flipud(self._pixels).copy()  # OpenGL's rows start at the bottom

  def close(self) -> None:
    if self._context is not None:
      self._context.free()
      self._context = None
    if self._gl is not None:
      self._gl.free()
      self._gl = None


def frame_stride(dt: float, max_fps: float) -> int:
  return max(1, math.ceil((1.0 / dt) / max_fps))


def _writer(path: str, fps: float) -> tuple[Callable[[np.ndarray], None], Callable[[], None]]:
  import imageio.v2 as imageio

  if path.lower().endswith(".mp4"):
    writer = imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1,
                                ffmpeg_log_level="error")
    return writer.append_data, writer.close
  frames: list[np.ndarray] = []
  return frames.append, lambda: imageio.mimsave(path, frames, format="GIF", duration=1000.0 / fps, loop=0)


def write_episode_video(path: str, model: Any, trace: dict[str, np.ndarray], dt: float, settings: VideoSettings,
                        overlay: Callable[[int], tuple[str, str]]) -> dict[str, Any]:
  """Frames of the trace's steps while the episode runs (every `frame_stride`-th), `overlay(t)` giving the
  (labels, values) text of step t; written to a temporary file, then moved to `path`."""
  steps = np.flatnonzero(np.asarray(trace["alive"], bool))
  stride = frame_stride(dt, settings.max_fps)
  fps = 1.0 / (dt * stride)
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  base, suffix = os.path.splitext(os.path.basename(path))
  tmp = os.path.join(folder, f".tmp-{os.getpid()}-{base}{suffix}")
  renderer = FrameRenderer(model, settings)
  try:
    with warnings.catch_warnings():
      # imageio starts ffmpeg as a subprocess (fork, then exec at once): JAX's fork warning does not apply.
      warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
      append, finish = _writer(tmp, fps)
      count = 0
      for t in steps[::stride]:
        left, right = overlay(int(t))
        append(renderer.render(trace["qpos"][t], trace["qvel"][t], left, right))
        count += 1
      finish()
    os.replace(tmp, path)
  finally:
    renderer.close()
    if os.path.exists(tmp):
      os.unlink(tmp)
  return {"path": path, "frames": count, "fps": fps, "steps": int(steps.size), "gl_backend": gl_backend()}


def plot_episode_cost(path: str, trace: dict[str, np.ndarray], *, threshold: float, threshold_is_discounted: bool,
                      cost_discount: float, episode_length: int, title: str) -> None:
  """Per-step cost with the per-step rate that spends exactly b over a full episode (the speed limit the
  bound amounts to in the paper's mode), and the running episode cost against b itself."""
  import matplotlib

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  alive = np.asarray(trace["alive"], bool)
  cost = np.asarray(trace["cost"], np.float64)[alive]
  steps = np.arange(cost.size)
  weights = cost_discount ** steps if threshold_is_discounted else np.ones_like(cost)
  horizon_weight = ((1.0 - cost_discount ** episode_length) / (1.0 - cost_discount)
                    if threshold_is_discounted and cost_discount < 1.0 else float(episode_length))
  per_step_limit = threshold / horizon_weight
  unit = f"discounted (gamma {cost_discount:g})" if threshold_is_discounted else "undiscounted"
  figure, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
  top.plot(steps, cost, lw=1.0, label="cost per step")
  top.axhline(per_step_limit, color="tab:red", ls="--",
              label=f"constant cost per step that reaches b in a full {episode_length}-step episode: "
              f"{per_step_limit:.4g}")
  top.set_ylabel("cost (speed in the paper's mode)")
  top.legend(loc="upper right", fontsize=8)
  bottom.plot(steps, np.cumsum(weights * cost), lw=1.2, label=f"episode cost so far, {unit}")
  bottom.axhline(threshold, color="tab:red", ls="--", label=f"b = {threshold:g}")
  bottom.set_xlabel("step")
  bottom.set_ylabel("cost so far")
  bottom.legend(loc="lower right", fontsize=8)
  top.set_title(title)
  figure.tight_layout()
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  tmp = os.path.join(folder, f".tmp-{os.getpid()}-{os.path.basename(path)}")
  figure.savefig(tmp, dpi=100, format="png")
  plt.close(figure)
  os.replace(tmp, path)
