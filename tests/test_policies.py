"""Policies: GCN against its dense formula, backends agreeing, equivariance, size transfer, resets."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import jraph
import numpy as np
import pytest
from conftest import dot_precisions

from mjx_graphrl.benchmarks.policies import centipede
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.graphs import message_passing as mp
from mjx_graphrl.policies import make_policy, reset_hidden
from mjx_graphrl.policies.gcn import GraphConv

ATOL = 1e-5


def random_graph(rng, n, p=0.4, weighted=False, directed=False):
  """Dense adjacency [N, N], zero diagonal, A[i, j] = weight of j -> i."""
  a = (rng.random((n, n)) < p).astype(np.float32)
  if weighted:
    a *= rng.uniform(0.5, 1.5, (n, n)).astype(np.float32)
  if not directed:
    a = np.triu(a, 1)
    a = a + a.T
  np.fill_diagonal(a, 0.0)
  return a


def edge_list(a):
  r, s = np.nonzero(a)
  return s.astype(np.int32), r.astype(np.int32), a[r, s]


def gcn_reference(a, x, w):
  """Kipf & Welling: D^-1/2 (A + I) D^-1/2 X W, D the degrees of A + I."""
  a_hat = a + np.eye(len(a))
  d = a_hat.sum(1)
  return (a_hat / np.sqrt(d)[:, None] / np.sqrt(d)[None, :]) @ x @ w


def permuted(env, perm):
  """The same creature with node perm[i] renamed i."""
  inv = np.argsort(perm)
  g = env.graph
  graph = g._replace(senders=inv[g.senders].astype(np.int32), receivers=inv[g.receivers].astype(np.int32))
  return dataclasses.replace(env, graph=graph, actuator_nodes=inv[env.actuator_nodes])


@pytest.fixture(scope="module")
def swarm():
  """A weighted random-topology swarm of 5 robots and the observations of 3 envs."""
  from mjx_graphrl.envs import make_env

  env = make_env("consensus", num_robots=5, topology="random", weighted=True)
  return env, jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 3)).obs


def first(tree):
  return jax.tree_util.tree_map(lambda o: o[0], tree)


def batched(tree, b):
  return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b, *x.shape)), tree)


@pytest.mark.parametrize("weighted", [False, True])
def test_gcn_aggregation_equals_dense_reference(weighted):
  rng = np.random.default_rng(0)
  a = random_graph(rng, 9, weighted=weighted)
  x = rng.normal(size=(9, 3)).astype(np.float32)
  w = rng.normal(size=(3, 5)).astype(np.float32)
  expected = gcn_reference(a, x, w)
  xw = jnp.asarray(x @ w)
  dense = mp.gcn_aggregate_dense(mp.gcn_normalize(jnp.asarray(a)), xw)
  s, r, ew = edge_list(a)
  segment = mp.gcn_aggregate_segment(xw, jnp.asarray(s), jnp.asarray(r), jnp.asarray(ew) if weighted else None)
  np.testing.assert_allclose(dense, expected, atol=ATOL)
  np.testing.assert_allclose(segment, expected, atol=ATOL)


def test_gcn_backends_agree_on_directed_graph():
  rng = np.random.default_rng(1)
  a = random_graph(rng, 8, weighted=True, directed=True)
  x = jnp.asarray(rng.normal(size=(8, 4)), jnp.float32)
  s, r, ew = edge_list(a)
  dense = mp.gcn_aggregate_dense(mp.gcn_normalize(jnp.asarray(a)), x)
  segment = mp.gcn_aggregate_segment(x, jnp.asarray(s), jnp.asarray(r), jnp.asarray(ew))
  np.testing.assert_allclose(dense, segment, atol=ATOL)
  assert not np.allclose(a, a.T)  # the test means something only on a directed graph


def test_graph_conv_layer_is_jraph_graph_convolution():
  """GraphConv (bias zeroed) = the dense formula, and = jraph.GraphConvolution itself."""
  rng = np.random.default_rng(2)
  a = random_graph(rng, 7)
  x = jnp.asarray(rng.normal(size=(7, 3)), jnp.float32)
  s, r, _ = edge_list(a)
  layer = GraphConv(4)
  norm = mp.gcn_normalize(jnp.asarray(a))
  params = layer.init(jax.random.PRNGKey(0), x, lambda v: norm @ v)
  params = {"params": {"Dense_0": {**params["params"]["Dense_0"], "bias": jnp.zeros(4)}}}
  kernel = np.asarray(params["params"]["Dense_0"]["kernel"])
  out = layer.apply(params, x, lambda v: mp.gcn_aggregate_dense(norm, v))
  np.testing.assert_allclose(out, gcn_reference(a, np.asarray(x), kernel), atol=ATOL)
  # jraph's own layer, with self-edges added as it does.
  graph = jraph.GraphsTuple(nodes=x, edges=None, senders=jnp.asarray(s), receivers=jnp.asarray(r),
                            n_node=jnp.array([7]), n_edge=jnp.array([len(s)]), globals=None)
  jraph_out = jraph.GraphConvolution(lambda v: v @ kernel, add_self_edges=True)(graph).nodes
  np.testing.assert_allclose(out, jraph_out, atol=ATOL)


@pytest.mark.parametrize("name", ["gcn", "recgcn"])
def test_backends_agree_on_creature_graph(name):
  env = centipede(6)
  x = jax.random.normal(jax.random.PRNGKey(0), (env.num_nodes, 3))
  dense, segment = make_policy(name, env, backend="dense"), make_policy(name, env, backend="segment")
  params = jax.jit(dense.init)(jax.random.PRNGKey(1), {"nodes": x})
  hidden = jax.tree_util.tree_map(lambda h: h + 0.3, dense.initial_hidden())
  h_d, out_d = jax.jit(dense.apply)(params, {"nodes": x}, hidden)
  h_s, out_s = jax.jit(segment.apply)(params, {"nodes": x}, hidden)
  for u, v in zip(jax.tree_util.tree_leaves((h_d, out_d)), jax.tree_util.tree_leaves((h_s, out_s))):
    np.testing.assert_allclose(u, v, atol=ATOL)


@pytest.mark.parametrize("name", ["gcn", "recgcn"])
def test_backends_agree_on_swarm(name, swarm):
  env, obs = swarm
  dense, segment = make_policy(name, env, backend="dense"), make_policy(name, env, backend="segment")
  params = dense.init(jax.random.PRNGKey(1), first(obs))
  hidden = batched(dense.initial_hidden(), 3)
  run = lambda p: jax.jit(jax.vmap(p.apply, in_axes=(None, 0, 0)))(params, obs, hidden)
  (h_d, out_d), (h_s, out_s) = run(dense), run(segment)
  assert out_d.mean.shape == (3, 10) and out_d.value.shape == (3,)
  for u, v in zip(jax.tree_util.tree_leaves((h_d, out_d)), jax.tree_util.tree_leaves((h_s, out_s))):
    np.testing.assert_allclose(u, v, atol=ATOL)


@pytest.mark.parametrize("backend", ["dense", "segment"])
def test_gcn_policy_permutation_equivariant(backend):
  env = centipede(6)
  perm = np.random.default_rng(3).permutation(env.num_nodes)
  x = jax.random.normal(jax.random.PRNGKey(0), (env.num_nodes, 3))
  policy, policy_p = make_policy("gcn", env, backend=backend), make_policy("gcn", permuted(env, perm), backend=backend)
  params = policy.init(jax.random.PRNGKey(1), {"nodes": x})
  _, out = jax.jit(policy.apply)(params, {"nodes": x}, ())
  _, out_p = jax.jit(policy_p.apply)(params, {"nodes": x[perm]}, ())
  # Actions come out in actuator order, which renaming nodes does not change.
  np.testing.assert_allclose(out_p.mean, out.mean, atol=ATOL)
  np.testing.assert_allclose(out_p.value, out.value, atol=ATOL)


def test_gcn_permutation_equivariant_on_adjacency_obs(swarm):
  env, obs = swarm
  obs = first(obs)
  perm = np.random.default_rng(4).permutation(5)
  obs_p = {**obs, "nodes": obs["nodes"][perm], "adjacency": obs["adjacency"][perm][:, perm]}
  policy = make_policy("gcn", env)
  params = policy.init(jax.random.PRNGKey(1), obs)
  apply = jax.jit(policy.apply)
  _, out = apply(params, obs, ())
  _, out_p = apply(params, obs_p, ())
  # Robot i's (x, y) actions are entries 2i, 2i + 1.
  np.testing.assert_allclose(out_p.mean.reshape(5, 2), out.mean.reshape(5, 2)[perm], atol=ATOL)
  np.testing.assert_allclose(out_p.value, out.value, atol=ATOL)


@pytest.mark.parametrize("name", ["gcn", "recgcn"])
def test_one_param_set_runs_on_6_10_18_legs(name):
  envs = {legs: centipede(legs) for legs in (6, 10, 18)}
  policies = {legs: make_policy(name, env) for legs, env in envs.items()}
  x = {legs: jax.random.normal(jax.random.PRNGKey(legs), (env.num_nodes, 3)) for legs, env in envs.items()}
  params = jax.jit(policies[6].init)(jax.random.PRNGKey(0), {"nodes": x[6]})
  shapes = jax.tree_util.tree_map(jnp.shape, params)
  assert jax.tree_util.tree_map(jnp.shape, jax.eval_shape(policies[18].init, jax.random.PRNGKey(0),
                                                          {"nodes": x[18]})) == shapes
  for legs, policy in policies.items():
    hidden, out = jax.jit(policy.apply)(params, {"nodes": x[legs]}, policy.initial_hidden())
    a = len(envs[legs].actuator_nodes)
    assert out.mean.shape == out.log_std.shape == (a,) and out.value.shape == ()
    assert np.all(np.isfinite(out.mean)) and np.isfinite(out.value)
    if name == "recgcn":
      assert hidden.shape == (envs[legs].num_nodes, 2 * 64)  # actor and critic towers


def test_reset_hidden_resets_only_done_envs():
  policy = make_policy("recgcn", centipede(4), hidden_size=4)
  hidden = jnp.ones((3, *policy.initial_hidden().shape))
  out = reset_hidden(policy, hidden, jnp.array([1.0, 0.0, 1.0]))
  np.testing.assert_array_equal(out[0], 0.0)
  np.testing.assert_array_equal(out[1], 1.0)
  np.testing.assert_array_equal(out[2], 0.0)
  stateless = make_policy("gcn", centipede(4))
  assert reset_hidden(stateless, (), jnp.array([1.0, 0.0])) == ()


def test_mlp_shapes_and_separate_towers(swarm):
  env, obs = swarm
  policy = make_policy("mlp", env)
  params = policy.init(jax.random.PRNGKey(1), first(obs))
  hidden, out = jax.jit(jax.vmap(policy.apply, in_axes=(None, 0, None)))(params, obs, ())
  assert hidden == () and not policy.recurrent and policy.initial_hidden() == ()
  assert out.mean.shape == out.log_std.shape == (3, 10) and out.value.shape == (3,)
  p = params["params"]
  assert p["actor"]["Dense_0"]["kernel"].shape == (10, 64) and p["actor"]["Dense_2"]["kernel"].shape == (64, 10)
  assert p["critic"]["Dense_2"]["kernel"].shape == (64, 1)
  # The critic's gradient does not reach the actor: the towers share nothing.
  grads = jax.jit(jax.grad(lambda q: policy.apply(q, first(obs), ())[1].value))(params)
  assert all(np.all(g == 0) for g in jax.tree_util.tree_leaves(grads["params"]["actor"]))
  assert any(np.any(g != 0) for g in jax.tree_util.tree_leaves(grads["params"]["critic"]))


@pytest.mark.parametrize("name", ["mlp", "gcn", "recgcn"])
def test_config_file_builds_the_policy(name, swarm):
  """configs/policy/<name>.yaml holds exactly the config fields (plus name) and builds the policy."""
  from pathlib import Path

  from omegaconf import OmegaConf

  cfg = OmegaConf.to_container(OmegaConf.load(Path(__file__).parents[1] / "configs" / "policy" / f"{name}.yaml"))
  assert cfg.pop("name") == name
  policy = make_policy(name, swarm[0], **cfg)
  assert policy.name == name and policy.recurrent == (name == "recgcn")


@pytest.mark.parametrize("name, overrides, match", [
  ("gcn", {"backend": "sparse"}, "backend"),
  ("gcn", {"hidden_size": 0}, "hidden_size"),
  ("mlp", {"hidden_sizes": [64, 0]}, "hidden_sizes"),
  ("mlp", {"activation": "gelu"}, "activation"),
  ("mlp", {"width": 3}, "unknown mlp policy option"),
  ("nope", {}, "unknown policy"),
])
def test_bad_config_is_a_config_error(name, overrides, match):
  with pytest.raises(ConfigError, match=match):
    make_policy(name, centipede(4), **overrides)


def test_the_consensus_network_refuses_a_non_finite_log_std(swarm):
  with pytest.raises(ConfigError, match="log_std_init must be finite, got nan"):
    make_policy("consensus", swarm[0], log_std_init=float("nan"))


@pytest.mark.parametrize("name,extra", [("gcn", {}), ("recgcn", {}), ("recgcn", {"encoder_size": 5})])
def test_separate_critic_keeps_value_gradients_out_of_the_actor(name, extra):
  env = centipede(6)
  policy = make_policy(name, env, hidden_size=8, **extra)
  x = jax.random.normal(jax.random.PRNGKey(0), (env.num_nodes, 3))
  params = policy.init(jax.random.PRNGKey(1), {"nodes": x})
  hidden = policy.initial_hidden()
  value_grad = jax.grad(lambda p: policy.apply(p, {"nodes": x}, hidden)[1].value)(params)
  mean_grad = jax.grad(lambda p: jnp.sum(policy.apply(p, {"nodes": x}, hidden)[1].mean))(params)
  value_norms = jax.tree_util.tree_map(lambda g: float(jnp.abs(g).sum()), value_grad["params"])
  mean_norms = jax.tree_util.tree_map(lambda g: float(jnp.abs(g).sum()), mean_grad["params"])
  actor = [k for k in value_norms if "critic" not in k and k != "ValueHead_0" and k != "LogStd_0"]
  critic = [k for k in value_norms if "critic" in k or k == "ValueHead_0"]
  assert actor and critic
  assert all(sum(jax.tree_util.tree_leaves(value_norms[k])) == 0.0 for k in actor)
  assert all(sum(jax.tree_util.tree_leaves(mean_norms[k])) == 0.0 for k in critic)
  assert all(sum(jax.tree_util.tree_leaves(value_norms[k])) > 0.0 for k in critic)


@pytest.mark.parametrize("index", [[3, 4, 5, 6], [2, 2, 2], [0, 1, 0, 1, 0, 1], [4, 0, 2], [1], []])
def test_static_take_equals_indexing_in_value_and_gradient(index):
  from mjx_graphrl.policies.base import static_take

  x = jnp.arange(1.0, 8.0) ** 2
  weights = jnp.arange(1.0, len(index) + 1)
  np.testing.assert_array_equal(static_take(x, np.array(index, int)), x[jnp.asarray(index, int)])
  grad = jax.grad(lambda v: jnp.sum(weights * static_take(v, np.array(index, int))))(x)
  np.testing.assert_array_equal(grad, jax.grad(lambda v: jnp.sum(weights * v[jnp.asarray(index, int)]))(x))


@pytest.mark.parametrize("name", ["gcn", "recgcn"])
def test_creature_policy_gradients_need_no_scatter(name):
  """The actuator map and per-slot log-std are slices on the creatures: no scatter-add in the gradient
  (scatters are slow on GPUs in jaxlib 0.10-0.11)."""
  from mjx_graphrl.envs import make_env

  env = make_env("legged6")
  policy = make_policy(name, env)
  obs = {"nodes": jnp.ones((env.num_nodes, 17))}
  params = policy.init(jax.random.PRNGKey(0), obs)

  def loss(p):
    _, out = policy.apply(p, obs, policy.initial_hidden())
    return jnp.sum(out.mean) + jnp.sum(out.log_std) + out.value

  assert "scatter" not in str(jax.make_jaxpr(jax.grad(loss))(params))


@pytest.mark.parametrize("name", ["mlp", "gcn", "recgcn", "consensus"])
@pytest.mark.parametrize("precision, expected", [("float32", "(Precision.HIGHEST, Precision.HIGHEST)"),
                                                 ("bf16_3x", "BF16_BF16_F32_X3")])
def test_policy_precision_reaches_every_matmul_and_its_gradient(name, precision, expected, swarm):
  """A policy's precision sets every matmul of the forward pass and of the gradient, whichever graph
  operator the policy uses: a per-step adjacency (the swarm) or a creature's static graph (whose
  Chebyshev terms are one precomputed matmul). Traced only: XLA's CPU dot cannot run bf16_3x."""
  import importlib

  from mjx_graphrl.policies import POLICIES
  from mjx_graphrl.policies.base import with_precision

  module, factory = POLICIES[name]
  cases = [(swarm[0], first(swarm[1]))]
  if name in ("gcn", "recgcn"):
    env = centipede(6)
    cases.append((env, {"nodes": jnp.ones((env.num_nodes, 3))}))
  for env, obs in cases:
    policy = with_precision(getattr(importlib.import_module(module), factory)(env), precision)
    assert policy.precision == precision
    params = make_policy(name, env).init(jax.random.PRNGKey(0), obs)

    def loss(p, obs=obs, policy=policy):
      _, out = policy.apply(p, obs, policy.initial_hidden())
      return jnp.sum(out.mean) + out.value

    forward, backward = dot_precisions(loss, params), dot_precisions(jax.grad(loss), params)
    assert forward and len(backward) > len(forward)
    assert set(forward) == set(backward) == {expected}


def test_gconv_gru_apply_stays_float32_under_a_lower_global_precision():
  """The PyG-Temporal interop function keeps float32 whatever the caller's default."""
  from mjx_graphrl.policies.recgcn import gconv_gru_apply

  s, r = np.array([0, 1, 1, 2], np.int32), np.array([1, 0, 2, 1], np.int32)
  params = {c: {"weight": jnp.ones((3, 2 if "_x_" in c else 4, 4)), "bias": jnp.zeros(4)}
            for c in ("conv_x_z", "conv_x_r", "conv_x_h", "conv_h_z", "conv_h_r", "conv_h_h")}
  with jax.default_matmul_precision("bfloat16"):
    precisions = dot_precisions(lambda x: gconv_gru_apply(params, x, s, r), jnp.ones((3, 2)))
  assert precisions and set(precisions) == {"(Precision.HIGHEST, Precision.HIGHEST)"}


def test_unknown_precision_is_a_config_error_and_a_gpu_precision_falls_back_on_cpu(monkeypatch):
  import warnings

  from mjx_graphrl.policies import base

  with pytest.raises(ConfigError, match="unknown policy precision 'fp8'; valid choices: float32"):
    make_policy("gcn", centipede(4), precision="fp8")
  if jax.default_backend() != "cpu":
    pytest.skip("the float32 fallback is for CPUs")
  monkeypatch.setattr(base, "_WARNED", set())  # whatever other tests of this process warned about
  env = centipede(4)
  with pytest.warns(UserWarning, match="applies on GPUs only"):
    policy = make_policy("gcn", env, precision="bf16_3x")
  assert policy.precision == "float32"
  with warnings.catch_warnings():  # train.py builds its policy twice: one warning is enough
    warnings.simplefilter("error")
    assert make_policy("gcn", env, precision="bf16_3x").precision == "float32"
  obs = {"nodes": jnp.ones((env.num_nodes, 3))}
  params = policy.init(jax.random.PRNGKey(0), obs)
  assert set(dot_precisions(lambda p: policy.apply(p, obs)[1].value, params)) == {
    "(Precision.HIGHEST, Precision.HIGHEST)"}


@pytest.mark.parametrize("backend", ["segment", "dense"])
@pytest.mark.parametrize("name", ["gcn", "recgcn"])
def test_a_creature_policy_refuses_another_creatures_observation(name, backend):
  """The segment backend used to run on, the extra nodes taken as isolated ones (actions for 6 legs)."""
  small, big = centipede(6), centipede(10)
  policy = make_policy(name, small, hidden_size=8, backend=backend)
  params = policy.init(jax.random.PRNGKey(0), {"nodes": jnp.zeros((small.num_nodes, 3))})
  with pytest.raises(ConfigError, match=f"graph has {small.num_nodes} nodes, got an observation of {big.num_nodes}"):
    policy.apply(params, {"nodes": jnp.zeros((big.num_nodes, 3))}, policy.initial_hidden())
  # The same params on the bigger creature: through its own policy.
  bigger = make_policy(name, big, hidden_size=8, backend=backend)
  _, out = bigger.apply(params, {"nodes": jnp.zeros((big.num_nodes, 3))}, bigger.initial_hidden())
  assert out.mean.shape == (big.action_size,)
