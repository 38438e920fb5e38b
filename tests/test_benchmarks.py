"""The benchmarks' own bookkeeping (their timings are not tests: see docs/benchmarks.md)."""

from __future__ import annotations

import math

from mjx_graphrl.benchmarks.ppo import brax_steady_sps


def test_brax_steady_rate_leaves_out_its_warm_up_epochs_not_its_first_evaluation():
  # What Brax's PPO passes to progress_fn: the evaluation before training (no training/sps), then one
  # dict per epoch; the first epoch's rate includes Brax's compile.
  progress = [{"eval/episode_reward": 0.0}, {"training/sps": 10.0}, {"training/sps": 50.0},
              {"training/sps": 100.0}, {"training/sps": 200.0}]
  assert brax_steady_sps(progress, 0) == 90.0
  assert brax_steady_sps(progress, 1) == 350.0 / 3
  assert brax_steady_sps(progress, 2) == 150.0
  assert math.isnan(brax_steady_sps(progress, 4))


def test_train_timed_counts_every_step_and_orders_its_walls():
  from probe_envs import CueProbe

  from mjx_graphrl.algos.ppo import PPOConfig
  from mjx_graphrl.benchmarks.ppo import train_timed
  from mjx_graphrl.policies import make_policy

  env = CueProbe()
  cfg = PPOConfig(num_envs=16, unroll_length=4, num_unrolls=1, num_minibatches=2, update_epochs=1,
                  total_timesteps=6 * 16 * 4, eval_envs=8)
  r = train_timed(cfg, env, make_policy("mlp", env), chunks=3, warmup_chunks=1)
  assert r["env_steps"] == 6 * cfg.steps_per_update  # 3 chunks of 2 updates, none dropped
  assert 0 < r["compile_and_first_chunk_s"] <= r["train_wall_s"] <= r["wall_s"]
  assert r["steady_steps_per_s"] > 0 and math.isfinite(r["reward"])


def test_table_rounds_floats_and_dashes_missing_values():
  from mjx_graphrl.benchmarks.common import format_table

  rows = [{"policy": "recgcn", "rate": 123456.0, "over_mlp": None}, {"policy": "mlp", "rate": 0.51234}]
  table = format_table(rows, [("policy", "policy"), ("rate", "steps/s"), ("over_mlp", "vs mlp")])
  assert table.splitlines()[2:] == ["| recgcn | 1.235e+05 | - |", "| mlp | 0.512 | - |"]


def test_envs_benchmark_takes_space_or_comma_separated_lists():
  import pytest

  from mjx_graphrl.benchmarks.envs import main, split_list

  assert split_list(["ant,legged6", "legged18", ""]) == ["ant", "legged6", "legged18"]
  with pytest.raises(SystemExit) as e:  # a bad size is argparse's usage error, before any env is built
    main(["--envs", "ant", "--batch-sizes", "4096", "lots"])
  assert e.value.code == 2
