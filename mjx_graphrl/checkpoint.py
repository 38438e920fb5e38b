"""Checkpoints of whole training states (orbax), one directory per saved step.

The state is stored as its flat list of leaves (by position), skipping zero-size arrays (mjx.Data
has some, and orbax refuses them); `restore` rebuilds the tree from a `like` state of the same
structure, which supplies those empty leaves. In a multi-process run every process calls `save`
(orbax writes once, from process 0, into a directory all of them share) and `restore`.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from mjx_graphrl import multihost
from mjx_graphrl.errors import ConfigError


def _stored(leaves) -> dict[str, np.ndarray]:
  return {f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves) if np.size(x) > 0}


def save(directory: str | Path, step: int, state: Any, keep: int | None = None) -> Path:
  """Write `state` (any pytree of arrays) to <directory>/<step>; returns that path. With `keep`,
  older checkpoints beyond the newest `keep` are deleted."""
  path = Path(directory).absolute() / str(step)
  checkpointer = ocp.StandardCheckpointer()
  checkpointer.save(path, _stored(jax.tree_util.tree_leaves(multihost.to_host(state))), force=True)
  checkpointer.wait_until_finished()
  if keep and multihost.is_main():
    steps = sorted(int(p.name) for p in path.parent.glob("*") if p.name.isdigit())
    for old in steps[:-keep]:
      shutil.rmtree(path.parent / str(old), ignore_errors=True)
  return path


def latest(directory: str | Path) -> Path | None:
  """The checkpoint with the highest step in `directory`, or None."""
  directory = Path(directory)
  steps = sorted(int(p.name) for p in directory.glob("*") if p.name.isdigit()) if directory.exists() else []
  return directory / str(steps[-1]) if steps else None


def restore(path: str | Path, like: Any) -> Any:
  """Read a checkpoint back into the structure (and dtypes) of `like`: arrays, or their shapes alone
  (jax.eval_shape's ShapeDtypeStructs, so that a caller need not build the state to restore it)."""
  like = jax.tree_util.tree_map(
    lambda x: np.zeros(x.shape, x.dtype) if isinstance(x, jax.ShapeDtypeStruct) else x, like)
  with_path, treedef = jax.tree_util.tree_flatten_with_path(multihost.to_host(like))
  leaves = [x for _, x in with_path]
  hint = "was it written with other env, policy or algo settings?"
  try:
    stored = ocp.StandardCheckpointer().restore(Path(path).absolute(), _stored(leaves))
  except ValueError as e:  # orbax: the stored arrays are not those of this state, one by one
    if "tree structures do not match" not in str(e):
      raise
    raise ConfigError(f"checkpoint {path} does not hold this state's {len(_stored(leaves))} arrays: {hint}") from None
  restored = [stored.get(f"leaf_{i:05d}", x) for i, x in enumerate(leaves)]
  # orbax hands back the stored shapes whatever `like` asks for: a mismatch would surface later, in flax.
  for (key, x), r in zip(with_path, restored):
    if np.shape(r) != np.shape(x):
      raise ConfigError(f"checkpoint {path}: {jax.tree_util.keystr(key)} has shape {np.shape(r)} there, "
                        f"{np.shape(x)} in this state: {hint}")
  return jax.tree_util.tree_unflatten(treedef, [np.asarray(r, dtype=np.asarray(x).dtype)
                                                for r, x in zip(restored, leaves)])
