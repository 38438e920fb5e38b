"""The environment interface shared by the swarm and the MJX creatures.

`State` has Brax's field names (`pipeline_state`, `obs`, `reward`, `done`, `metrics`, `info`) so that
Brax's wrappers and trainers accept our envs; `Env` is the small protocol both kinds implement.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct


@struct.dataclass
class State:
  """One environment's state. Batched envs carry a leading [B] on every leaf.

  pipeline_state: the simulator's own state (positions for the swarm, `mjx.Data` for creatures).
  obs: dict of observations, e.g. `state` [obs_dim] and `nodes` [N, F].
  reward, done: scalars (float32; done is 1.0 where the episode ended this step).
  metrics: dict of float32 scalars logged by the trainers.
  info: dict of bookkeeping (step count, random key under `rng`, ...).
  """

  pipeline_state: Any
  obs: Any
  reward: jax.Array
  done: jax.Array
  metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
  info: dict[str, Any] = struct.field(default_factory=dict)


class Env(abc.ABC):
  """A single, unbatched environment: `jax.vmap` its `reset`/`step` for a batch."""

  @abc.abstractmethod
  def reset(self, key: jax.Array) -> State:
    """Start an episode from a PRNG key."""

  @abc.abstractmethod
  def step(self, state: State, action: jax.Array) -> State:
    """Advance one control step. Pure: no Python side effects (they would run only while tracing)."""

  @property
  @abc.abstractmethod
  def action_size(self) -> int:
    """Length of the flat action vector."""

  @property
  @abc.abstractmethod
  def observation_size(self) -> int:
    """Length of `obs["state"]`, the flat observation."""

  def restart(self, state: State) -> State:
    """The first state of the next episode, for `AutoReset` (which calls it every step, for every
    env, and keeps it only where `done`). Default: a true reset from `state.info["rng"]`; envs whose
    reset is costly may return a stored first state instead (as Brax's AutoResetWrapper does)."""
    return self.reset(state.info["rng"])

  @property
  def has_expert(self) -> bool:
    """Whether `expert_action(state)` exists, which imitation learning needs."""
    return False

  @property
  def unwrapped(self) -> Env:
    return self
