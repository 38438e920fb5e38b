"""Small building blocks shared by the policies."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_graphrl.config import check

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu, "swish": nn.swish, "elu": nn.elu}


def activation(name: str):
  check(name in ACTIVATIONS, f"unknown activation '{name}'; valid choices: {', '.join(ACTIVATIONS)}")
  return ACTIVATIONS[name]


class MLP(nn.Module):
  """Dense layers with an activation between them; the last layer is linear. [..., F] -> [..., out]."""

  sizes: Sequence[int]
  activation: str = "tanh"

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    act = activation(self.activation)
    for i, size in enumerate(self.sizes):
      x = nn.Dense(size)(x)
      if i < len(self.sizes) - 1:
        x = act(x)
    return x


class ValueHead(nn.Module):
  """Mean-pooled node embeddings [N, H] -> scalar value."""

  hidden_size: int
  activation: str = "tanh"

  @nn.compact
  def __call__(self, h: jax.Array) -> jax.Array:
    return MLP((self.hidden_size, 1), self.activation)(jnp.mean(h, axis=0))[0]


class LogStd(nn.Module):
  """A learned, state-independent log standard deviation [A]."""

  size: int
  init_value: float = -0.5

  @nn.compact
  def __call__(self) -> jax.Array:
    return self.param("log_std", nn.initializers.constant(self.init_value), (self.size,))
