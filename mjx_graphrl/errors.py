"""Bad user input: the one error type, raised before anything is traced or compiled; the check of an
output path; the command-line tools' argument types and parser, whose errors are one line too."""

import argparse
import math


class ConfigError(ValueError):
  """A bad name or value in a config: its message is one line meant for the user."""


def check_output_path(path, what: str, directory: bool = False) -> None:
  """Raise ConfigError unless `path` can be written as a file (or, with directory=True, made a
  directory): a file must not be an existing directory, a directory not an existing file, and no folder
  above it an existing file, and the nearest existing folder writable. Checked before the work whose
  result it holds, not after."""
  import os
  from pathlib import Path

  path = Path(path).expanduser()
  if directory and path.exists() and not path.is_dir():
    raise ConfigError(f"{what}: {path} is a file, not a directory")
  if not directory and path.is_dir():
    raise ConfigError(f"{what}: {path} is a directory, not a file name")
  for parent in path.parents:
    if parent.exists():
      if not parent.is_dir():
        raise ConfigError(f"{what}: cannot write {path}: {parent} is a file, not a directory")
      if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{what}: cannot write {path}: {parent} is not writable")
      return


def positive_int(text: str) -> int:
  """argparse type: a whole number >= 1 (batch sizes, steps, calls), refused with argparse's message.
  Written as train.py's overrides may be: 10000000, 10_000_000 or 1e7 (a float only where whole)."""
  try:
    value = int(text)
  except ValueError:
    try:
      number = float(text)
    except ValueError:
      number = float("nan")
    if not (math.isfinite(number) and number.is_integer()):
      raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    value = int(number)
  if value < 1:
    raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {value}")
  return value


def writable_file(text: str) -> str:
  """argparse type: a file path that can be written (--out, --plot), checked before hours of measuring
  could end in a traceback."""
  try:
    check_output_path(text, "output")
  except ConfigError as e:
    raise argparse.ArgumentTypeError(str(e).removeprefix("output: ")) from None
  return text


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
  """--help keeps the description's own line breaks and names each option's default (lists as typed)."""

  def _get_help_string(self, action):
    text = action.help or ""
    default = action.default
    unset = default is None or default is False or default is argparse.SUPPRESS or default in ([], (), "")
    if action.option_strings and not unset and "default" not in text:
      shown = " ".join(map(str, default)) if isinstance(default, (list, tuple)) else str(default)
      text += f" (default: {shown})".replace("%", "%%")
    return text


class ArgumentParser(argparse.ArgumentParser):
  """argparse for the command-line tools, whose errors are one line (exit 2) as every other refusal
  of bad input here, instead of the usage block argparse prints above them; --help names defaults."""

  def __init__(self, *args, **kwargs):
    kwargs.setdefault("formatter_class", HelpFormatter)
    super().__init__(*args, **kwargs)

  def error(self, message: str):
    self.exit(2, f"error: {message} (see {self.prog} --help)\n")
