"""Policy registry: `make_policy(name, env, **overrides)` builds a `Policy` for that env."""

from __future__ import annotations

import importlib

from mjx_graphrl.errors import ConfigError
from mjx_graphrl.policies.base import PRECISIONS, Policy, PolicyOutput, check_precision, reset_hidden, with_precision

# name -> (module, factory); factories take (env, **overrides).
POLICIES: dict[str, tuple[str, str]] = {
  "consensus": ("mjx_graphrl.policies.consensus_net", "make_consensus_policy"),
  "gcn": ("mjx_graphrl.policies.gcn", "make_gcn_policy"),
  "mlp": ("mjx_graphrl.policies.mlp", "make_mlp_policy"),
  "recgcn": ("mjx_graphrl.policies.recgcn", "make_recgcn_policy"),
}

# The policies that read the graph observation; their parameters run on any graph size (mlp's are tied
# to one obs_dim, and `consensus` needs the swarm itself).
GRAPH_POLICIES = ("gcn", "recgcn")
# The policies whose parameters fit one observation size only: a run of them renders or evaluates on
# that size alone.
SIZE_TIED_POLICIES = ("mlp",)


def policy_names() -> list[str]:
  return sorted(POLICIES)


def make_policy(name: str, env, precision: str = "float32", **overrides) -> Policy:
  """Build policy `name` for `env`, its matmuls at `precision` (see `base.PRECISIONS`); ConfigError
  (one line) for an unknown name or bad value."""
  if name not in POLICIES:
    raise ConfigError(f"unknown policy '{name}'; valid choices: {', '.join(policy_names())}")
  precision = check_precision(precision)
  if name in GRAPH_POLICIES and not hasattr(env, "actuator_nodes"):  # Brax's envs: a flat obs, no graph
    env_name = getattr(getattr(env, "config", None), "name", type(env).__name__)
    raise ConfigError(f"policy={name} needs a graph observation, and env '{env_name}' has a flat one only; "
                      "use policy=mlp, or a creature (legged6, legged10, legged18, ...)")
  module, factory = POLICIES[name]
  return with_precision(getattr(importlib.import_module(module), factory)(env, **overrides), precision)


__all__ = ["GRAPH_POLICIES", "POLICIES", "PRECISIONS", "SIZE_TIED_POLICIES", "Policy", "PolicyOutput", "make_policy",
           "policy_names", "reset_hidden"]
