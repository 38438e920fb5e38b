"""`python -m mjx_graphrl.benchmarks policies`: graph-policy throughput, dense vs segment backends.

Times one policy step for a batch of envs, `jax.vmap`ped and jitted, forward only and forward +
backward (the gradient of a toy loss, applied as an SGD step), for `gcn` and `recgcn` with each
message-passing backend, on a centipede-shaped graph (see `centipede`) standing in for the
creatures. One JSON line per measurement, then markdown tables; the faster backend per row is what
the policies should default to on that card.
"""

from __future__ import annotations

import dataclasses
import itertools
from functools import partial

import jax
import jax.numpy as jnp
import jraph
import numpy as np

from mjx_graphrl.benchmarks.common import format_table, machine_info, time_steady, write_jsonl
from mjx_graphrl.envs.creatures import valid_num_legs
from mjx_graphrl.errors import ArgumentParser, ConfigError, positive_int, writable_file
from mjx_graphrl.policies import PRECISIONS, make_policy


@dataclasses.dataclass(frozen=True)
class GraphEnv:
  """The part of a creature env a graph policy reads: a static graph and the node -> actuator map."""

  graph: jraph.GraphsTuple
  num_nodes: int
  actuator_nodes: np.ndarray
  actuator_slots: np.ndarray

  @property
  def action_size(self) -> int:
    return len(self.actuator_nodes)


def centipede(num_legs: int, joints_per_leg: int = 2) -> GraphEnv:
  """A centipede-shaped graph: a chain of num_legs / 2 torso nodes, each with a left and a right leg
  of `joints_per_leg` joint nodes in a chain (hip, knee, ...). Each joint node drives one actuator
  (slot 0); torso nodes drive none. 18 legs, 2 joints: 9 + 36 = 45 nodes, 88 directed edges.

  Nodes: torso 0..T-1, then leg l of torso t, joint j at T + (2t + l) * joints_per_leg + j.
  """
  if not valid_num_legs(num_legs) or joints_per_leg < 1:  # the creatures' own rule
    raise ConfigError(f"centipede: need an even num_legs >= 4 and joints_per_leg >= 1, got {num_legs}, "
                      f"{joints_per_leg}")
  torso = num_legs // 2
  edges = [(t, t + 1) for t in range(torso - 1)]
  for t, side in itertools.product(range(torso), range(2)):
    first = torso + (2 * t + side) * joints_per_leg
    edges.append((t, first))
    edges += [(first + j, first + j + 1) for j in range(joints_per_leg - 1)]
  a, b = np.asarray(edges, np.int32).T
  senders, receivers = np.concatenate([a, b]), np.concatenate([b, a])  # both directions
  n = torso + num_legs * joints_per_leg
  graph = jraph.GraphsTuple(nodes=None, edges=None, senders=senders, receivers=receivers,
                            n_node=np.array([n]), n_edge=np.array([len(senders)]), globals=None)
  joints = np.arange(torso, n)
  return GraphEnv(graph, n, joints, np.zeros_like(joints))


def batched(x: jax.Array, batch: int) -> jax.Array:
  return jnp.broadcast_to(x, (batch, *x.shape))


def make_step(policy, mode: str):
  """carry = (params, nodes [B, N, F], hidden [B, ...], checksum) -> the same, one jitted step."""
  apply = jax.vmap(policy.apply, in_axes=(None, 0, 0))

  def forward(params, nodes, hidden):
    hidden, out = apply(params, {"nodes": nodes}, hidden)
    return jnp.mean(out.mean ** 2) + jnp.mean(out.value ** 2), hidden

  @jax.jit
  def step(carry):
    params, nodes, hidden, checksum = carry
    if mode == "forward":
      loss, hidden = forward(params, nodes, hidden)
    else:
      (loss, hidden), grads = jax.value_and_grad(forward, has_aux=True)(params, nodes, hidden)
      params = jax.tree_util.tree_map(lambda p, g: p - 1e-6 * g, params, grads)
    return params, nodes, hidden, checksum + loss

  return step


def parse_args(argv):
  p = ArgumentParser(prog="python -m mjx_graphrl.benchmarks policies", description=__doc__)
  p.add_argument("--batch-sizes", type=positive_int, nargs="+", default=[4096, 16384, 65536], help="envs per call")
  p.add_argument("--policies", nargs="+", default=["gcn", "recgcn"], choices=["gcn", "recgcn"])
  p.add_argument("--backends", nargs="+", default=["dense", "segment"], choices=["dense", "segment"])
  p.add_argument("--precisions", nargs="+", default=["float32"], choices=list(PRECISIONS),
                 help="policy matmul precisions (policy.precision)")
  p.add_argument("--modes", nargs="+", default=["forward", "train"], choices=["forward", "train"],
                 help="train = forward + backward + SGD step")
  p.add_argument("--legs", type=int, default=None, help="legs of the centipede graph (even; default 18)")
  p.add_argument("--env", default=None,
                 help="take graph, actuators and F from this registered creature env (e.g. legged18) instead")
  p.add_argument("--features", type=positive_int, default=None,
                 help="node feature size F of the centipede (default 17, the legged envs')")
  p.add_argument("--hidden-size", type=int, default=64)
  p.add_argument("--k", type=int, default=6, help="recgcn's Chebyshev filter size K")
  p.add_argument("--timed-calls", type=positive_int, default=20)
  p.add_argument("--max-warmup-calls", type=positive_int, default=400)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", type=writable_file, default=None, help="append the JSON lines to this file")
  args = p.parse_args(argv)
  if args.env and (args.legs is not None or args.features is not None):
    p.error("--env takes its graph and F from the env: give --legs / --features only without --env")
  return args


def main(argv: list[str]) -> int:
  args = parse_args(argv)
  if args.env:
    from mjx_graphrl.envs import make_env

    env = make_env(args.env)
    if not hasattr(env, "graph") or not hasattr(env, "node_feature_size"):
      raise ConfigError(f"policies: --env {args.env} has no static creature graph; give a creature (legged6, ...)")
    args.features = int(env.node_feature_size)
  else:
    args.legs = 18 if args.legs is None else args.legs
    args.features = 17 if args.features is None else args.features
    env = centipede(args.legs)
  graph_name = args.env or f"centipede{args.legs}"

  def build(name, backend, precision):
    overrides = {"backend": backend, "hidden_size": args.hidden_size, "precision": precision}
    if name == "recgcn":
      overrides["k"] = args.k
    return make_policy(name, env, **overrides)

  for name, precision, backend in itertools.product(args.policies, args.precisions, args.backends):
    build(name, backend, precision)  # a bad --k or --hidden-size fails here, before anything is timed
  info = machine_info()
  rows = []
  for name, precision, backend, mode, batch in itertools.product(args.policies, args.precisions, args.backends,
                                                                 args.modes, args.batch_sizes):
    policy = build(name, backend, precision)
    k_params, k_nodes = jax.random.split(jax.random.PRNGKey(args.seed))
    nodes = jax.random.normal(k_nodes, (batch, env.num_nodes, args.features))
    params = policy.init(k_params, {"nodes": nodes[0]})
    hidden = jax.tree_util.tree_map(partial(batched, batch=batch), policy.initial_hidden())
    timing = time_steady(make_step(policy, mode), (params, nodes, hidden, jnp.zeros(())),
                         max_warmup_calls=args.max_warmup_calls, timed_calls=args.timed_calls)
    rows.append({
      "benchmark": "policies", "policy": name, "precision": policy.precision, "backend": backend, "mode": mode,
      "batch": batch,
      "graph": graph_name, "nodes": env.num_nodes, "edges": int(env.graph.senders.shape[0]),
      "features": args.features, "hidden_size": args.hidden_size, "k": args.k if name == "recgcn" else None,
      "per_call_ms": 1e3 * timing["per_call_s"], "env_steps_per_s": batch / timing["per_call_s"],
      "compile_s": timing["compile_s"], "warmup_calls": timing["warmup_calls"],
      "warmup_converged": timing["warmup_converged"], **info,
    })
    write_jsonl(rows[-1:], args.out)
  print()
  print(format_table(rows, [("policy", "policy"), ("precision", "precision"), ("mode", "mode"), ("batch", "envs"),
                            ("backend", "backend"),
                            ("per_call_ms", "ms / call"), ("env_steps_per_s", "env-steps / s"),
                            ("compile_s", "compile s")]))
  # dense vs segment side by side: which backend should be the default on this card.
  by_key = {(r["policy"], r["precision"], r["mode"], r["batch"], r["backend"]): r["per_call_ms"] for r in rows}
  pairs = []
  ran = sorted({r["precision"] for r in rows})  # what ran: CPUs run every choice in float32
  for name, precision, mode, batch in itertools.product(args.policies, ran, args.modes, args.batch_sizes):
    dense = by_key.get((name, precision, mode, batch, "dense"))
    segment = by_key.get((name, precision, mode, batch, "segment"))
    if dense is not None and segment is not None:
      pairs.append({"policy": name, "precision": precision, "mode": mode, "batch": batch, "dense": dense,
                    "segment": segment,
                    "speedup": segment / dense, "faster": "dense" if dense <= segment else "segment"})
  if pairs:
    print()
    print(format_table(pairs, [("policy", "policy"), ("precision", "precision"), ("mode", "mode"), ("batch", "envs"),
                               ("dense", "dense ms"),
                               ("segment", "segment ms"), ("speedup", "segment / dense"), ("faster", "faster")]))
  print(f"\n{info['device']} ({info['platform']}), jax {info['versions']['jax']}, {graph_name}: "
        f"{env.num_nodes} nodes, F = {args.features}, H = {args.hidden_size}, recgcn K = {args.k}")
  return 0
