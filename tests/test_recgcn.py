"""GConvGRU against a plain numpy implementation of PyG-Temporal's equations, and the recgcn policy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_graphrl.benchmarks.policies import centipede
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.graphs import chebyshev as cheb
from mjx_graphrl.policies import make_policy, reset_hidden
from mjx_graphrl.policies.recgcn import CONVS, gconv_gru_apply, gconv_gru_step, params_from_pyg_temporal

ATOL = 1e-5


def random_state_dict(rng, f, h, k):
  """A GConvGRU(f, h, k) state_dict as PyG-Temporal lays it out: torch Linear weights [out, in]."""
  sd = {}
  for conv in CONVS:
    fin = f if "_x_" in conv else h
    for i in range(k):
      sd[f"{conv}.lins.{i}.weight"] = rng.normal(0, 0.5, (h, fin)).astype(np.float32)
    sd[f"{conv}.bias"] = rng.normal(0, 0.5, (h,)).astype(np.float32)
  return sd


def undirected_edges(rng, n, p=0.35, isolated=True):
  """Both directions of a random undirected graph on n nodes; node n - 1 isolated if asked."""
  a = np.triu(rng.random((n, n)) < p, 1)
  if isolated:
    a[:, n - 1] = a[n - 1, :] = False
  i, j = np.nonzero(a)
  return np.concatenate([i, j]).astype(np.int32), np.concatenate([j, i]).astype(np.int32)


def numpy_gconv_gru(sd, x, senders, receivers, h, k, edge_weight=None):
  """The equations of the issue, straight from the definitions, in float64 numpy."""
  n = len(x)
  a = np.zeros((n, n))
  np.add.at(a, (receivers, senders), 1.0 if edge_weight is None else edge_weight)
  np.fill_diagonal(a, 0.0)
  d = a.sum(0)
  d_inv_sqrt = np.divide(1.0, np.sqrt(d), out=np.zeros(n), where=d > 0)
  lap = -d_inv_sqrt[:, None] * a * d_inv_sqrt[None, :]  # 2 L / lambda_max - I with lambda_max = 2

  def cheb_conv(name, v):
    t = [v, lap @ v]
    while len(t) < k:
      t.append(2 * lap @ t[-1] - t[-2])
    return sum(t[i] @ sd[f"{name}.lins.{i}.weight"].T for i in range(k)) + sd[f"{name}.bias"]

  def sigmoid(v):
    return 1.0 / (1.0 + np.exp(-v))

  z = sigmoid(cheb_conv("conv_x_z", x) + cheb_conv("conv_h_z", h))
  r = sigmoid(cheb_conv("conv_x_r", x) + cheb_conv("conv_h_r", h))
  h_tilde = np.tanh(cheb_conv("conv_x_h", x) + cheb_conv("conv_h_h", h * r))
  return z * h + (1 - z) * h_tilde


@pytest.mark.parametrize("k", [1, 2, 3, 6])
def test_gconv_gru_equals_numpy_equations(k):
  rng = np.random.default_rng(k)
  n, f, hs = 11, 3, 5
  sd = random_state_dict(rng, f, hs, k)
  senders, receivers = undirected_edges(rng, n)
  x = rng.normal(size=(n, f)).astype(np.float32)
  h = rng.normal(size=(n, hs)).astype(np.float32)
  expected = numpy_gconv_gru(sd, x.astype(np.float64), senders, receivers, h.astype(np.float64), k)
  params = params_from_pyg_temporal(sd)
  assert params["conv_h_h"]["weight"].shape == (k, hs, hs)
  out = jax.jit(gconv_gru_apply)(params, x, senders, receivers, h)
  np.testing.assert_allclose(out, expected, atol=ATOL)


def test_gconv_gru_weighted_edges_and_zero_initial_state():
  rng = np.random.default_rng(7)
  n, f, hs, k = 9, 2, 4, 3
  sd = random_state_dict(rng, f, hs, k)
  senders, receivers = undirected_edges(rng, n)
  half = rng.uniform(0.5, 2.0, len(senders) // 2)
  weights = np.concatenate([half, half]).astype(np.float32)  # same weight both directions
  x = rng.normal(size=(n, f)).astype(np.float32)
  expected = numpy_gconv_gru(sd, x.astype(np.float64), senders, receivers, np.zeros((n, hs)), k, weights)
  out = gconv_gru_apply(params_from_pyg_temporal(sd), x, senders, receivers, None, jnp.asarray(weights))
  np.testing.assert_allclose(out, expected, atol=ATOL)


def test_k1_uses_no_neighbours():
  rng = np.random.default_rng(8)
  sd = random_state_dict(rng, 3, 4, 1)
  senders, receivers = undirected_edges(rng, 8, p=0.6, isolated=False)
  x, h = rng.normal(size=(8, 3)).astype(np.float32), rng.normal(size=(8, 4)).astype(np.float32)
  params = params_from_pyg_temporal(sd)
  with_graph = gconv_gru_apply(params, x, senders, receivers, h)
  no_edges = gconv_gru_apply(params, x, np.zeros(0, np.int32), np.zeros(0, np.int32), h)
  np.testing.assert_allclose(with_graph, no_edges, atol=ATOL)
  sd2 = random_state_dict(np.random.default_rng(8), 3, 4, 2)
  assert not np.allclose(gconv_gru_apply(params_from_pyg_temporal(sd2), x, senders, receivers, h),
                         gconv_gru_apply(params_from_pyg_temporal(sd2), x, np.zeros(0, np.int32),
                                         np.zeros(0, np.int32), h), atol=1e-3)


def test_gconv_gru_permutation_equivariant():
  rng = np.random.default_rng(9)
  n = 10
  params = params_from_pyg_temporal(random_state_dict(rng, 3, 4, 3))
  senders, receivers = undirected_edges(rng, n, isolated=False)
  x, h = rng.normal(size=(n, 3)).astype(np.float32), rng.normal(size=(n, 4)).astype(np.float32)
  perm = rng.permutation(n)
  inv = np.argsort(perm)
  out = gconv_gru_apply(params, x, senders, receivers, h)
  out_p = gconv_gru_apply(params, x[perm], inv[senders], inv[receivers], h[perm])
  np.testing.assert_allclose(out_p, np.asarray(out)[perm], atol=ATOL)


def test_chebyshev_dense_and_segment_agree():
  rng = np.random.default_rng(10)
  n = 9
  senders, receivers = undirected_edges(rng, n)
  w = rng.uniform(0.5, 1.5, len(senders)).astype(np.float32)
  a = np.zeros((n, n), np.float32)
  a[receivers, senders] = w
  x = jnp.asarray(rng.normal(size=(n, 4)), jnp.float32)
  lap = cheb.scaled_laplacian(jnp.asarray(a))
  lap_w = cheb.scaled_laplacian_edges(jnp.asarray(senders), jnp.asarray(receivers), n, jnp.asarray(w))
  dense = cheb.chebyshev_basis(x, lambda v: cheb.propagate_dense(lap, v), 5)
  segment = cheb.chebyshev_basis(x, lambda v: cheb.propagate_segment(v, senders, receivers, lap_w), 5)
  assert dense.shape == (5, n, 4)
  np.testing.assert_allclose(dense, segment, atol=ATOL)
  np.testing.assert_array_equal(np.asarray(lap)[n - 1], 0.0)  # the isolated node has no Laplacian row
  # A constant operator: all terms from the precomputed polynomials in one matmul, also under jit
  # (where the Laplacian stays a constant) and for every K.
  from mjx_graphrl.policies.base import DenseOperator

  for k in (1, 2, 3, 6):
    chain = cheb.chebyshev_basis(x, lambda v: cheb.propagate_dense(lap, v), k)
    for basis in (cheb.chebyshev_basis(x, DenseOperator(lap), k),
                  jax.jit(lambda v, k=k: cheb.chebyshev_basis(v, DenseOperator(lap), k))(x)):
      assert basis.shape == (k, n, 4)
      np.testing.assert_allclose(basis, chain, atol=ATOL)
  assert str(jax.make_jaxpr(lambda v: cheb.chebyshev_basis(v, DenseOperator(lap), 6))(x)).count("dot_general") == 1
  # A per-step (traced) operator falls back to the recurrence.
  traced = jax.jit(lambda v, op: cheb.chebyshev_basis(v, DenseOperator(op), 6))(x, lap)
  np.testing.assert_allclose(traced, cheb.chebyshev_basis(x, lambda v: cheb.propagate_dense(lap, v), 6), atol=ATOL)
  np.testing.assert_allclose(cheb.chebyshev_polynomials(lap, 3)[n:] @ np.asarray(x),
                             2 * np.asarray(lap) @ np.asarray(lap) @ np.asarray(x) - np.asarray(x), atol=ATOL)


def test_params_from_pyg_temporal_rejects_bad_state_dicts():
  sd = random_state_dict(np.random.default_rng(11), 2, 3, 2)
  bad = {key: v for key, v in sd.items() if key != "conv_h_r.lins.0.weight"}
  with pytest.raises(ConfigError, match="conv_h_r"):
    params_from_pyg_temporal(bad)
  extra = {**sd, "conv_x_z.lins.2.weight": sd["conv_x_z.lins.0.weight"]}
  with pytest.raises(ConfigError, match="disagree on K"):
    params_from_pyg_temporal(extra)
  prefixed = params_from_pyg_temporal({f"recurrent.{key}": v for key, v in sd.items()}, prefix="recurrent.")
  np.testing.assert_array_equal(prefixed["conv_x_z"]["weight"][1], sd["conv_x_z.lins.1.weight"].T)


def test_policy_cell_is_gconv_gru_apply():
  """The policy's cell params have the PyG layout: its new hidden state is gconv_gru_apply's."""
  env = centipede(6)
  policy = make_policy("recgcn", env, k=3, hidden_size=8, backend="dense", separate_critic=False)
  x = jax.random.normal(jax.random.PRNGKey(0), (env.num_nodes, 3))
  params = jax.jit(policy.init)(jax.random.PRNGKey(1), {"nodes": x})
  h = 0.5 * jax.random.normal(jax.random.PRNGKey(2), (env.num_nodes, 8))
  new_h, _ = jax.jit(policy.apply)(params, {"nodes": x}, h)
  cell = params["params"]["cell_0"]
  assert set(cell) == set(CONVS) and cell["conv_x_z"]["weight"].shape == (3, 3, 8)
  expected = gconv_gru_apply(cell, x, env.graph.senders, env.graph.receivers, h)
  np.testing.assert_allclose(new_h, expected, atol=ATOL)


def test_gconv_gru_step_backends_agree_with_two_cells():
  env = centipede(10)
  policy_d = make_policy("recgcn", env, num_layers=2, hidden_size=6, encoder_size=5, backend="dense",
                             separate_critic=False)
  policy_s = make_policy("recgcn", env, num_layers=2, hidden_size=6, encoder_size=5, backend="segment",
                             separate_critic=False)
  x = jax.random.normal(jax.random.PRNGKey(0), (env.num_nodes, 3))
  params = jax.jit(policy_d.init)(jax.random.PRNGKey(1), {"nodes": x})
  h = policy_d.initial_hidden()
  assert h.shape == (env.num_nodes, 12)
  for _ in range(2):  # two steps so that both cells' states are non-zero
    h_d, out_d = jax.jit(policy_d.apply)(params, {"nodes": x}, h)
    h_s, out_s = jax.jit(policy_s.apply)(params, {"nodes": x}, h)
    np.testing.assert_allclose(h_d, h_s, atol=ATOL)
    np.testing.assert_allclose(out_d.mean, out_s.mean, atol=ATOL)
    h = h_d
  assert np.all(np.abs(np.asarray(h)[:, 6:]) > 0)


def test_recgcn_permutation_equivariant():
  env = centipede(6)
  perm = np.random.default_rng(12).permutation(env.num_nodes)
  inv = np.argsort(perm)
  g = env.graph
  env_p = type(env)(g._replace(senders=inv[g.senders], receivers=inv[g.receivers]), env.num_nodes,
                    inv[env.actuator_nodes], env.actuator_slots)
  policy, policy_p = make_policy("recgcn", env, k=4), make_policy("recgcn", env_p, k=4)
  x = jax.random.normal(jax.random.PRNGKey(0), (env.num_nodes, 3))
  h = 0.5 * jax.random.normal(jax.random.PRNGKey(1), policy.initial_hidden().shape)
  params = jax.jit(policy.init)(jax.random.PRNGKey(2), {"nodes": x})
  new_h, out = jax.jit(policy.apply)(params, {"nodes": x}, h)
  new_h_p, out_p = jax.jit(policy_p.apply)(params, {"nodes": x[perm]}, h[perm])
  np.testing.assert_allclose(new_h_p, np.asarray(new_h)[perm], atol=ATOL)
  np.testing.assert_allclose(out_p.mean, out.mean, atol=ATOL)
  np.testing.assert_allclose(out_p.value, out.value, atol=ATOL)


def test_hidden_state_carries_and_resets_on_done():
  env = centipede(6)
  policy = make_policy("recgcn", env, k=2, hidden_size=8, separate_critic=False)
  assert policy.recurrent
  b = 3
  x = jax.random.normal(jax.random.PRNGKey(0), (b, env.num_nodes, 3))
  params = jax.jit(policy.init)(jax.random.PRNGKey(1), {"nodes": x[0]})
  apply = jax.jit(jax.vmap(policy.apply, in_axes=(None, 0, 0)))
  h0 = jnp.broadcast_to(policy.initial_hidden(), (b, env.num_nodes, 8))
  h1, out1 = apply(params, {"nodes": x}, h0)
  h2, out2 = apply(params, {"nodes": x}, h1)
  assert not np.allclose(out1.mean, out2.mean)  # the state carries information between steps
  h2 = reset_hidden(policy, h2, jnp.array([0.0, 1.0, 0.0]))
  _, out3 = apply(params, {"nodes": x}, h2)
  np.testing.assert_allclose(out3.mean[1], out1.mean[1], atol=ATOL)  # env 1 starts afresh
  assert not np.allclose(out3.mean[0], out1.mean[0])
  with pytest.raises(ValueError, match="initial_hidden"):
    policy.apply(params, {"nodes": x[0]}, ())


@pytest.mark.parametrize("overrides, match", [
  ({"k": 0}, "k \\(the Chebyshev filter size K\\) must be an integer >= 1, got 0"),
  ({"k": 1.5}, "k must be an integer, got 1.5"),
  ({"hidden_size": 0}, "hidden_size must be an integer >= 1"),
  ({"hidden_size": -3}, "hidden_size"),
  ({"num_layers": 0}, "num_layers"),
  ({"head_sizes": [0]}, "head_sizes"),
  ({"backend": "sparse"}, "backend"),
  ({"K": 3}, "unknown recgcn policy option"),
])
def test_bad_recgcn_config_is_a_config_error(overrides, match):
  with pytest.raises(ConfigError, match=match):
    make_policy("recgcn", centipede(4), **overrides)


def test_gconv_gru_step_matches_apply_without_jit():
  """gconv_gru_step with a dense Laplacian = gconv_gru_apply (edge lists), eagerly too."""
  rng = np.random.default_rng(13)
  params = params_from_pyg_temporal(random_state_dict(rng, 2, 3, 2))
  senders, receivers = undirected_edges(rng, 6, isolated=False)
  a = np.zeros((6, 6), np.float32)
  a[receivers, senders] = 1.0
  lap = cheb.scaled_laplacian(jnp.asarray(a))
  x, h = rng.normal(size=(6, 2)).astype(np.float32), rng.normal(size=(6, 3)).astype(np.float32)
  np.testing.assert_allclose(gconv_gru_step(params, x, h, lambda v: cheb.propagate_dense(lap, v)),
                             gconv_gru_apply(params, x, senders, receivers, h), atol=ATOL)
