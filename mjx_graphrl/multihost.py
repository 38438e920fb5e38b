"""Multi-host runs (`jax.distributed`): the few host-side steps that change when several processes,
each with its own local devices, run one global computation.

Every process runs the same program on the same inputs (SPMD). Inputs the host makes (PRNG keys, a
restored checkpoint) become global replicated arrays with `to_global`; outputs the host reads back
(metrics, the state to checkpoint) come back through `to_host`, which gathers shards held by other
processes. With one process all of these are the plain single-host operations.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from mjx_graphrl.errors import ConfigError


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> None:
  """Join a multi-process run: `jax.distributed.initialize`, before any JAX computation.

  With all three arguments None, JAX detects the cluster (SLURM, Open MPI, Kubernetes, TPU pods);
  otherwise give all three (process 0's host:port, the process count, this process's rank).
  """
  given = [a is not None for a in (coordinator_address, num_processes, process_id)]
  if any(given) and not all(given):
    raise ConfigError("distributed: give coordinator_address, num_processes and process_id together, "
                      "or none of them (cluster auto-detection)")
  if num_processes is not None and not 0 <= process_id < num_processes:
    raise ConfigError(f"distributed: process_id must be in [0, {num_processes}), got {process_id}")
  jax.distributed.initialize(coordinator_address, num_processes, process_id)


def is_main() -> bool:
  """Whether this process writes logs, CSV rows and progress bars (process 0)."""
  return jax.process_index() == 0


def _replicated():
  mesh = jax.sharding.Mesh(np.array(jax.devices()), ("all",))
  return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())


def to_global(tree: Any) -> Any:
  """Host values (equal on every process) as global arrays replicated over all devices; unchanged
  with one process, where jit takes host values as they are."""
  if jax.process_count() == 1:
    return tree
  sharding = _replicated()
  return jax.tree_util.tree_map(lambda x: jax.device_put(np.asarray(x), sharding), tree)


def to_global_like(tree: Any, like: Any) -> Any:
  """Host values (equal on every process) as global arrays laid out as the arrays of `like` are, e.g.
  a restored checkpoint put back on the shardings of the fresh state: a chunk compiled for the fresh
  layout refuses a replicated state once its first call has returned the sharded one. Unchanged with
  one process, where jit takes host values as they are."""
  if jax.process_count() == 1:
    return tree
  return jax.tree_util.tree_map(
    lambda x, ref: jax.make_array_from_callback(np.shape(x), ref.sharding, lambda index: np.asarray(x)[index]),
    tree, like)


def to_host(tree: Any) -> Any:
  """Numpy copies of the global values of `tree` on every process (shards held elsewhere gathered)."""
  if jax.process_count() == 1:
    return jax.device_get(tree)
  from jax.experimental import multihost_utils
  return multihost_utils.process_allgather(tree, tiled=True)


def any_process(flag: bool) -> bool:
  """True on every process where `flag` is true on any (e.g. Ctrl-C reached only one of them), so
  that all processes take the same branch and none waits forever in a collective."""
  if jax.process_count() == 1:
    return bool(flag)
  from jax.experimental import multihost_utils
  return bool(np.any(multihost_utils.process_allgather(np.array([flag]))))
