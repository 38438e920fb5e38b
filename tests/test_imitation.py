"""Behavioural cloning and DAgger: they learn consensus, are deterministic, vmap over seeds,
skip non-finite updates and refuse envs without an expert."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_graphrl import ConfigError, checkpoint
from mjx_graphrl.algos.evaluate import consensus_evaluation
from mjx_graphrl.algos.imitation import (
  Buffer,
  ImitationConfig,
  beta_schedule,
  finite_rows,
  imitation_loss,
  make_imitation,
)
from mjx_graphrl.envs import make_env
from mjx_graphrl.envs.consensus import ConsensusEnv
from mjx_graphrl.policies import make_policy

TRAIN_TOPOLOGIES = ("complete", "cycle", "line", "random")
SMALL = {"num_envs": 16, "rollout_length": 25, "num_iterations": 30, "sgd_steps": 10, "batch_size": 128,
         "buffer_size": 4000, "beta_decay": 0.8}

# A run_imitation of three iterations (one chunk), evaluated on one small graph: seconds on a CPU.
TINY_RUN = ImitationConfig(num_envs=2, rollout_length=4, buffer_size=8, sgd_steps=1, batch_size=4, num_iterations=3,
                           eval_sizes=(4,), eval_topologies=("complete",), eval_envs=2, eval_steps=5)


def train(mode, policy_name, seed=0, **overrides):
  env = make_env("consensus", num_robots=6, topology=TRAIN_TOPOLOGIES)
  policy = make_policy(policy_name, env)
  config = ImitationConfig(mode=mode, **{**SMALL, **overrides})
  _, _, train_fn = make_imitation(config, env, policy)
  state, metrics = jax.jit(train_fn)(jax.random.PRNGKey(seed))
  return state, metrics


@pytest.mark.parametrize("mode,policy_name", [("bc", "gcn"), ("dagger", "gcn"), ("dagger", "consensus"),
                                              ("bc", "consensus")])
def test_learned_policy_reaches_consensus_like_the_expert(mode, policy_name):
  state, metrics = train(mode, policy_name)
  assert float(metrics["loss"][-1]) < 0.05 * float(metrics["loss"][0])
  # eps = 5% so that even the slow line graph (lambda_2 = 0.27) converges within the 15 s horizon.
  rows, _ = consensus_evaluation({"consensus_eps": 0.05}, policy_name, {}, state.params,
                                 ("complete", "cycle", "line"), (6,), 8, 1500, jax.random.PRNGKey(7))
  for row in rows:
    assert row["expert_reached"] == 1.0, row
    assert row["policy_reached"] == 1.0, row
    assert row["policy_consensus_time"] <= 1.25 * row["expert_consensus_time"], row
    assert 0 < row["time_ratio"] <= 1.25, row  # the same, episode by episode


def test_same_seed_same_metrics_and_vmap_over_seeds():
  env = make_env("consensus", num_robots=5, topology=("cycle", "random"))
  policy = make_policy("gcn", env, hidden_size=16)
  config = ImitationConfig(**{**SMALL, "num_iterations": 3})
  _, _, train_fn = make_imitation(config, env, policy)
  train_fn = jax.jit(train_fn)
  _, m1 = train_fn(jax.random.PRNGKey(0))
  _, m2 = train_fn(jax.random.PRNGKey(0))
  _, m3 = train_fn(jax.random.PRNGKey(1))
  for k in m1:
    np.testing.assert_array_equal(np.asarray(m1[k]), np.asarray(m2[k]))
  assert not np.array_equal(np.asarray(m1["loss"]), np.asarray(m3["loss"]))
  _, mv = jax.jit(jax.vmap(train_fn))(jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)]))
  np.testing.assert_allclose(np.asarray(mv["loss"][0]), np.asarray(m1["loss"]), rtol=1e-4)
  np.testing.assert_allclose(np.asarray(mv["loss"][1]), np.asarray(m3["loss"]), rtol=1e-4)


def test_beta_schedule():
  bc = ImitationConfig(mode="bc")
  dagger = ImitationConfig(mode="dagger", beta_start=0.8, beta_decay=0.5, beta_min=0.1)
  assert float(beta_schedule(bc, jnp.array(5))) == 1.0
  got = [float(beta_schedule(dagger, jnp.array(i))) for i in range(5)]
  np.testing.assert_allclose(got, [0.8, 0.4, 0.2, 0.1, 0.1])


def test_dagger_buffer_aggregates_and_wraps():
  env = make_env("consensus", num_robots=4)
  policy = make_policy("consensus", env)
  config = ImitationConfig(num_envs=4, rollout_length=5, buffer_size=30, sgd_steps=1, batch_size=8)
  init, update, _ = make_imitation(config, env, policy)
  state, update = init(jax.random.PRNGKey(0)), jax.jit(update)
  sizes, pointers = [], []
  for _ in range(3):
    state, _ = update(state)
    buffer: Buffer = state.buffer
    sizes.append(int(buffer.size))
    pointers.append(int(buffer.pointer))
  assert sizes == [20, 30, 30] and pointers == [20, 10, 0]
  # Every stored label is the expert's action for the stored observation.
  np.testing.assert_allclose(np.asarray(buffer.data.expert),
                             env.gain * np.asarray(buffer.data.obs["nodes"]).reshape(30, -1), rtol=1e-5, atol=1e-6)


class NaNExpert(ConsensusEnv):
  def expert_action(self, state):
    return jnp.full((self.num_robots, 2), jnp.nan)


def one_bc_update(env_class, **config):
  """One update of BC with a small gcn on 4 robots, 2 envs x 4 steps: (policy, state before, after, metrics)."""
  env = env_class(make_env("consensus", num_robots=4).config)
  policy = make_policy("gcn", env, hidden_size=8)
  config = ImitationConfig(num_envs=2, rollout_length=4, buffer_size=8, mode="bc", **config)
  init, update, _ = make_imitation(config, env, policy)
  state = init(jax.random.PRNGKey(0))
  return (policy, state, *jax.jit(update)(state))


def test_non_finite_updates_are_skipped_and_params_stay_finite():
  _, state, new, metrics = one_bc_update(NaNExpert, sgd_steps=3, batch_size=4)
  assert int(metrics["skipped_updates"]) == 3
  for a, b in zip(jax.tree_util.tree_leaves(state.params), jax.tree_util.tree_leaves(new.params)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


class PartlyNaNExpert(ConsensusEnv):  # a NaN label at every other step
  def expert_action(self, state):
    action = super().expert_action(state)
    return jnp.where(state.info["steps"] % 2 == 1, jnp.nan, action)


def test_the_logged_loss_is_the_mean_of_the_applied_steps():
  """One skipped SGD step's NaN once made the iteration's logged loss NaN, though the others trained."""
  *_, metrics = one_bc_update(PartlyNaNExpert, sgd_steps=8, batch_size=1)
  assert 0 < int(metrics["skipped_updates"]) < 8, metrics["skipped_updates"]
  assert np.isfinite(float(metrics["loss"])) and float(metrics["loss"]) > 0


def test_a_non_finite_label_is_left_out_of_the_minibatch_not_the_whole_step():
  """A NaN expert label once stayed in the DAgger buffer and made every minibatch that drew it skip."""
  policy, state, new, metrics = one_bc_update(PartlyNaNExpert, sgd_steps=8, batch_size=8)
  assert int(metrics["nonfinite_transitions"]) == 4  # every other step of each env's four
  assert int(metrics["skipped_updates"]) == 0
  assert np.isfinite(float(metrics["loss"]))
  old_leaves, new_leaves = jax.tree_util.tree_leaves(state.params), jax.tree_util.tree_leaves(new.params)
  assert all(np.all(np.isfinite(np.asarray(b))) for b in new_leaves)
  assert any(not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(old_leaves, new_leaves))
  # The loss of a batch with bad rows is the loss of its finite rows alone.
  batch = new.buffer.data
  good = np.asarray(finite_rows(batch))
  assert good.sum() == 4
  only_good = jax.tree_util.tree_map(lambda x: x[good], batch)
  np.testing.assert_allclose(float(imitation_loss(policy, new.params, batch)),
                             float(imitation_loss(policy, new.params, only_good)), rtol=1e-6)


def test_imitation_needs_an_expert():
  class NoExpert:
    has_expert = False

  env = make_env("consensus", num_robots=4)
  with pytest.raises(ConfigError, match="needs an env with an expert"):
    make_imitation(ImitationConfig(), NoExpert(), make_policy("gcn", env))


def test_bad_imitation_values():
  with pytest.raises(ConfigError, match="unknown mode 'gail'"):
    ImitationConfig(mode="gail")
  with pytest.raises(ConfigError, match="batch_size must be an integer >= 1"):
    ImitationConfig(batch_size=0)
  with pytest.raises(ConfigError, match="buffer_size must hold"):
    ImitationConfig(num_envs=64, rollout_length=50, buffer_size=100)


def test_checkpoint_round_trip(tmp_path):
  env = make_env("consensus", num_robots=4)
  init, update, _ = make_imitation(ImitationConfig(num_envs=2, rollout_length=3, buffer_size=6, batch_size=2,
                                                   sgd_steps=1), env, make_policy("consensus", env))
  update = jax.jit(update)
  state, _ = update(init(jax.random.PRNGKey(0)))
  path = checkpoint.save(tmp_path, int(state.iteration), state)
  assert checkpoint.latest(tmp_path) == path
  restored = checkpoint.restore(path, state)
  for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(restored)):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
  # The restored state continues exactly like the original.
  _, m_a = update(state)
  _, m_b = update(restored)
  assert float(m_a["loss"]) == float(m_b["loss"])


def test_a_flat_mlp_is_evaluated_only_at_the_size_it_was_trained_on(tmp_path, capsys):
  """The mlp's input layer is sized for N robots: the run evaluates it at that N, says so, and finishes
  (it used to train, then crash evaluating N=20)."""
  import csv

  from mjx_graphrl.algos.imitation_run import run_imitation

  config = ImitationConfig(**{**SMALL, "num_iterations": 2, "eval_sizes": (6, 20), "eval_topologies": ("complete",),
                              "eval_envs": 2, "eval_steps": 10})
  result = run_imitation(tmp_path, 0, "consensus", {"num_robots": 6}, "mlp", {}, config)
  assert "note: mlp reads the flat state of N=6 robots, so it is evaluated at N=6 only" in capsys.readouterr().out
  assert [r["N"] for r in result["rows"]] == [6]
  assert [r["N"] for r in csv.DictReader((tmp_path / "eval.csv").open())] == ["6"]


def test_consensus_table_shows_the_paired_ratio_and_dashes_for_none():
  from mjx_graphrl.algos.evaluate import format_consensus_table

  base = {"topology": "line", "N": 6, "expert_consensus_time": 2.0, "expert_reached": 1.0,
          "expert_final_disagreement": 0.01, "policy_final_disagreement": 0.02}
  # The policy's mean time (1.0, over the half it reached) looks faster than the expert's; paired, it is slower.
  faster = {**base, "policy_consensus_time": 1.0, "policy_reached": 0.5, "time_ratio": 1.5}
  never = {**base, "N": 20, "policy_consensus_time": float("nan"), "policy_reached": 0.0, "time_ratio": float("nan")}
  lines = format_consensus_table([faster, never]).splitlines()
  assert "episodes both reached" in lines[0] and lines[0].count("|") == lines[2].count("|")
  assert lines[2].split("|")[3:6] == [" 2.00 (100%) ", " 1.00 (50%) ", " 1.50 "]
  assert lines[3].split("|")[4:6] == [" - ", " - "]


def test_ctrl_c_while_the_first_chunk_compiles_stops_at_once_with_nothing_to_evaluate(tmp_path, monkeypatch, capsys):
  """The chunk compiled in the main thread, where Ctrl-C waited for XLA, then for the chunk, then for the
  evaluation of an untrained policy."""
  import os
  import signal
  import threading
  import time

  from mjx_graphrl.algos import imitation_run

  signalled, release = [], threading.Event()

  def slow_compile(pool, jitted, *args):  # the chunk's compile takes 6 s; SIGINT comes 0.3 s into it
    signalled.append(time.perf_counter() + 0.3)
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
    # (released once the test is done, then not compiled: no thread left compiling into later tests)
    return pool.submit(lambda: None if release.wait(6) else jitted.lower(*args).compile())

  monkeypatch.setattr(imitation_run, "compile_ahead", slow_compile)
  result = imitation_run.run_imitation(tmp_path, 0, "consensus", {"num_robots": 4}, "gcn", {"hidden_size": 8},
                                       TINY_RUN)
  assert result["interrupted"] and result["rows"] == []
  assert time.perf_counter() - signalled[0] < 3.0  # neither the 6 s compile, the chunk nor an evaluation
  release.set()
  assert "nothing trained, nothing evaluated" in capsys.readouterr().out
  assert not (tmp_path / "checkpoints").exists() and not (tmp_path / "eval.md").exists()


def test_ctrl_c_during_the_last_chunk_leaves_a_finished_run(tmp_path, monkeypatch, capsys):
  """A run whose only chunk Ctrl-C let finish is whole: "done", not interrupted (stop_requested tells
  train.py to exit 130 all the same)."""
  from conftest import sigint_at_first_wait

  from mjx_graphrl.algos import imitation_run

  calls = sigint_at_first_wait(monkeypatch, imitation_run)
  result = imitation_run.run_imitation(tmp_path, 0, "consensus", {"num_robots": 4}, "gcn", {"hidden_size": 8},
                                       TINY_RUN)
  assert calls and result["stop_requested"] and not result["interrupted"]
  assert capsys.readouterr().out.strip().splitlines()[-1].startswith("done: 3 iterations")
  assert [p.name for p in (tmp_path / "checkpoints").iterdir()] == ["3"] and (tmp_path / "eval.md").is_file()
