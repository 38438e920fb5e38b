"""Plain frozen dataclass configs: building them from keyword overrides with one-line errors."""

from __future__ import annotations

import dataclasses
import functools
import numbers
import types
import typing
from typing import Any, TypeVar

import numpy as np

from mjx_graphrl.errors import ConfigError

T = TypeVar("T")


def _freeze(value: Any) -> Any:
  """Lists from YAML become tuples so that configs stay hashable (they are static under jit)."""
  if isinstance(value, (list, tuple)):
    return tuple(_freeze(v) for v in value)
  return value


def _is_a(value: Any, kind: Any) -> bool:
  """Whether a config value fits a field's annotation: int (an int or a whole float, not a bool),
  float (any number but a bool), bool, str, tuple[X, ...] / tuple[X, Y] (a tuple of such), X | Y.
  Other annotations accept anything: their own checks see to them."""
  is_bool = isinstance(value, (bool, np.bool_))
  if kind is bool:
    return is_bool
  if kind is int:
    return not is_bool and (isinstance(value, numbers.Integral)
                            or (isinstance(value, numbers.Real) and float(value).is_integer()))
  if kind is float:
    return not is_bool and isinstance(value, numbers.Real)
  if kind is str:
    return isinstance(value, str)
  origin, args = typing.get_origin(kind), typing.get_args(kind)
  if origin in (typing.Union, types.UnionType):
    return any(_is_a(value, a) for a in args)
  if origin is tuple:
    if not isinstance(value, tuple):
      return False
    items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
    return len(items) == len(value) and all(_is_a(v, a) for v, a in zip(value, items))
  return True


def _coerce(value: Any, kind: Any) -> Any:
  """A value that fits `kind` (_is_a), in that kind: a whole float for an int becomes the int (shapes and
  range() take no 8.0), also inside tuples and unions; anything else is returned as it is."""
  if kind is int:
    return int(value)
  origin, args = typing.get_origin(kind), typing.get_args(kind)
  if origin in (typing.Union, types.UnionType):
    return next((_coerce(value, a) for a in args if _is_a(value, a)), value)
  if origin is tuple and isinstance(value, tuple):
    items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
    return tuple(_coerce(v, a) for v, a in zip(value, items))
  return value


def _describe(kind: Any) -> str:
  """How an error names what a field takes: 'an integer', 'a list of numbers', ..."""
  plain = {bool: "true or false", int: "an integer", float: "a number", str: "a name (text)"}
  if kind in plain:
    return plain[kind]
  origin, args = typing.get_origin(kind), typing.get_args(kind)
  if origin in (typing.Union, types.UnionType):
    return " or ".join(_describe(a) for a in args)
  if origin is tuple:
    item = {bool: "true/false", int: "integers", float: "numbers", str: "names"}.get(args[0], "values")
    return f"a list of {item}" if len(args) == 2 and args[1] is Ellipsis else f"a list of {len(args)} {item}"
  return str(kind)


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
  return typing.get_type_hints(cls)


def build_config(cls: type[T], overrides: dict[str, Any], what: str) -> T:
  """`cls(**overrides)`, rejecting unknown keys with a ConfigError that lists the valid ones, and a
  value of the wrong kind (text where a number belongs, `maybe` for a switch) with one naming it."""
  names = [f.name for f in dataclasses.fields(cls)]
  unknown = sorted(set(overrides) - set(names))
  if unknown:
    raise ConfigError(f"unknown {what} option(s) {', '.join(unknown)}; valid options: {', '.join(names)}")
  values = {k: _freeze(v) for k, v in overrides.items()}
  kinds = _field_types(cls)
  for k, v in values.items():
    if not _is_a(v, kinds[k]):
      raise ConfigError(f"{what}: {k} must be {_describe(kinds[k])}, got {v!r}")
    values[k] = _coerce(v, kinds[k])
  return cls(**values)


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
