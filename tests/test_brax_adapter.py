"""`make_env("ant")`: Brax's ant behind our env interface, restarted from its stored first state."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.envs import make_env
from mjx_graphrl.envs.wrappers import AutoReset


def test_ant_time_limit_and_restart_from_the_stored_first_state():
  env = make_env("ant", episode_length=2)
  auto = AutoReset(env)
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  s0 = jax.jit(jax.vmap(env.reset))(keys)
  assert s0.obs["state"].shape == (2, env.observation_size)
  action = jnp.ones((2, env.action_size)) * 0.5
  step = jax.jit(jax.vmap(auto.step))
  s1 = step(s0, action)
  s2 = step(s1, action)
  q0, q1 = np.asarray(s0.pipeline_state.q), np.asarray(s1.pipeline_state.q)
  assert not np.allclose(q0, q1)  # it moved
  assert np.all(np.asarray(s1.done) == 0) and np.all(np.asarray(s2.done) == 1)
  # The ending step keeps its reward and truncation (a time limit: no advantage, losses.compute_gae) ...
  np.testing.assert_array_equal(np.asarray(s2.info["truncation"]), 1.0)
  assert np.all(np.asarray(s2.reward) != 0)
  # ... while physics, obs and the step count are the new episode's: the stored first state.
  np.testing.assert_array_equal(np.asarray(s2.pipeline_state.q), q0)
  np.testing.assert_array_equal(np.asarray(s2.obs["state"]), np.asarray(s0.obs["state"]))
  np.testing.assert_array_equal(np.asarray(s2.info["steps"]), 0)
  assert not np.array_equal(np.asarray(s2.info["rng"]), np.asarray(s1.info["rng"]))


def test_a_blown_up_ant_is_ended_with_a_zero_reward_and_restarted():
  """A NaN in Brax's physics once gave a NaN reward and no end (Brax's ant health check passes a NaN height)."""
  env = make_env("ant")
  auto = AutoReset(env)
  s0 = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 2))
  action = jnp.stack([jnp.full((env.action_size,), jnp.nan), jnp.full((env.action_size,), 0.5)])  # env 0 blows up
  s1 = jax.jit(jax.vmap(auto.step))(s0, action)
  np.testing.assert_array_equal(np.asarray(s1.done), [1.0, 0.0])
  assert float(s1.reward[0]) == 0.0 and np.isfinite(float(s1.reward[1])) and float(s1.reward[1]) != 0.0
  assert all(np.all(np.isfinite(np.asarray(m))) for m in jax.tree_util.tree_leaves(s1.metrics))
  np.testing.assert_array_equal(np.asarray(s1.info["truncation"]), 0.0)  # a failure, not a time limit
  # env 0 restarted from its first state; env 1 stepped on.
  np.testing.assert_array_equal(np.asarray(s1.obs["state"][0]), np.asarray(s0.obs["state"][0]))
  assert not np.allclose(np.asarray(s1.obs["state"][1]), np.asarray(s0.obs["state"][1]))
