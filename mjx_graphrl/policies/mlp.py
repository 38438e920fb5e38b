"""MLP policy: seed 001's FNN baseline on the flat observation `obs["state"]` [obs_dim].

Separate actor and critic towers (no shared trunk, as in PPO's usual continuous-control setup) and a
state-independent log-std [A]. Unlike the graph policies its weights are tied to one obs_dim and
one action size, so it cannot transfer across creature sizes.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax

from mjx_graphrl.config import build_config, check
from mjx_graphrl.policies.base import Policy, PolicyOutput
from mjx_graphrl.policies.layers import MLP, LogStd, activation


@dataclasses.dataclass(frozen=True)
class MLPConfig:
  """Settings of `policy=mlp`."""

  hidden_sizes: tuple[int, ...] = (64, 64)
  """Hidden widths of each of the actor and critic towers (seed 001: [64, 64])."""
  activation: str = "tanh"
  """Nonlinearity (tanh, relu, swish, elu)."""
  log_std_init: float = -0.5
  """Initial log standard deviation of the action distribution."""

  def __post_init__(self):
    check(len(self.hidden_sizes) >= 1 and all(int(h) == h and h >= 1 for h in self.hidden_sizes),
          f"mlp policy: hidden_sizes must be positive integer widths, got {self.hidden_sizes}")
    activation(self.activation)


class ActorCriticMLP(nn.Module):
  """state [obs_dim] -> PolicyOutput(mean [A], log_std [A], value [])."""

  hidden_sizes: tuple[int, ...]
  activation: str
  action_size: int
  log_std_init: float

  @nn.compact
  def __call__(self, state: jax.Array) -> PolicyOutput:
    mean = MLP((*self.hidden_sizes, self.action_size), self.activation, name="actor")(state)
    value = MLP((*self.hidden_sizes, 1), self.activation, name="critic")(state)[0]
    return PolicyOutput(mean, LogStd(self.action_size, self.log_std_init)(), value)


def make_mlp_policy(env, **overrides) -> Policy:
  """`policy=mlp` for `env`: reads `obs["state"]`, writes `env.action_size` actions."""
  cfg = build_config(MLPConfig, overrides, "mlp policy")
  module = ActorCriticMLP(tuple(int(h) for h in cfg.hidden_sizes), cfg.activation, int(env.action_size),
                          cfg.log_std_init)

  def init(key, obs):
    return module.init(key, obs["state"])

  def apply(params, obs, hidden=()) -> tuple[tuple, PolicyOutput]:
    return hidden, module.apply(params, obs["state"])

  return Policy("mlp", init, apply)
