"""Checkpoints of whole training states (orbax), one directory per saved iteration."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp


def save(directory: str | Path, step: int, state: Any) -> Path:
  """Write `state` (any pytree of arrays) to <directory>/<step>; returns that path."""
  path = Path(directory).absolute() / str(step)
  checkpointer = ocp.StandardCheckpointer()
  checkpointer.save(path, jax.device_get(state), force=True)
  checkpointer.wait_until_finished()
  return path


def latest(directory: str | Path) -> Path | None:
  """The checkpoint with the highest step in `directory`, or None."""
  directory = Path(directory)
  steps = sorted(int(p.name) for p in directory.glob("*") if p.name.isdigit()) if directory.exists() else []
  return directory / str(steps[-1]) if steps else None


def restore(path: str | Path, like: Any) -> Any:
  """Read a checkpoint back into the structure (and dtypes) of `like`."""
  return ocp.StandardCheckpointer().restore(Path(path).absolute(), jax.device_get(like))
