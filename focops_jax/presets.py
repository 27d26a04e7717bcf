"""Named presets, user config files (TOML) and the precedence between them and the command line.

    config = resolve(env="ant-speed", preset="fast", config_file="my.toml", flags={"lam": 1.0}).config
    text = dump_toml(config, preset="fast")        # a file that `--config` reads back to the same config

Precedence, lowest first: the preset (applied on top of `paper_config`, so Table 3 and G.2.2 stay the base),
then the config file, then the flags given explicitly. A config file holds `TrainConfig` fields by name plus
an optional `preset`; every key and type is checked before anything is built, and the resulting
`TrainConfig` validates its values as it does for flags. docs/quickstart.md shows the file format.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
import types
import typing
from typing import Any, Iterable, Mapping

from focops_jax.config import TrainConfig, check_fields, ignored_by, paper_config

DEFAULT_ENV = "hopper-speed"
DEFAULT_PRESET = "paper"
RUN_CONFIG_FILE = "config.toml"  # a run folder's resolved config (`dump_toml`), written at each start


@dataclasses.dataclass(frozen=True)
class Preset:
  name: str
  summary: str
  # TrainConfig fields set on top of paper_config(env, algo=...); the same for every env and algorithm.
  overrides: Mapping[str, Any]


PRESETS: dict[str, Preset] = {
    "paper": Preset("paper", "Table 3 of the supplement per algorithm, with G.2.2 on the circle tasks", {}),
    # Brax-style PPO on a GPU: many envs and short unrolls fill the device; large minibatches and few epochs
    # keep the number of sequential gradient steps per iteration small. What each value departs from, and
    # why that matters, is in docs/quickstart.md ("The fast preset").
    "fast": Preset("fast", "GPU throughput: 2048 envs x 32 steps = 65,536 samples per iteration, minibatch "
                   "8192, 4 epochs (departs from the paper's batch structure)",
                   {"num_envs": 2048, "unroll_length": 32, "minibatch_size": 8192, "num_epochs": 4}),
}
PRESET_NAMES = tuple(PRESETS)
PresetName = typing.Literal[PRESET_NAMES]  # the CLI's --preset choices

# Keys a config file may hold: the preset and every TrainConfig field.
FIELD_TYPES: dict[str, Any] = typing.get_type_hints(TrainConfig)
FIELD_NAMES = tuple(field.name for field in dataclasses.fields(TrainConfig))
CONFIG_FILE_KEYS = ("preset",) + FIELD_NAMES


@dataclasses.dataclass(frozen=True)
class Resolved:
  config: TrainConfig
  preset: str | None  # None: not recorded (a run folder's config.json)
  config_file: str | None
  file_values: Mapping[str, Any]  # what the config file set (checked, converted), preset excluded


def check_preset(name: str, where: str = "--preset") -> Preset:
  if name not in PRESETS:
    from focops_jax.field_rules import did_you_mean

    raise ValueError(f"{where}: unknown preset {name!r}{did_you_mean(name, PRESET_NAMES)}; "
                     f"known: {', '.join(PRESET_NAMES)}")
  return PRESETS[name]


def chosen_preset(preset: str | None, config_file: str | None) -> str:
  """The preset a run uses: the flag's, else the config file's `preset`, else paper."""
  if preset is not None:
    return preset
  file_preset = read_config_file(config_file).get("preset") if config_file is not None else None
  return file_preset if file_preset is not None else DEFAULT_PRESET


def chosen_env(env: str | None, config_file: str | None) -> str:
  """The task a run uses: the flag's, else the config file's `env`, else hopper-speed."""
  if env is not None:
    return env
  file_env = read_config_file(config_file).get("env") if config_file is not None else None
  return file_env if file_env is not None else DEFAULT_ENV


def preset_config(name: str, env: str, **overrides) -> TrainConfig:
  """The preset `name` for `env` (algo in `overrides`, default FOCOPS); `overrides` win."""
  return paper_config(env, **{**check_preset(name).overrides, **overrides})


def resolve(*, env: str | None = None, preset: str | None = None, config_file: str | None = None,
            flags: Mapping[str, Any] | None = None) -> Resolved:
  """The TrainConfig of preset < config file < explicit `flags` (TrainConfig fields; None = not given).
  `env` and `preset` are flags too: None takes the file's, else hopper-speed / paper. Raises ValueError
  naming the flag, the file's key or the TrainConfig field."""
  flags = {k: v for k, v in (flags or {}).items() if v is not None}
  unknown = sorted(set(flags) - set(FIELD_NAMES))
  if unknown:
    raise ValueError(f"not TrainConfig fields: {', '.join(unknown)}")
  file_values = read_config_file(config_file) if config_file is not None else {}
  file_preset = file_values.pop("preset", None)
  name = preset if preset is not None else file_preset if file_preset is not None else DEFAULT_PRESET
  check_preset(name, "--preset" if preset is not None else f"{config_file}: preset")
  chosen = {**file_values, **flags}
  check_fields(chosen)  # the values' own rules first: a bad one is refused before the task registry loads MJX
  if env is not None:
    chosen["env"] = env
  chosen.setdefault("env", DEFAULT_ENV)
  config = preset_config(name, **chosen)
  return Resolved(config=config, preset=name, config_file=config_file, file_values=file_values)


def warnings_for(config: TrainConfig, given: Iterable[str], samples_flag: str = "--total-samples") -> list[str]:
  """What a command says, one line each, about the config it resolved: the flags in `given` (TrainConfig
  field names set on its command line) that the algorithm never reads, and a sample budget that is not a
  whole number of iterations (the run stops at the last whole one)."""
  lines = []
  ignored = ignored_by(config.algo, given)
  if ignored:
    lines.append(f"{config.algo} does not use {', '.join('--' + name.replace('_', '-') for name in ignored)}: "
                 "ignored")
  if config.total_samples % config.batch_size:
    lines.append(f"{samples_flag} {config.total_samples:,} is rounded down to whole iterations: "
                 f"{config.num_iterations} x {config.batch_size:,} = {config.num_iterations * config.batch_size:,} "
                 "samples")
  return lines


def run_config(run_dir: str) -> Resolved:
  """The config a run folder was run with: its config.toml, else (a run from before config.toml) the config
  of its config.json. ValueError naming --out where it has neither."""
  path = os.path.join(run_dir, RUN_CONFIG_FILE)
  if os.path.exists(path):
    return resolve(config_file=path)
  if os.path.exists(os.path.join(run_dir, "config.json")):
    from focops_jax.saved_policy import manifest_config

    return Resolved(config=manifest_config(run_dir), preset=None, config_file=None, file_values={})
  raise ValueError(f"--resume: {run_dir} holds no run to resume: no {RUN_CONFIG_FILE} or config.json (is --out "
                   "the run's folder?)")


def resume_config(run: Resolved, *, env: str | None = None, preset: str | None = None,
                  config_file: str | None = None, flags: Mapping[str, Any] | None = None,
                  may_grow: tuple[str, ...] = ()) -> tuple[TrainConfig, list[str]]:
  """The run's config (`run_config`) with what is given now on top (`flags`, None = not given; a config
  file's keys; `env`; `preset`), and each given value that differs from the run's ("lam 1.5 -> 2.0"),
  growth of a `may_grow` field excepted."""
  given = read_config_file(config_file) if config_file is not None else {}
  asked_preset = preset if preset is not None else given.pop("preset", None)
  given.pop("preset", None)
  given.update({k: v for k, v in (flags or {}).items() if v is not None})
  unknown = sorted(set(given) - set(FIELD_NAMES))
  if unknown:
    raise ValueError(f"not TrainConfig fields: {', '.join(unknown)}")
  if env is not None:
    given["env"] = env
  differences = []
  if asked_preset is not None and asked_preset != run.preset:
    check_preset(asked_preset)
    differences.append(f"preset {run.preset or '(not recorded)'} -> {asked_preset}")
  config = run.config.replace(**given)  # validated as any config, aliases resolved
  for name in FIELD_NAMES:
    old, new = getattr(run.config, name), getattr(config, name)
    if old != new and not (name in may_grow and new > old):
      differences.append(f"{name} {old!r} -> {new!r}")
  return config, differences


def refuse_resume(run_dir: str, differences: list[str], may_change: str) -> ValueError:
  """The error of a --resume asked to change what a resumed run cannot: each difference, and what to do."""
  return ValueError(f"--resume: {run_dir} was run with other settings than given here: {'; '.join(differences)}. "
                    f"Leave these out to continue it as it was (--resume reads its {RUN_CONFIG_FILE}); "
                    f"{may_change}; for other settings, start a new run in another --out")


def read_config_file(path: str) -> dict[str, Any]:
  """A TOML config file's keys, each checked against `CONFIG_FILE_KEYS` and its field's type and converted
  (arrays to tuples, ints to floats where the field is a float). Values are checked by TrainConfig."""
  try:
    with open(path, "rb") as f:
      doc = tomllib.load(f)
  except OSError as error:
    raise ValueError(f"--config: cannot read {path}: {error.strerror or error}") from None
  except tomllib.TOMLDecodeError as error:
    raise ValueError(f"--config: {path} is not valid TOML: {error}") from None
  values = {}
  for key, value in doc.items():
    if key not in CONFIG_FILE_KEYS:
      raise ValueError(f"{path}: unknown key {key!r}; valid keys: {', '.join(CONFIG_FILE_KEYS)}")
    values[key] = check_type(key, value, where=path)
  return values


def check_type(key: str, value: Any, where: str) -> Any:
  """`value` converted to field `key`'s type, or a ValueError naming the key and the expected type."""
  kind = str if key == "preset" else FIELD_TYPES[key]
  base = _without_none(kind)
  converted = _convert(base, value)
  if converted is _WRONG:
    raise ValueError(f"{where}: {key} must be {_describe(base)} (TrainConfig.{key}: {_type_name(kind)}), "
                     f"got {value!r} ({type(value).__name__})")
  return converted


def dump_toml(config: TrainConfig, preset: str | None = None) -> str:
  """`config` as a TOML config file that `resolve(config_file=...)` reads back to the same TrainConfig.
  Fields that are None (resolved at run time, e.g. the env's own threshold) cannot be written in TOML and
  are left as comments: on reading, they keep the preset's value, which is None for every preset field
  that a config would leave None."""
  lines = ["# focops-jax training config: `focops train --config FILE` (or `focops sweep --config FILE`).",
           "# Keys are TrainConfig fields (focops_jax/config.py); flags on the command line override them;",
           "# keys left out take the preset's value."]
  if preset is not None:
    check_preset(preset, "dump_toml: preset")
    lines.append(f"preset = {json.dumps(preset)}")
  for name in FIELD_NAMES:
    value = getattr(config, name)
    if value is None:
      lines.append(f"# {name}: unset (None)")
    else:
      lines.append(f"{name} = {_toml_value(_without_none(FIELD_TYPES[name]), value)}")
  return "\n".join(lines) + "\n"


# ---- types: the handful TrainConfig uses (int, float, bool, str, tuple[int, ...], X | None) ----

_WRONG = object()


def _without_none(kind: Any) -> Any:
  """`X | None` -> X (TOML has no null: an optional field is either written as X or left out)."""
  args = [a for a in typing.get_args(kind) if a is not type(None)]
  return args[0] if typing.get_origin(kind) in (typing.Union, types.UnionType) and len(args) == 1 else kind


def _convert(kind: Any, value: Any) -> Any:
  if kind is bool:
    return value if isinstance(value, bool) else _WRONG
  if kind is int:
    return value if isinstance(value, int) and not isinstance(value, bool) else _WRONG
  if kind is float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else _WRONG
  if kind is str:
    return value if isinstance(value, str) else _WRONG
  if typing.get_origin(kind) is tuple:
    item = typing.get_args(kind)[0]
    if not isinstance(value, list):
      return _WRONG
    items = [_convert(item, v) for v in value]
    return _WRONG if any(i is _WRONG for i in items) else tuple(items)
  raise TypeError(f"presets: no TOML conversion for {kind!r}")  # a new TrainConfig field type: add it here


def _describe(kind: Any, plural: bool = False) -> str:
  if plural:
    return {bool: "booleans", int: "integers", float: "numbers", str: "strings"}[kind]
  if typing.get_origin(kind) is tuple:
    return f"an array of {_describe(typing.get_args(kind)[0], plural=True)}"
  return {bool: "a boolean (true/false)", int: "an integer", float: "a number", str: "a string"}[kind]


def _type_name(kind: Any) -> str:
  return kind.__name__ if isinstance(kind, type) else str(kind).replace("typing.", "")


def _toml_value(kind: Any, value: Any) -> str:
  if kind is bool:
    return "true" if value else "false"
  if kind is float:
    value = float(value)
    if math.isnan(value):
      return "nan"
    return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
  if kind is int:
    return str(int(value))
  if kind is str:
    return json.dumps(value)  # a JSON string is a TOML basic string
  if typing.get_origin(kind) is tuple:
    item = typing.get_args(kind)[0]
    return "[" + ", ".join(_toml_value(item, v) for v in value) + "]"
  raise TypeError(f"presets: no TOML form for {kind!r}")
