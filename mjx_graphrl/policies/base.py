"""What every policy returns, and how per-node outputs become the env's action vector."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class PolicyOutput(NamedTuple):
  """mean [A]: action mean in actuator order; log_std [A]; value []: the critic's estimate."""

  mean: jax.Array
  log_std: jax.Array
  value: jax.Array


class Policy(NamedTuple):
  """A policy for one env (unbatched; vmap it over envs).

  init(key, obs) -> params
  apply(params, obs, hidden) -> (hidden, PolicyOutput)
  initial_hidden() -> hidden: the recurrent state at an episode start; () for stateless policies.
  Algorithms reset `hidden` to `initial_hidden()` where an episode ends.
  """

  name: str
  init: Callable[[jax.Array, Any], Any]
  apply: Callable[[Any, Any, Any], tuple[Any, PolicyOutput]]
  initial_hidden: Callable[[], Any] = lambda: ()
  recurrent: bool = False


def gather_actions(node_out: jax.Array, actuator_nodes: np.ndarray, actuator_slots: np.ndarray) -> jax.Array:
  """Per-node outputs [N, S] -> actions [A]: actuator a reads node_out[actuator_nodes[a], actuator_slots[a]]."""
  return node_out[jnp.asarray(actuator_nodes), jnp.asarray(actuator_slots)]
