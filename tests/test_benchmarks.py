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
