"""Tiny probe environments with one known right answer (rejax's idea): PPO must solve them in seconds.

Both are two-node graphs (one actuator per node) with obs {"state": [2], "nodes": [2, 1]}, so every
policy (mlp, gcn, recgcn) runs on them. Episodes end by termination, not truncation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jraph
import numpy as np

from mjx_graphrl.envs.base import Env, State


class CueProbe(Env):
  """A cue c in {-1, +1} is drawn per episode; reward -(a_i - 0.5 c)^2 per node and step.

  `length` steps per episode. With `memory=True` the cue is visible only at the first step (then the
  obs is 0), so only a policy with memory can keep acting on it: the best memoryless return is
  about -0.25 * 2 * (length - 1), while a recurrent policy reaches about 0.
  `nan_reward`: True makes every reward NaN; a float p makes each step's reward NaN with probability p.
  """

  def __init__(self, length: int = 1, memory: bool = False, nan_reward: bool | float = False):
    self.length, self.memory, self.nan_reward = length, memory, nan_reward
    self.graph = jraph.GraphsTuple(nodes=None, edges=None, senders=np.array([0, 1]), receivers=np.array([1, 0]),
                                   n_node=np.array([2]), n_edge=np.array([2]), globals=None)
    self.actuator_nodes, self.actuator_slots = np.array([0, 1]), np.array([0, 0])
    self.num_nodes, self.episode_length = 2, length

  @property
  def action_size(self) -> int:
    return 2

  @property
  def observation_size(self) -> int:
    return 2

  def _obs(self, cue, step):
    seen = cue * (1.0 if not self.memory else (step == 0))
    return {"state": jnp.full((2,), seen), "nodes": jnp.full((2, 1), seen)}

  def reset(self, key):
    key, k = jax.random.split(key)
    cue = jnp.where(jax.random.bernoulli(k), 1.0, -1.0)
    steps = jnp.zeros((), jnp.int32)
    zero = jnp.zeros(())
    return State(cue, self._obs(cue, steps), zero, zero, {}, {"rng": key, "steps": steps, "truncation": zero})

  def step(self, state, action):
    cue, steps = state.pipeline_state, state.info["steps"] + 1
    reward = -jnp.sum((action - 0.5 * cue) ** 2)
    if self.nan_reward is True:
      reward = reward * jnp.nan
    elif self.nan_reward:
      bad = jax.random.bernoulli(jax.random.fold_in(state.info["rng"], steps), self.nan_reward)
      reward = jnp.where(bad, jnp.nan, reward)
    done = (steps >= self.length).astype(jnp.float32)
    info = {**state.info, "steps": steps}
    return state.replace(obs=self._obs(cue, steps), reward=reward, done=done, info=info)
