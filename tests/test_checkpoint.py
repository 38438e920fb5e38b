"""checkpoint.restore refuses a checkpoint of another state with a one-line ConfigError."""

import jax
import numpy as np
import pytest

from mjx_graphrl import ConfigError, checkpoint
from mjx_graphrl.benchmarks.policies import centipede
from mjx_graphrl.policies import make_policy


def params_of(hidden_size):
  env = centipede(6)
  policy = make_policy("recgcn", env, hidden_size=hidden_size)
  return policy.init(jax.random.PRNGKey(0), {"nodes": np.zeros((env.num_nodes, 3), np.float32)})


def test_restore_refuses_other_shapes_and_names_the_array(tmp_path):
  path = checkpoint.save(tmp_path, 1, params_of(8))
  restored = checkpoint.restore(path, jax.eval_shape(lambda: params_of(8)))
  assert jax.tree_util.tree_map(np.shape, restored) == jax.tree_util.tree_map(np.shape, params_of(8))
  # orbax alone handed back the stored (.., 8) arrays here, and flax failed on them later.
  with pytest.raises(ConfigError, match=r"\[.params.\].* has shape \(8, 64\) there, \(16, 64\) in this state"):
    checkpoint.restore(path, jax.eval_shape(lambda: params_of(16)))


def test_restore_refuses_another_number_of_arrays(tmp_path):
  path = checkpoint.save(tmp_path, 1, {"a": np.zeros((2, 3)), "b": np.ones(4)})
  for like in ({"a": np.zeros((2, 3))}, {"a": np.zeros((2, 3)), "b": np.ones(4), "c": np.ones(2)}):
    with pytest.raises(ConfigError, match="does not hold this state's"):
      checkpoint.restore(path, like)
