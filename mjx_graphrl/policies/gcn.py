"""GCN policy: stacked Kipf & Welling graph convolutions with residual connections.

One parameter set runs on any number of nodes: weights act per node and the graph only enters
through aggregation, so the same params drive a 6-robot or a 100-robot swarm (or any creature).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.config import build_config, check
from mjx_graphrl.graphs import message_passing as mp
from mjx_graphrl.policies.base import Policy, PolicyOutput, gather_actions
from mjx_graphrl.policies.layers import LogStd, ValueHead, activation

BACKENDS = ("dense", "segment")


@dataclasses.dataclass(frozen=True)
class GCNConfig:
  """Settings of `policy=gcn`."""

  hidden_size: int = 64
  """Width of every node embedding."""
  num_layers: int = 2
  """Number of graph convolutions."""
  activation: str = "relu"
  """Nonlinearity (tanh, relu, swish, elu)."""
  backend: str = "dense"
  """Message passing: dense normalized-adjacency matmul or jraph-style segment sums."""
  log_std_init: float = -0.5
  """Initial log standard deviation of the action distribution."""

  def __post_init__(self):
    check(self.hidden_size >= 1, f"gcn: hidden_size must be >= 1, got {self.hidden_size}")
    check(self.num_layers >= 1, f"gcn: num_layers must be >= 1, got {self.num_layers}")
    check(self.backend in BACKENDS, f"gcn: unknown backend '{self.backend}'; valid choices: {', '.join(BACKENDS)}")
    activation(self.activation)


class GCN(nn.Module):
  """nodes [N, F] -> (per-node outputs [N, slots], embeddings [N, H]).

  Each layer is jraph's GraphConvolution (node update, then symmetric-normalized aggregation with
  self-edges), followed by the activation and a residual connection.
  """

  hidden_size: int
  num_layers: int
  slots: int
  activation: str = "relu"

  @nn.compact
  def __call__(self, nodes: jax.Array, aggregate: Callable[[jax.Array], jax.Array]):
    act = activation(self.activation)
    h = act(nn.Dense(self.hidden_size)(nodes))
    for _ in range(self.num_layers):
      h = h + act(aggregate(nn.Dense(self.hidden_size)(h)))
    return nn.Dense(self.slots)(h), h


class GraphActorCritic(nn.Module):
  """Actor-critic around a node network: actuator-ordered action means, log-std and a pooled value."""

  trunk: nn.Module
  hidden_size: int
  activation: str
  log_std_init: float
  actuator_nodes: tuple[int, ...]
  actuator_slots: tuple[int, ...]

  @nn.compact
  def __call__(self, nodes, aggregate) -> PolicyOutput:
    node_out, h = self.trunk(nodes, aggregate)
    mean = gather_actions(node_out, np.asarray(self.actuator_nodes), np.asarray(self.actuator_slots))
    value = ValueHead(self.hidden_size, self.activation)(h)
    # One log-std per node output slot (not per actuator) keeps the params independent of graph size.
    log_std = LogStd(node_out.shape[-1], self.log_std_init)()[np.asarray(self.actuator_slots)]
    return PolicyOutput(mean, log_std, value)


def graph_aggregator(env, obs, backend: str) -> Callable[[jax.Array], jax.Array]:
  """The aggregation function for one env's graph: from `obs["adjacency"]` where the graph changes
  per env or per step (the swarm), else from the env's static `graph` (creatures)."""
  if "adjacency" in obs:
    adjacency = obs["adjacency"]
    if backend == "dense":
      norm = mp.gcn_normalize(adjacency)
      return lambda x: mp.gcn_aggregate_dense(norm, x)
    s, r = mp.dense_edges(adjacency.shape[-1])
    w = adjacency[s, r]
    return lambda x: mp.gcn_aggregate_segment(x, jnp.asarray(s), jnp.asarray(r), w)
  graph = env.graph
  senders, receivers = np.asarray(graph.senders), np.asarray(graph.receivers)
  if backend == "dense":
    n = int(np.asarray(graph.n_node).sum())
    adjacency = np.zeros((n, n), np.float32)
    adjacency[receivers, senders] = 1.0
    norm = mp.gcn_normalize(jnp.asarray(adjacency))
    return lambda x: mp.gcn_aggregate_dense(norm, x)
  return lambda x: mp.gcn_aggregate_segment(x, jnp.asarray(senders), jnp.asarray(receivers))


def make_gcn_policy(env, **overrides) -> Policy:
  cfg = build_config(GCNConfig, overrides, "gcn policy")
  nodes, slots = np.asarray(env.actuator_nodes), np.asarray(env.actuator_slots)
  module = GraphActorCritic(
    trunk=GCN(cfg.hidden_size, cfg.num_layers, int(slots.max()) + 1, cfg.activation),
    hidden_size=cfg.hidden_size, activation=cfg.activation,
    log_std_init=cfg.log_std_init, actuator_nodes=tuple(int(i) for i in nodes),
    actuator_slots=tuple(int(i) for i in slots))

  def init(key, obs):
    return module.init(key, obs["nodes"], graph_aggregator(env, obs, cfg.backend))

  def apply(params, obs, hidden=()) -> tuple[tuple, PolicyOutput]:
    return hidden, module.apply(params, obs["nodes"], graph_aggregator(env, obs, cfg.backend))

  return Policy("gcn", init, apply)
