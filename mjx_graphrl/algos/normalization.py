"""Running mean/variance of observations (Welford / Chan's parallel update), per feature."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

# Observation entries that are normalized; others (e.g. the swarm's adjacency) pass through.
NORMALIZED_KEYS = ("state", "nodes")


@struct.dataclass
class RunningStats:
  """mean, var [F] over every axis but the last; count scalar."""

  mean: jax.Array
  var: jax.Array
  count: jax.Array


def init_stats(obs: dict) -> dict[str, RunningStats]:
  """Empty statistics for the normalized entries of one env's obs."""
  return {k: RunningStats(jnp.zeros(obs[k].shape[-1:]), jnp.ones(obs[k].shape[-1:]), jnp.zeros(()))
          for k in NORMALIZED_KEYS if k in obs}


def update_stats(stats: dict[str, RunningStats], obs: dict) -> dict[str, RunningStats]:
  """Fold a batch of observations (any leading shape) into the statistics."""
  new = {}
  for k, s in stats.items():
    x = obs[k].reshape(-1, obs[k].shape[-1])
    n = x.shape[0]
    batch_mean, batch_var = jnp.mean(x, axis=0), jnp.var(x, axis=0)
    total = s.count + n
    delta = batch_mean - s.mean
    mean = s.mean + delta * n / total
    m2 = s.var * s.count + batch_var * n + delta**2 * s.count * n / total
    new[k] = RunningStats(mean, m2 / total, total)
  return new


def normalize(stats: dict[str, RunningStats], obs: dict, clip: float = 10.0) -> dict:
  """(x - mean) / std for the normalized entries, clipped to +-clip; identity where count is 0."""
  out = dict(obs)
  for k, s in stats.items():
    z = (obs[k] - s.mean) * jax.lax.rsqrt(s.var + 1e-8)
    out[k] = jnp.where(s.count > 0, jnp.clip(z, -clip, clip), obs[k])
  return out
