"""Graph-convolution (Kipf & Welling) aggregation, two interchangeable backends.

dense:   a normalized adjacency [N, N] times node features [N, F] (a batched matmul under vmap).
segment: jraph-style gather over `senders` and `jax.ops.segment_sum` onto `receivers` [E].
They compute the same thing; which is faster depends on graph size and on the jaxlib release
(segment_sum/scatter has had GPU regressions), so both stay tested and `benchmarks policies` picks.

Convention shared with `chebyshev.py`: a dense adjacency has A[i, j] = weight of the edge j -> i
(sender j, receiver i), so that aggregation is `A @ x`; edge lists give both directions of an
undirected edge. Matmuls here (and in `chebyshev.py`) run at the caller's
`jax.default_matmul_precision`: a policy sets it from its `precision` setting (float32 by default).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def gcn_normalize(adjacency: jax.Array) -> jax.Array:
  """D_in^-1/2 (A + I) D_out^-1/2 of a (weighted) adjacency [N, N] with zero diagonal.

  D_in holds the receivers' degrees (row sums), D_out the senders' (column sums), as jraph's
  GraphConvolution normalizes; on an undirected graph both are Kipf & Welling's D~.
  """
  a = adjacency + jnp.eye(adjacency.shape[-1], dtype=adjacency.dtype)
  return a * jax.lax.rsqrt(jnp.sum(a, axis=-1))[..., :, None] * jax.lax.rsqrt(jnp.sum(a, axis=-2))[..., None, :]


def gcn_aggregate_dense(norm_adjacency: jax.Array, x: jax.Array) -> jax.Array:
  """[N, N] @ [N, F] -> [N, F]."""
  return jnp.matmul(norm_adjacency, x)


def gcn_edges(senders: jax.Array, receivers: jax.Array, num_nodes: int,
              weights: jax.Array | None = None) -> tuple[jax.Array, jax.Array, jax.Array]:
  """jraph GraphConvolution's normalized edge list: self-edges appended, each edge scaled by
  w / sqrt(d_sender d_receiver). senders, receivers int [E] (no self-edges), weights [E] optional
  (jraph's is the unweighted case). Returns (senders, receivers, norm_weights), each [E + N]."""
  self_idx = jnp.arange(num_nodes, dtype=senders.dtype)
  s = jnp.concatenate([senders, self_idx])
  r = jnp.concatenate([receivers, self_idx])
  w = jnp.ones(s.shape, jnp.float32)
  if weights is not None:
    w = jnp.concatenate([weights, jnp.ones((num_nodes,), weights.dtype)])
  # Self-edges make every degree >= 1, so jraph's max(degree, 1) guard never applies here.
  sender_inv_sqrt = jax.lax.rsqrt(jax.ops.segment_sum(w, s, num_segments=num_nodes))
  receiver_inv_sqrt = jax.lax.rsqrt(jax.ops.segment_sum(w, r, num_segments=num_nodes))
  return s, r, w * sender_inv_sqrt[s] * receiver_inv_sqrt[r]


def aggregate_segment(x: jax.Array, senders: jax.Array, receivers: jax.Array,
                      weights: jax.Array) -> jax.Array:
  """out_i = sum over edges e = (j -> i) of weights[e] x_j: x [N, F], edge arrays [E] -> [N, F]."""
  return jax.ops.segment_sum(x[senders] * weights[:, None], receivers, num_segments=x.shape[0])


def gcn_aggregate_segment(x: jax.Array, senders: jax.Array, receivers: jax.Array,
                          weights: jax.Array | None = None) -> jax.Array:
  """jraph's GraphConvolution aggregation with self-edges and symmetric normalization.

  x [N, F]; senders, receivers int [E] (both directions of each undirected edge, no self-edges);
  weights [E] optional edge weights. Returns [N, F].
  """
  return aggregate_segment(x, *gcn_edges(senders, receivers, x.shape[0], weights))


def dense_edges(n: int) -> tuple[np.ndarray, np.ndarray]:
  """All ordered pairs i != j as (senders, receivers) [N(N-1)]: a static edge list on which a
  time-varying graph is expressed through edge weights A[receivers, senders]."""
  s, r = np.nonzero(1 - np.eye(n, dtype=np.int32))
  return s.astype(np.int32), r.astype(np.int32)


def edge_weights(adjacency: jax.Array, senders: np.ndarray, receivers: np.ndarray) -> jax.Array:
  """The weight of each edge of a static edge list in a dense adjacency [N, N]: [E]."""
  return adjacency[receivers, senders]


def dense_adjacency(senders: np.ndarray, receivers: np.ndarray, n: int,
                    weights: np.ndarray | None = None) -> np.ndarray:
  """Edge list -> dense adjacency [N, N] with A[receiver, sender] = weight (1 if none given)."""
  a = np.zeros((n, n), np.float32)
  np.add.at(a, (np.asarray(receivers), np.asarray(senders)), 1.0 if weights is None else weights)
  return a


def without_self_edges(senders: np.ndarray, receivers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Drop edges i -> i of a static edge list (both convolutions handle the diagonal themselves)."""
  senders, receivers = np.asarray(senders, np.int32), np.asarray(receivers, np.int32)
  keep = senders != receivers
  return senders[keep], receivers[keep]
