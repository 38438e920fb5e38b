"""Observation statistics: the running update equals numpy's mean/var over everything folded in."""

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_graphrl.algos import normalization as norm


def test_running_stats_match_numpy_over_uneven_batches():
  rng = np.random.default_rng(0)
  batches = [rng.normal(100.0, 3.0, size=(n, 4, 2)).astype(np.float32) for n in (1, 7, 64, 3)]
  stats = norm.init_stats({"nodes": batches[0][0], "adjacency": np.zeros((4, 4))})
  assert set(stats) == {"nodes"}  # the adjacency is not normalized
  for b in batches:
    stats = norm.update_stats(stats, {"nodes": jnp.asarray(b)})
  everything = np.concatenate([b.reshape(-1, 2) for b in batches])
  s = stats["nodes"]
  assert float(s.count) == len(everything)
  np.testing.assert_allclose(s.mean, everything.mean(0), rtol=1e-6)
  np.testing.assert_allclose(s.var, everything.var(0), rtol=1e-3)  # at mean 100: no catastrophic cancellation


def test_normalize_is_the_identity_before_any_update_and_clips_after():
  obs = {"state": jnp.array([1.0, 50.0]), "adjacency": jnp.ones((2, 2))}
  stats = norm.init_stats(obs)
  out = norm.normalize(stats, obs)
  np.testing.assert_array_equal(out["state"], obs["state"])
  stats = norm.update_stats(stats, {"state": jnp.array([[0.0, 0.0], [2.0, 2.0]])})  # mean 1, std 1
  out = norm.normalize(stats, obs, clip=5.0)
  assert out["state"].tolist() == pytest.approx([0.0, 5.0], abs=1e-4)
  assert out["adjacency"] is obs["adjacency"]
