"""Communication topologies for N robots, as dense symmetric adjacency matrices [N, N].

Every generator is jittable with N static and draws from a PRNG key, so a vmapped reset gives each
env its own random graph. The diagonal is always zero.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

TOPOLOGIES = ("complete", "cycle", "line", "random", "weak", "disk")
# Topologies whose graph is connected by construction (one component: the whole swarm).
CONNECTED = ("complete", "cycle", "line", "random")


def complete(key: jax.Array, n: int) -> jax.Array:
  del key
  return 1.0 - jnp.eye(n)


def cycle(key: jax.Array, n: int) -> jax.Array:
  del key
  i = jnp.arange(n)
  ring = jnp.zeros((n, n)).at[i, (i + 1) % n].set(1.0)
  return jnp.clip(ring + ring.T, 0.0, 1.0) * (1.0 - jnp.eye(n))


def line(key: jax.Array, n: int) -> jax.Array:
  del key
  return jnp.eye(n, k=1) + jnp.eye(n, k=-1)


def random(key: jax.Array, n: int, edge_prob: float) -> jax.Array:
  """Connected Erdos-Renyi graph: G(n, edge_prob) united with a random spanning tree.

  The tree (node perm[i] joined to a uniformly chosen earlier node perm[j < i]) makes every draw
  connected without rejection sampling, which jit cannot do.
  """
  k_edges, k_perm, k_parent = jax.random.split(key, 3)
  upper = jnp.triu(jax.random.bernoulli(k_edges, edge_prob, (n, n)).astype(jnp.float32), k=1)
  perm = jax.random.permutation(k_perm, n)
  i = jnp.arange(1, n)
  parent_rank = jnp.floor(jax.random.uniform(k_parent, (n - 1,)) * i).astype(jnp.int32)
  tree = jnp.zeros((n, n)).at[perm[1:], perm[parent_rank]].set(1.0)
  adj = upper + upper.T + tree + tree.T
  return jnp.clip(adj, 0.0, 1.0) * (1.0 - jnp.eye(n))


def weak(key: jax.Array, n: int) -> jax.Array:
  """Two disconnected cliques of n // 2 and n - n // 2 robots, members drawn at random."""
  side = jax.random.permutation(key, n) < n // 2
  same = side[:, None] == side[None, :]
  return same.astype(jnp.float32) * (1.0 - jnp.eye(n))


def disk(positions: jax.Array, radius: float) -> jax.Array:
  """r-disk proximity graph of positions [N, 2]: robots closer than `radius` communicate."""
  n = positions.shape[0]
  d2 = jnp.sum((positions[:, None, :] - positions[None, :, :]) ** 2, axis=-1)
  return (d2 < radius**2).astype(jnp.float32) * (1.0 - jnp.eye(n))


def disk_weights(positions: jax.Array, adjacency: jax.Array, radius: float) -> jax.Array:
  """Distance-decaying weights 1 - d / radius on the edges of a disk graph."""
  d = jnp.sqrt(jnp.sum((positions[:, None, :] - positions[None, :, :]) ** 2, axis=-1) + 1e-12)
  return adjacency * jnp.clip(1.0 - d / radius, 0.0, 1.0)


def random_weights(key: jax.Array, adjacency: jax.Array, low: float, high: float) -> jax.Array:
  """Symmetric edge weights drawn uniformly from [low, high] on the edges of `adjacency`."""
  w = jax.random.uniform(key, adjacency.shape, minval=low, maxval=high)
  w = jnp.triu(w, k=1)
  return adjacency * (w + w.T)


def component_labels(adjacency: jax.Array) -> jax.Array:
  """Connected-component label of each node [N] int32: the smallest node index in its component.

  Min-label propagation until nothing changes: diameter-many O(N^2) sweeps (far cheaper than
  log2(N) dense matrix products for the small-diameter graphs a swarm has).
  """
  n = adjacency.shape[0]
  linked = (adjacency > 0) | jnp.eye(n, dtype=bool)

  def sweep(carry):
    labels, _ = carry
    new = jnp.min(jnp.where(linked, labels[None, :], n), axis=1)
    return new, jnp.any(new != labels)

  labels, _ = jax.lax.while_loop(lambda c: c[1], sweep, (jnp.arange(n, dtype=jnp.int32), jnp.array(True)))
  return labels
