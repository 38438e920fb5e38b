"""Chebyshev graph filters (ChebConv), as PyTorch Geometric defines them, in two backends.

With "sym" normalization and lambda_max = 2, PyG's scaled Laplacian 2 L / lambda_max - I is
  L^ = -D^-1/2 A D^-1/2   (self-loops removed first; isolated nodes get zero rows),
where D is the weighted degree PyG's `get_laplacian` sums over each node's outgoing edges (on the
undirected graphs used here, the usual degree). The Chebyshev basis of features x [N, F] is
  Tx_0 = x,  Tx_1 = L^ x,  Tx_k = 2 L^ Tx_{k-1} - Tx_{k-2},
and ChebConv is sum_k Tx_k W_k + b. Dense adjacencies follow `message_passing`'s convention
A[i, j] = weight of the edge j -> i.

dense:   L^ [N, N] @ x (a batched matmul under vmap).
segment: gather over senders, scale by the edge's L^ entry, segment_sum onto receivers.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.graphs.message_passing import aggregate_segment


def _inv_sqrt_or_zero(deg: jax.Array) -> jax.Array:
  # PyG masks the inf of an isolated node's 0^-1/2 to 0.
  return jnp.where(deg > 0, jax.lax.rsqrt(jnp.where(deg > 0, deg, 1.0)), 0.0)


def scaled_laplacian(adjacency: jax.Array) -> jax.Array:
  """L^ = -D^-1/2 A D^-1/2 of a (weighted) adjacency [N, N], diagonal removed: [N, N]."""
  a = adjacency * (1.0 - jnp.eye(adjacency.shape[-1], dtype=adjacency.dtype))
  inv_sqrt = _inv_sqrt_or_zero(jnp.sum(a, axis=-2))  # out-degree of each sender (column sums)
  return -a * inv_sqrt[..., :, None] * inv_sqrt[..., None, :]


def scaled_laplacian_edges(senders: jax.Array, receivers: jax.Array, num_nodes: int,
                           weights: jax.Array | None = None) -> jax.Array:
  """The entry of L^ on each edge: -w_e / sqrt(d_sender d_receiver), 0 on self-edges. [E]."""
  w = jnp.ones(senders.shape, jnp.float32) if weights is None else weights
  w = jnp.where(senders == receivers, 0.0, w)
  inv_sqrt = _inv_sqrt_or_zero(jax.ops.segment_sum(w, senders, num_segments=num_nodes))
  return -w * inv_sqrt[senders] * inv_sqrt[receivers]


def propagate_dense(laplacian: jax.Array, x: jax.Array) -> jax.Array:
  """L^ [N, N] @ x [N, F] -> [N, F]."""
  return jnp.matmul(laplacian, x)


def propagate_segment(x: jax.Array, senders: jax.Array, receivers: jax.Array,
                      laplacian_weights: jax.Array) -> jax.Array:
  """L^ x from an edge list: x [N, F], senders/receivers int [E], laplacian_weights [E] from
  `scaled_laplacian_edges`. Returns [N, F]."""
  return aggregate_segment(x, senders, receivers, laplacian_weights)


def _concrete(value) -> np.ndarray | None:
  """A constant's numpy value; None for None or a traced value (a per-step graph)."""
  if value is None:
    return None
  try:
    return np.asarray(value)
  except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
    return None


def chebyshev_polynomials(laplacian, k: int) -> np.ndarray:
  """T_1(L^), ..., T_{K-1}(L^) of a concrete L^ [N, N], stacked [(K-1) * N, N] float32 (computed in
  float64 with the recurrence T_k = 2 L^ T_{k-1} - T_{k-2})."""
  lap = np.asarray(laplacian, np.float64)
  polys = [np.eye(len(lap)), lap]
  for _ in range(2, k):
    polys.append(2.0 * lap @ polys[-1] - polys[-2])
  return np.concatenate(polys[1:k]).astype(np.float32)


def chebyshev_basis(x: jax.Array, propagate: Callable[[jax.Array], jax.Array], k: int) -> jax.Array:
  """[Tx_0, ..., Tx_{K-1}] of x [N, F] -> [K, N, F]; K = 1 uses no neighbours.

  Where `propagate` carries a constant dense `operator` (a static graph), the K - 1 propagated terms
  are one matmul with the precomputed [T_1(L^); ...; T_{K-1}(L^)] instead of K - 1 dependent ones."""
  op = _concrete(getattr(propagate, "operator", None))
  if k > 2 and op is not None:
    rest = jnp.matmul(jnp.asarray(chebyshev_polynomials(op, k)), x)  # [(K-1) N, F]
    return jnp.concatenate([x[None], rest.reshape(k - 1, *x.shape)])
  basis = [x]
  if k > 1:
    basis.append(propagate(x))
  for _ in range(2, k):
    basis.append(2.0 * propagate(basis[-1]) - basis[-2])
  return jnp.stack(basis)


def cheb_conv(weight: jax.Array, bias: jax.Array, basis: jax.Array) -> jax.Array:
  """sum_k basis[k] @ weight[k] + bias: weight [K, F, O], bias [O], basis [K, N, F] -> [N, O]."""
  return jnp.einsum("knf,kfo->no", basis, weight) + bias
