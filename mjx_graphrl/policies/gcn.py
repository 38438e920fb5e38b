"""GCN policy: stacked Kipf & Welling graph convolutions (jraph GraphConvolution semantics) with
residual connections.

One parameter set runs on any number of nodes: weights act per node and the graph only enters
through aggregation, so the same params drive a 6-robot or a 100-robot swarm (or any creature).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import flax.linen as nn
import jax
import numpy as np

from mjx_graphrl.config import build_config, check
from mjx_graphrl.policies.base import Policy, PolicyOutput, gather_actions, graph_propagator, static_take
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
  separate_critic: bool = True
  """Give the value its own GCN trunk, so value-loss gradients cannot disturb the policy's features."""

  def __post_init__(self):
    check(self.hidden_size >= 1, f"gcn: hidden_size must be >= 1, got {self.hidden_size}")
    check(self.num_layers >= 1, f"gcn: num_layers must be >= 1, got {self.num_layers}")
    check(self.backend in BACKENDS, f"gcn: unknown backend '{self.backend}'; valid choices: {', '.join(BACKENDS)}")
    activation(self.activation)


class GraphConv(nn.Module):
  """jraph's GraphConvolution with a Dense node update: D^-1/2 (A + I) D^-1/2 (x W + b).

  x [N, F] -> [N, features]; `aggregate` applies the normalized adjacency (either backend).
  """

  features: int

  @nn.compact
  def __call__(self, x: jax.Array, aggregate: Callable[[jax.Array], jax.Array]) -> jax.Array:
    return aggregate(nn.Dense(self.features)(x))


class GCN(nn.Module):
  """nodes [N, F] -> (per-node outputs [N, slots], embeddings [N, H]).

  A Dense node encoder, then `num_layers` GraphConvs, each followed by the activation and a residual
  connection, then a per-node linear output.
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
      h = h + act(GraphConv(self.hidden_size)(h, aggregate))
    return nn.Dense(self.slots)(h), h


class GraphActorCritic(nn.Module):
  """Actor-critic around a node network: actuator-ordered action means, log-std and a pooled value."""

  trunk: nn.Module
  critic_trunk: nn.Module | None
  hidden_size: int
  activation: str
  log_std_init: float
  actuator_nodes: tuple[int, ...]
  actuator_slots: tuple[int, ...]

  @nn.compact
  def __call__(self, nodes, aggregate) -> PolicyOutput:
    node_out, h = self.trunk(nodes, aggregate)
    mean = gather_actions(node_out, np.asarray(self.actuator_nodes), np.asarray(self.actuator_slots))
    if self.critic_trunk is not None:
      _, h = self.critic_trunk(nodes, aggregate)
    value = ValueHead(self.hidden_size, self.activation)(h)
    # One log-std per node output slot (not per actuator) keeps the params independent of graph size.
    log_std = static_take(LogStd(node_out.shape[-1], self.log_std_init)(), np.asarray(self.actuator_slots))
    return PolicyOutput(mean, log_std, value)


def make_gcn_policy(env, **overrides) -> Policy:
  """`policy=gcn` for `env` (the swarm's `obs["adjacency"]` or a creature's static `env.graph`)."""
  cfg = build_config(GCNConfig, overrides, "gcn policy")
  nodes, slots = np.asarray(env.actuator_nodes), np.asarray(env.actuator_slots)
  def trunk(name):
    return GCN(cfg.hidden_size, cfg.num_layers, int(slots.max()) + 1, cfg.activation, name=name)

  module = GraphActorCritic(
    trunk=trunk("actor"), critic_trunk=trunk("critic") if cfg.separate_critic else None,
    hidden_size=cfg.hidden_size, activation=cfg.activation,
    log_std_init=cfg.log_std_init, actuator_nodes=tuple(int(i) for i in nodes),
    actuator_slots=tuple(int(i) for i in slots))

  def init(key, obs):
    return module.init(key, obs["nodes"], graph_propagator(env, obs, "gcn", cfg.backend))

  def apply(params, obs, hidden=()) -> tuple[tuple, PolicyOutput]:
    return hidden, module.apply(params, obs["nodes"], graph_propagator(env, obs, "gcn", cfg.backend))

  return Policy("gcn", init, apply)
