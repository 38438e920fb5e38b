"""Graph-convolution aggregation, two interchangeable backends.

dense:   a normalized adjacency [N, N] times node features [N, F] (a batched matmul under vmap).
segment: jraph-style gather over `senders` and `jax.ops.segment_sum` onto `receivers` [E].
They compute the same thing; which is faster depends on graph size and on the jaxlib release
(segment_sum/scatter has had GPU regressions), so both stay tested and `benchmarks` picks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def gcn_normalize(adjacency: jax.Array) -> jax.Array:
  """Kipf & Welling's D~^-1/2 (A + I) D~^-1/2 of a (weighted) adjacency [N, N] with zero diagonal."""
  a = adjacency + jnp.eye(adjacency.shape[-1], dtype=adjacency.dtype)
  inv_sqrt = jax.lax.rsqrt(jnp.sum(a, axis=-1))
  return a * inv_sqrt[..., :, None] * inv_sqrt[..., None, :]


def gcn_aggregate_dense(norm_adjacency: jax.Array, x: jax.Array) -> jax.Array:
  """[N, N] @ [N, F] -> [N, F]."""
  return jnp.matmul(norm_adjacency, x, precision=jax.lax.Precision.HIGHEST)


def gcn_aggregate_segment(x: jax.Array, senders: jax.Array, receivers: jax.Array,
                          weights: jax.Array | None = None) -> jax.Array:
  """jraph's GraphConvolution aggregation with self-edges and symmetric normalization.

  x [N, F]; senders, receivers int [E] (both directions of each undirected edge, no self-edges);
  weights [E] optional edge weights. Returns [N, F].
  """
  n = x.shape[0]
  self_idx = jnp.arange(n)
  s = jnp.concatenate([senders, self_idx])
  r = jnp.concatenate([receivers, self_idx])
  w = jnp.ones(s.shape, x.dtype) if weights is None else jnp.concatenate([weights, jnp.ones((n,), x.dtype)])
  deg = jax.ops.segment_sum(w, r, num_segments=n)
  inv_sqrt = jax.lax.rsqrt(deg)
  msg = x[s] * (w * inv_sqrt[s])[:, None]
  return jax.ops.segment_sum(msg, r, num_segments=n) * inv_sqrt[:, None]


def dense_edges(n: int) -> tuple[np.ndarray, np.ndarray]:
  """All ordered pairs i != j as (senders, receivers) [N(N-1)]: a static edge list on which a
  time-varying graph is expressed through edge weights A[senders, receivers]."""
  s, r = np.nonzero(1 - np.eye(n, dtype=np.int32))
  return s.astype(np.int32), r.astype(np.int32)
