"""Where a run folder's numbers came from: `provenance.json` and `config.toml`.

config.json (outputs.run_manifest) already holds the resolved config, the core package versions, the git
commit and the device. provenance.json adds what it takes to rerun the run and to explain a difference:
the parsed command-line arguments, the preset, the config file (path, SHA-256 and text), every installed
dependency's version, the platform, all devices, and the environment variables that change what XLA
computes. Each start of a run (the first and every --resume) appends an attempt, so a run resumed under
other software says so. config.toml is the resolved config as a file that `--config` reads back.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import os
import platform
import re
from importlib import metadata
from typing import Any

import jax

from focops_jax import outputs, presets
from focops_jax.metadata import device_name, git_commit, versions, write_atomic
from focops_jax.config import TrainConfig

PROVENANCE_FILE = "provenance.json"
CONFIG_TOML = presets.RUN_CONFIG_FILE
# Environment variables that change what XLA/JAX compute or where (flags, precision, visible devices).
ENV_VAR_PATTERN = re.compile(r"^(XLA_|JAX_|TF_CPP_|CUDA_VISIBLE_DEVICES$|NVIDIA_VISIBLE_DEVICES$|MUJOCO_GL$)")
# Besides the project's own requirements: what writes the logs and what jax runs on.
EXTRA_PACKAGES = ("focops-jax", "jaxlib", "jax-cuda13-plugin", "jax-cuda13-pjrt", "tensorboardX", "wandb",
                  "protobuf")


def package_versions() -> dict[str, str]:
  """Installed versions of focops-jax's requirements (every extra) and of EXTRA_PACKAGES."""
  try:
    requirements = metadata.requires("focops-jax") or []
  except metadata.PackageNotFoundError:  # run from a source tree that is not pip-installed
    requirements = []
  names = {re.match(r"[A-Za-z0-9._-]+", r).group(0) for r in requirements} | set(EXTRA_PACKAGES)
  found = dict(versions())
  for name in sorted(names, key=str.lower):
    try:
      found[name] = metadata.version(name)
    except metadata.PackageNotFoundError:
      pass
  return dict(sorted(found.items(), key=lambda item: item[0].lower()))


def config_file_record(path: str | None) -> dict[str, Any] | None:
  if path is None:
    return None
  with open(path, "rb") as f:
    data = f.read()
  return {"path": os.path.abspath(path), "sha256": hashlib.sha256(data).hexdigest(),
          "text": data.decode("utf-8", errors="replace")}


def attempt_record(command: str, args: Any, program: str = "focops") -> dict[str, Any]:
  """This process's start: its arguments and the software and hardware it runs on."""
  arguments = dataclasses.asdict(args) if dataclasses.is_dataclass(args) else dict(args)
  config_file = arguments.get("config")
  return {
      "started_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
      "command": f"{program} {command}",
      "arguments": arguments,
      "preset": presets.chosen_preset(arguments.get("preset"), config_file),
      "config_file": config_file_record(config_file),
      "git_commit": git_commit(),
      "python": platform.python_version(),
      "platform": platform.platform(),
      "versions": package_versions(),
      "device": device_name(),
      "backend": jax.default_backend(),
      "devices": [str(getattr(d, "device_kind", d)) for d in jax.devices()],
      "jax_enable_x64": bool(jax.config.jax_enable_x64),
      "environment": {k: v for k, v in sorted(os.environ.items()) if ENV_VAR_PATTERN.match(k)},
  }


def read_attempts(run_dir: str) -> list[dict[str, Any]]:
  """The folder's recorded starts, oldest first; none where provenance.json is missing or unreadable."""
  try:
    with open(os.path.join(run_dir, PROVENANCE_FILE)) as f:
      return list(json.load(f).get("attempts", []))
  except (OSError, ValueError, AttributeError):
    return []


def record_run(run_dir: str, config: TrainConfig, command: str, args: Any,
               program: str = "focops") -> dict[str, Any]:
  """Write config.toml and provenance.json (this attempt appended to the folder's earlier ones)."""
  attempt = attempt_record(command, args, program)
  path = os.path.join(run_dir, PROVENANCE_FILE)
  attempts = read_attempts(run_dir)  # unreadable: this attempt starts the record again
  doc = {"config": outputs.jsonable(dataclasses.asdict(config)), "attempts": attempts + [outputs.jsonable(attempt)]}
  write_atomic(os.path.join(run_dir, CONFIG_TOML), presets.dump_toml(config, attempt["preset"]))
  outputs.write_json(path, doc)
  return doc
