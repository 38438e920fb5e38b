"""Seed 000's decoupled consensus network.

Each robot i forms, from its neighbours only (seed 000 eqs. 1-4):
  M_i   = sum_j A_ij (p_j - p_i) / c        (eqs. 1-2, x and y)
  Phi_i = sum_j A_ij M_j / c                (eqs. 3-4, the neighbours' M: two-hop information)
with c = N - 1 as in the seed (`normalization="n_minus_1"`) or c = 1 (`"sum"`, the default). With the
sum, the expert's map from M_i to the action (u_i = gain M_i) is the same for every N, so a policy trained
on 6 robots can drive 100; the inputs themselves grow with the degree (on a complete graph M_i =
N (mean_j p_j - p_i)), so a large graph feeds the regressors values beyond those seen in training.
Then two regressors shared by all robots, decoupled by axis as in the seed's v2 network:
  u_x,i = f_x(Mx_i, Phi_x,i)   and   u_y,i = f_y(My_i, Phi_y,i).
"""

from __future__ import annotations

import dataclasses
import math

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.config import build_config, check
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.policies.base import Policy, PolicyOutput, gather_actions, static_take
from mjx_graphrl.policies.layers import MLP, LogStd, ValueHead, activation

NORMALIZATIONS = ("sum", "n_minus_1")


@dataclasses.dataclass(frozen=True)
class ConsensusNetConfig:
  """Settings of `policy=consensus`."""

  hidden_sizes: tuple[int, ...] = (32, 32)
  """Hidden widths of each of the x and y regressors."""
  activation: str = "relu"
  """Nonlinearity of the regressors."""
  normalization: str = "sum"
  """Input scaling c: 'sum' (c = 1) or the seed's 'n_minus_1' (c = N - 1)."""
  log_std_init: float = -0.5
  """Initial log standard deviation, for RL on the swarm."""

  def __post_init__(self):
    check(len(self.hidden_sizes) >= 1 and all(h >= 1 for h in self.hidden_sizes),
          f"consensus policy: hidden_sizes must be positive widths, got {self.hidden_sizes}")
    check(self.normalization in NORMALIZATIONS,
          f"consensus policy: unknown normalization '{self.normalization}'; valid choices: {', '.join(NORMALIZATIONS)}")
    activation(self.activation)
    check(math.isfinite(self.log_std_init), f"consensus policy: log_std_init must be finite, got {self.log_std_init}")


def consensus_inputs(offsets: jax.Array, adjacency: jax.Array, normalization: str):
  """offsets [N, 2] = sum_j A_ij (p_j - p_i); adjacency [N, N] -> (M [N, 2], Phi [N, 2])."""
  c = adjacency.shape[-1] - 1.0 if normalization == "n_minus_1" else 1.0
  m = offsets / c
  phi = jnp.matmul(adjacency, m) / c
  return m, phi


class ConsensusNet(nn.Module):
  hidden_sizes: tuple[int, ...]
  activation: str
  normalization: str
  log_std_init: float
  actuator_nodes: tuple[int, ...]
  actuator_slots: tuple[int, ...]

  @nn.compact
  def __call__(self, offsets: jax.Array, adjacency: jax.Array) -> PolicyOutput:
    m, phi = consensus_inputs(offsets, adjacency, self.normalization)
    sizes = (*self.hidden_sizes, 1)
    ux = MLP(sizes, self.activation, name="f_x")(jnp.stack([m[:, 0], phi[:, 0]], axis=-1))
    uy = MLP(sizes, self.activation, name="f_y")(jnp.stack([m[:, 1], phi[:, 1]], axis=-1))
    node_out = jnp.concatenate([ux, uy], axis=-1)
    slots = np.asarray(self.actuator_slots)
    mean = gather_actions(node_out, np.asarray(self.actuator_nodes), slots)
    value = ValueHead(self.hidden_sizes[0], self.activation)(jnp.concatenate([m, phi], axis=-1))
    return PolicyOutput(mean, static_take(LogStd(2, self.log_std_init)(), slots), value)


def make_consensus_policy(env, **overrides) -> Policy:
  cfg = build_config(ConsensusNetConfig, overrides, "consensus policy")
  if not hasattr(env, "expert_action") or not hasattr(env, "num_robots"):
    raise ConfigError("policy=consensus needs the swarm env (env=consensus); use gcn, recgcn or mlp here")
  module = ConsensusNet(cfg.hidden_sizes, cfg.activation, cfg.normalization, cfg.log_std_init,
                        tuple(int(i) for i in env.actuator_nodes), tuple(int(i) for i in env.actuator_slots))

  def init(key, obs):
    return module.init(key, obs["nodes"], obs["adjacency"])

  def apply(params, obs, hidden=()) -> tuple[tuple, PolicyOutput]:
    return hidden, module.apply(params, obs["nodes"], obs["adjacency"])

  return Policy("consensus", init, apply)
