"""Env wrappers. `AutoReset` starts a fresh episode (new key, new random graph) wherever one ended."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mjx_graphrl.envs.base import Env, State


def select(mask: jax.Array, on_true, on_false):
  """Leafwise `where(mask, on_true, on_false)`, broadcasting a scalar mask over each leaf."""
  def pick(a, b):
    return jnp.where(jnp.reshape(mask, mask.shape + (1,) * (a.ndim - mask.ndim)), a, b)
  return jax.tree_util.tree_map(pick, on_true, on_false)


class AutoReset(Env):
  """Wraps a single env: `step` returns the reset state (with fresh key) where `done`.

  reward, done, metrics and info["truncation"] stay those of the step that ended the episode, as in
  Brax, so that a failure's transition is learned from (its value target is its reward alone) and
  every end is logged; a step that only hit the time limit carries no advantage (its final
  observation is replaced by the reset, so there is nothing to bootstrap from: `losses.compute_gae`);
  obs, pipeline_state and the rest of info are the new episode's.
  The new episode comes from `env.restart(state)`: a true reset for the swarm and the creatures
  (random topologies and initial states stay varied; their resets are cheap), Brax's stored first
  state for Brax's envs (`envs/brax_adapter.py`).
  """

  def __init__(self, env: Env):
    self.env = env

  def __getattr__(self, name):
    return getattr(self.env, name)

  @property
  def unwrapped(self) -> Env:
    return self.env.unwrapped

  @property
  def action_size(self) -> int:
    return self.env.action_size

  @property
  def observation_size(self) -> int:
    return self.env.observation_size

  @property
  def has_expert(self) -> bool:
    return self.env.has_expert

  def reset(self, key: jax.Array) -> State:
    return self.env.reset(key)

  def restart(self, state: State) -> State:
    return self.env.restart(state)

  def step(self, state: State, action: jax.Array) -> State:
    state = self.env.step(state, action)
    fresh = self.env.restart(state)
    done = state.done > 0
    fresh_info = dict(fresh.info)
    if "truncation" in state.info:  # like done, it describes the step that ended: learners need it
      fresh_info["truncation"] = state.info["truncation"]
    return state.replace(
      pipeline_state=select(done, fresh.pipeline_state, state.pipeline_state),
      obs=select(done, fresh.obs, state.obs),
      info=select(done, fresh_info, {**state.info, "rng": fresh.info["rng"]}),
    )
