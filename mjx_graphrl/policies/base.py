"""What every policy returns, how per-node outputs become the env's action vector, how recurrent
state is reset, and how an env's graph becomes the operator a graph policy applies."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.errors import ConfigError
from mjx_graphrl.graphs import chebyshev as cheb
from mjx_graphrl.graphs import message_passing as mp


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
  precision: str = "float32"
  """The matmul precision init and apply run at (a key of PRECISIONS), as set by `with_precision`."""


# policy.precision -> what `jax.default_matmul_precision` takes. float32 is the default because the
# GPU's own default (TF32) has silently hurt RL; the bf16 algorithms run on tensor cores (bf16_3x
# splits each float32 into two bf16 parts: far more accurate than TF32). XLA's CPU dot lacks most of them.
PRECISIONS = {"float32": "float32", "bf16_6x": "BF16_BF16_F32_X6", "bf16_3x": "BF16_BF16_F32_X3",
              "bf16": "BF16_BF16_F32", "tf32": "TF32_TF32_F32"}


_WARNED: set[str] = set()


def check_precision(precision: str) -> str:
  """A `policy.precision` name -> the one this backend runs: ConfigError (one line) for an unknown name,
  before anything compiles; on a CPU every choice runs in float32 (with a warning), so one config
  serves both."""
  if precision not in PRECISIONS:
    raise ConfigError(f"unknown policy precision '{precision}'; valid choices: {', '.join(PRECISIONS)}")
  if precision != "float32" and jax.default_backend() == "cpu":
    if precision not in _WARNED:  # once per process: a run builds its policy more than once
      _WARNED.add(precision)
      warnings.warn(f"policy precision '{precision}' applies on GPUs only; on this CPU the policy runs in "
                    "float32", stacklevel=3)
    return "float32"
  return precision


def with_precision(policy: Policy, precision: str) -> Policy:
  """The same policy with every matmul of init and apply (and so of their gradients, which inherit
  it) at `precision`, a key of PRECISIONS; set while tracing, so it holds inside any jit."""
  value = PRECISIONS[precision]

  def init(key, obs):
    with jax.default_matmul_precision(value):
      return policy.init(key, obs)

  def apply(params, obs, hidden=()):
    with jax.default_matmul_precision(value):
      return policy.apply(params, obs, hidden)

  return policy._replace(init=init, apply=apply, precision=precision)


def static_take(x: jax.Array, index: np.ndarray) -> jax.Array:
  """x [M] at a static integer index [A] -> [A]: a slice where the index is a run of consecutive
  positions, a broadcast where it is constant, a tile where it repeats such a run, else a gather.
  A gather's gradient is a scatter-add, and scatters are slow on GPUs in jaxlib 0.10-0.11; a
  slice's gradient is a pad and a broadcast's a sum."""
  index = np.asarray(index, np.int64).reshape(-1)
  if index.size and np.all(np.diff(index) == 1):
    return jax.lax.slice_in_dim(x, int(index[0]), int(index[-1]) + 1)
  if index.size and np.all(index == index[0]):
    return jnp.broadcast_to(x[int(index[0])], index.shape)
  for period in range(2, index.size // 2 + 1):  # a repeated run, e.g. slots (0, 1, 0, 1, ...): a tile
    rows = index.reshape(-1, period) if index.size % period == 0 else None
    if rows is not None and np.all(rows == rows[0]) and np.all(np.diff(rows[0]) == 1):
      return jnp.tile(static_take(x, rows[0]), len(rows))
  return x[jnp.asarray(index)]


def gather_actions(node_out: jax.Array, actuator_nodes: np.ndarray, actuator_slots: np.ndarray) -> jax.Array:
  """Per-node outputs [N, S] -> actions [A]: actuator a reads node_out[actuator_nodes[a], actuator_slots[a]]."""
  flat = np.asarray(actuator_nodes) * node_out.shape[-1] + np.asarray(actuator_slots)
  return static_take(node_out.reshape(-1), flat)


def reset_hidden(policy: Policy, hidden: Any, done: jax.Array) -> Any:
  """Batched recurrent state [B, ...] -> the same, with envs where `done` [B] is set back to
  `policy.initial_hidden()`. Stateless policies pass () through."""
  init = policy.initial_hidden()

  def reset(h, h0):
    d = jnp.reshape(done > 0, done.shape + (1,) * (h.ndim - done.ndim))
    return jnp.where(d, jnp.asarray(h0, h.dtype), h)

  return jax.tree_util.tree_map(reset, hidden, init)


def num_nodes(env) -> int:
  """Nodes of an env's graph, known before any observation: `env.num_nodes` (creatures), the size of
  a static `env.graph`, else `env.num_robots` (the swarm)."""
  if hasattr(env, "num_nodes"):
    return int(env.num_nodes)
  if getattr(env, "graph", None) is not None:
    return int(np.asarray(env.graph.n_node).sum())
  if hasattr(env, "num_robots"):
    return int(env.num_robots)
  return int(np.max(env.actuator_nodes)) + 1


def graph_propagator(env, obs, operator: str, backend: str) -> Callable[[jax.Array], jax.Array]:
  """The graph operator of one env as a function x [N, F] -> [N, F].

  operator: "gcn" (D^-1/2 (A + I) D^-1/2 x) or "cheb" (the scaled Laplacian L^ x of ChebConv).
  backend: "dense" (an [N, N] matmul) or "segment" (gather + segment_sum over an edge list).
  The graph comes from `obs["adjacency"]` [N, N] where it varies per env and step (the swarm), else
  from the env's static `graph` (creatures), whose operator is then a constant of the program.
  """
  if "adjacency" in obs:
    adjacency = obs["adjacency"]
    n = adjacency.shape[-1]
    if backend == "dense":
      return _dense_propagator(operator, adjacency)
    senders, receivers = mp.dense_edges(n)
    return _segment_propagator(operator, senders, receivers, n, mp.edge_weights(adjacency, senders, receivers))
  graph = env.graph
  senders, receivers = mp.without_self_edges(graph.senders, graph.receivers)
  n = int(np.asarray(graph.n_node).sum())
  got = np.shape(obs["nodes"])[0] if "nodes" in obs else n
  if got != n:  # the segment backend would run on, treating the extra nodes as isolated ones
    raise ConfigError(f"this policy was made for an env whose graph has {n} nodes, got an observation of {got}: "
                      "make one per env with make_policy(name, env) (the params carry over)")
  with jax.ensure_compile_time_eval():  # normalize the static graph once, while tracing
    if backend == "dense":
      return _dense_propagator(operator, jnp.asarray(mp.dense_adjacency(senders, receivers, n)))
    return _segment_propagator(operator, senders, receivers, n, None)


class DenseOperator:
  """x [N, F] -> op @ x for an operator op [N, N]. Where op is a constant of the program (a static
  graph), `chebyshev_basis` reads `operator` to build all its terms in one matmul."""

  def __init__(self, op: jax.Array):
    self.operator = op

  def __call__(self, x: jax.Array) -> jax.Array:
    return jnp.matmul(self.operator, x)


def _dense_propagator(operator: str, adjacency: jax.Array) -> Callable[[jax.Array], jax.Array]:
  return DenseOperator(mp.gcn_normalize(adjacency) if operator == "gcn" else cheb.scaled_laplacian(adjacency))


def _segment_propagator(operator: str, senders, receivers, n: int, weights) -> Callable[[jax.Array], jax.Array]:
  s, r = jnp.asarray(senders), jnp.asarray(receivers)
  if operator == "gcn":
    s, r, w = mp.gcn_edges(s, r, n, weights)
  else:
    w = cheb.scaled_laplacian_edges(s, r, n, weights)
  return lambda x: mp.aggregate_segment(x, s, r, w)
