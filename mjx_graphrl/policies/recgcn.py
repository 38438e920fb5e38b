"""RecGCN policy: PyTorch Geometric Temporal's GConvGRU (a GRU whose gates are Chebyshev graph
convolutions), as seed 001 used it for PPO actor and critic.

One GConvGRU step, with each Cheb a ChebConv of K terms on the scaled Laplacian (graphs/chebyshev.py):
  Z  = sigmoid(Cheb_xz(X) + Cheb_hz(H))
  R  = sigmoid(Cheb_xr(X) + Cheb_hr(H))
  H~ = tanh(Cheb_xh(X) + Cheb_hh(H * R))
  H' = Z * H + (1 - Z) * H~
Params of one cell mirror PyG-Temporal's state_dict: {conv_x_z: {weight [K, F, H], bias [H]}, ...}
(`params_from_pyg_temporal` converts one). Every weight acts per node, so one param set runs on
graphs of any size; the hidden state [N, H] is per env and is reset to zeros where an episode ends.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Mapping

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.config import build_config, check
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.graphs import chebyshev as cheb
from mjx_graphrl.policies.base import Policy, PolicyOutput, gather_actions, graph_propagator, num_nodes, static_take
from mjx_graphrl.policies.layers import MLP, LogStd, activation

BACKENDS = ("dense", "segment")
# PyG-Temporal's six ChebConvs: input (x) or hidden (h) side, for the update (z), reset (r) and
# candidate (h) gates.
CONVS = ("conv_x_z", "conv_h_z", "conv_x_r", "conv_h_r", "conv_x_h", "conv_h_h")


@dataclasses.dataclass(frozen=True)
class RecGCNConfig:
  """Settings of `policy=recgcn`."""

  hidden_size: int = 64
  """H, the width of every node's GConvGRU state (seed 001: 64)."""
  k: int = 6
  """Chebyshev filter size K: each gate sees neighbours up to K - 1 hops away (K = 1: none)."""
  num_layers: int = 1
  """Stacked GConvGRU cells; the hidden state is [N, num_layers * hidden_size]."""
  encoder_size: int = 0
  """Width of a Dense + activation node encoder before the first cell; 0 feeds raw node features."""
  head_sizes: tuple[int, ...] = (64,)
  """Hidden widths of the per-node action head and of the pooled value head."""
  activation: str = "tanh"
  """Nonlinearity of the encoder and heads (tanh, relu, swish, elu)."""
  backend: str = "dense"
  """Laplacian propagation: dense [N, N] matmul or jraph-style segment sums."""
  log_std_init: float = -0.5
  """Initial log standard deviation of the action distribution."""
  separate_critic: bool = True
  """Give the value its own GConvGRU cells (and half of the hidden state), so value-loss gradients
  cannot disturb the policy's features."""

  def __post_init__(self):
    def is_int(v, low):
      return not isinstance(v, bool) and int(v) == v and v >= low

    check(is_int(self.hidden_size, 1), f"recgcn policy: hidden_size must be an integer >= 1, got {self.hidden_size}")
    check(is_int(self.k, 1),
          f"recgcn policy: k (the Chebyshev filter size K) must be an integer >= 1, got {self.k}")
    check(is_int(self.num_layers, 1), f"recgcn policy: num_layers must be an integer >= 1, got {self.num_layers}")
    check(is_int(self.encoder_size, 0),
          f"recgcn policy: encoder_size must be an integer >= 0 (0 = no encoder), got {self.encoder_size}")
    check(all(is_int(h, 1) for h in self.head_sizes),
          f"recgcn policy: head_sizes must be positive integer widths, got {self.head_sizes}")
    check(self.backend in BACKENDS,
          f"recgcn policy: unknown backend '{self.backend}'; valid choices: {', '.join(BACKENDS)}")
    activation(self.activation)


# -- the GConvGRU cell as a pure function ------------------------------------------------------------

def gconv_gru_step(params: Mapping, x: jax.Array, h: jax.Array,
                   propagate: Callable[[jax.Array], jax.Array]) -> jax.Array:
  """One GConvGRU step: x [N, F], h [N, H] -> h' [N, H]; `propagate` applies L^ (either backend)."""
  f, hs = x.shape[-1], h.shape[-1]
  k = params["conv_x_z"]["weight"].shape[0]
  # Z and R read the Chebyshev bases of X and H, and H~ that of X too: one basis of [X, H] serves
  # all five of those convolutions; only Cheb_hh(H * R) needs a basis of its own.
  basis = cheb.chebyshev_basis(jnp.concatenate([x, h], axis=-1), propagate, k)
  w_x = jnp.concatenate([params[c]["weight"] for c in ("conv_x_z", "conv_x_r", "conv_x_h")], axis=-1)
  b_x = jnp.concatenate([params[c]["bias"] for c in ("conv_x_z", "conv_x_r", "conv_x_h")])
  w_h = jnp.concatenate([params[c]["weight"] for c in ("conv_h_z", "conv_h_r")], axis=-1)
  b_h = jnp.concatenate([params[c]["bias"] for c in ("conv_h_z", "conv_h_r")])
  from_x = cheb.cheb_conv(w_x, b_x, basis[..., :f])  # [N, 3H]
  from_h = cheb.cheb_conv(w_h, b_h, basis[..., f:])  # [N, 2H]
  z = jax.nn.sigmoid(from_x[:, :hs] + from_h[:, :hs])
  r = jax.nn.sigmoid(from_x[:, hs:2 * hs] + from_h[:, hs:])
  hh = params["conv_h_h"]
  candidate = jnp.tanh(from_x[:, 2 * hs:] + cheb.cheb_conv(
    hh["weight"], hh["bias"], cheb.chebyshev_basis(h * r, propagate, k)))
  return z * h + (1.0 - z) * candidate


def gconv_gru_apply(params: Mapping, x: jax.Array, senders: jax.Array, receivers: jax.Array,
                    h: jax.Array | None = None, edge_weight: jax.Array | None = None) -> jax.Array:
  """PyG-Temporal's `GConvGRU(F, H, K)(x, edge_index, edge_weight, H=h)` on an edge list.

  x [N, F]; senders, receivers int [E] listing both directions of each undirected edge (PyG's
  edge_index[0] and edge_index[1]); h [N, H] (None: zeros, as PyG); edge_weight [E] optional.
  Returns h' [N, H]. Matmuls run in float32 (not the GPU's TF32 default), as PyTorch's do.
  """
  s, r = jnp.asarray(senders), jnp.asarray(receivers)
  lap_w = cheb.scaled_laplacian_edges(s, r, x.shape[0], edge_weight)
  if h is None:
    h = jnp.zeros((x.shape[0], params["conv_h_z"]["weight"].shape[-1]), x.dtype)
  with jax.default_matmul_precision("float32"):
    return gconv_gru_step(params, x, h, lambda v: cheb.propagate_segment(v, s, r, lap_w))


def params_from_pyg_temporal(state_dict: Mapping, prefix: str = "") -> dict:
  """A GConvGRU `state_dict` (numpy arrays, or CPU tensors) -> params for `gconv_gru_apply`.

  Keys `{prefix}conv_x_z.lins.{k}.weight` [out, in] (torch Linear layout) and `{prefix}conv_x_z.bias`
  [out], and likewise for the other five convs; a missing bias (bias=False) becomes zeros.
  """
  params, ks = {}, set()
  for conv in CONVS:
    pattern = re.compile(re.escape(f"{prefix}{conv}.lins.") + r"(\d+)\.weight$")
    lins = {int(m.group(1)): np.asarray(v, np.float32) for key, v in state_dict.items()
            if (m := pattern.match(key))}
    if not lins or sorted(lins) != list(range(len(lins))):
      raise ConfigError(f"params_from_pyg_temporal: expected keys {prefix}{conv}.lins.0.weight ... "
                        f"{prefix}{conv}.lins.<K-1>.weight, found indices {sorted(lins)}")
    weight = np.stack([lins[i].T for i in range(len(lins))])  # [K, in, out]
    bias = state_dict.get(f"{prefix}{conv}.bias")
    bias = np.zeros(weight.shape[-1], np.float32) if bias is None else np.asarray(bias, np.float32)
    params[conv] = {"weight": jnp.asarray(weight), "bias": jnp.asarray(bias)}
    ks.add(len(lins))
  if len(ks) != 1:
    raise ConfigError(f"params_from_pyg_temporal: the six convs disagree on K: {sorted(ks)}")
  return params


# -- the policy --------------------------------------------------------------------------------------

class ChebWeights(nn.Module):
  """One ChebConv's params {weight [K, in, out], bias [out]}, initialized as PyG does (Glorot, zeros)."""

  in_features: int
  out_features: int
  k: int

  @nn.compact
  def __call__(self) -> dict:
    init = nn.initializers.glorot_uniform(in_axis=-2, out_axis=-1, batch_axis=0)
    return {"weight": self.param("weight", init, (self.k, self.in_features, self.out_features)),
            "bias": self.param("bias", nn.initializers.zeros, (self.out_features,))}


class GConvGRUCell(nn.Module):
  """x [N, F], h [N, H] -> h' [N, H]; its params have `params_from_pyg_temporal`'s layout."""

  hidden_size: int
  k: int

  @nn.compact
  def __call__(self, x: jax.Array, h: jax.Array, propagate: Callable[[jax.Array], jax.Array]) -> jax.Array:
    params = {c: ChebWeights(x.shape[-1] if "_x_" in c else self.hidden_size, self.hidden_size, self.k,
                             name=c)() for c in CONVS}
    return gconv_gru_step(params, x, h, propagate)


class RecGCN(nn.Module):
  """(nodes [N, F], hidden [N, T * L * H]) -> (hidden', PolicyOutput): per tower an optional encoder and
  L GConvGRU cells, a per-node action head (outputs [N, slots] mapped to actuators) and a mean-pooled value.
  T = 2 towers when the critic has its own cells (actor state first), else 1."""

  cfg: RecGCNConfig
  slots: int
  actuator_nodes: tuple[int, ...]
  actuator_slots: tuple[int, ...]

  @nn.compact
  def __call__(self, nodes: jax.Array, hidden: jax.Array, propagate) -> tuple[jax.Array, PolicyOutput]:
    cfg, act = self.cfg, activation(self.cfg.activation)
    towers = 2 if cfg.separate_critic else 1
    states = jnp.split(hidden, towers * cfg.num_layers, axis=-1)

    def tower(prefix, x, states):
      if cfg.encoder_size:  # each tower its own: a shared encoder would carry value gradients to the actor
        x = act(nn.Dense(cfg.encoder_size, name=f"{prefix}encoder")(x))
      outs = []
      for i, h in enumerate(states):
        x = GConvGRUCell(cfg.hidden_size, cfg.k, name=f"{prefix}cell_{i}")(x, h, propagate)
        outs.append(x)
      return x, outs

    x_actor, new_hidden = tower("", nodes, states[:cfg.num_layers])
    x_critic = x_actor
    if cfg.separate_critic:
      x_critic, critic_hidden = tower("critic_", nodes, states[cfg.num_layers:])
      new_hidden += critic_hidden
    node_out = MLP((*cfg.head_sizes, self.slots), cfg.activation, name="actor")(x_actor)
    slots = np.asarray(self.actuator_slots)
    mean = gather_actions(node_out, np.asarray(self.actuator_nodes), slots)
    # Mean pooling keeps the value's scale independent of the number of nodes.
    value = MLP((*cfg.head_sizes, 1), cfg.activation, name="critic")(jnp.mean(x_critic, axis=0))[0]
    # One log-std per node output slot (not per actuator) keeps the params independent of graph size.
    log_std = static_take(LogStd(self.slots, cfg.log_std_init)(), slots)
    return jnp.concatenate(new_hidden, axis=-1), PolicyOutput(mean, log_std, value)


def make_recgcn_policy(env, **overrides) -> Policy:
  """`policy=recgcn` for `env`; hidden state [N, towers * num_layers * hidden_size] (towers = 2 with a
  separate critic), zeros at episode start."""
  cfg = build_config(RecGCNConfig, overrides, "recgcn policy")
  nodes, slots = np.asarray(env.actuator_nodes), np.asarray(env.actuator_slots)
  module = RecGCN(cfg, int(slots.max()) + 1, tuple(int(i) for i in nodes), tuple(int(i) for i in slots))
  width = (2 if cfg.separate_critic else 1) * cfg.num_layers * cfg.hidden_size
  n = num_nodes(env)

  def initial_hidden() -> jax.Array:
    return jnp.zeros((n, width), jnp.float32)

  def init(key, obs):
    hidden = jnp.zeros((obs["nodes"].shape[0], width), jnp.float32)
    return module.init(key, obs["nodes"], hidden, graph_propagator(env, obs, "cheb", cfg.backend))

  def apply(params, obs, hidden) -> tuple[jax.Array, PolicyOutput]:
    propagate = graph_propagator(env, obs, "cheb", cfg.backend)  # first: it checks the observation's N
    expected = (obs["nodes"].shape[0], width)
    if getattr(hidden, "shape", None) != expected:
      raise ValueError(f"recgcn is recurrent: hidden must be [N, {width}] = {expected} for one env "
                       f"(start from policy.initial_hidden()), got {getattr(hidden, 'shape', hidden)}")
    return module.apply(params, obs["nodes"], hidden, propagate)

  return Policy("recgcn", init, apply, initial_hidden, recurrent=True)
