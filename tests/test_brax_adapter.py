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
  # The ending step keeps its reward and truncation (a time limit, bootstrapped by PPO) ...
  np.testing.assert_array_equal(np.asarray(s2.info["truncation"]), 1.0)
  assert np.all(np.asarray(s2.reward) != 0)
  # ... while physics, obs and the step count are the new episode's: the stored first state.
  np.testing.assert_array_equal(np.asarray(s2.pipeline_state.q), q0)
  np.testing.assert_array_equal(np.asarray(s2.obs["state"]), np.asarray(s0.obs["state"]))
  np.testing.assert_array_equal(np.asarray(s2.info["steps"]), 0)
  assert not np.array_equal(np.asarray(s2.info["rng"]), np.asarray(s1.info["rng"]))
