"""Plain frozen dataclass configs: building them from keyword overrides with one-line errors."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

from mjx_graphrl.errors import ConfigError

T = TypeVar("T")


def _freeze(value: Any) -> Any:
  """Lists from YAML become tuples so that configs stay hashable (they are static under jit)."""
  if isinstance(value, (list, tuple)):
    return tuple(_freeze(v) for v in value)
  return value


def build_config(cls: type[T], overrides: dict[str, Any], what: str) -> T:
  """`cls(**overrides)`, rejecting unknown keys with a ConfigError that lists the valid ones."""
  names = [f.name for f in dataclasses.fields(cls)]
  unknown = sorted(set(overrides) - set(names))
  if unknown:
    raise ConfigError(f"unknown {what} option(s) {', '.join(unknown)}; valid options: {', '.join(names)}")
  return cls(**{k: _freeze(v) for k, v in overrides.items()})


def parse_assignments(items: list[str], what: str) -> dict:
  """Command-line `KEY=VALUE` items as a dict, each value read as YAML (3 -> int, 1e-3 -> float, [8, 8]
  -> list); `what` names the flag in the error."""
  import yaml

  out = {}
  for item in items:
    key, sep, value = item.partition("=")
    if not sep or not key:
      raise ConfigError(f"{what} expects KEY=VALUE, got '{item}'")
    out[key] = yaml.safe_load(value)
  return out


def check(condition: bool, message: str) -> None:
  """Raise ConfigError(message) unless condition holds."""
  if not condition:
    raise ConfigError(message)
