"""Where our PPO update on Brax's ant spends the time that physics does not: the ant's side of
`benchmarks ppo --parts brax`, split as `--parts breakdown` splits legged18's.

  python docs/benchmarks/ant_overhead.py OUT.jsonl [PRECISION ...]

At Brax's notebook settings (4096 envs, unroll 5 x 16, 32 minibatches; NUM_ENVS=64 in the environment
for a quick try on a CPU), with the brax part's policy (MLPs 256 x 256, swish) at each PRECISION
(default tf32): the steady seconds of the random-action stepping of those 80 x B steps with auto-reset
(physics, `raw_steps_per_s`), the breakdown part's split of an update (`update_breakdown`: at 4 epochs
and at 1, epoch = (T(4) - T(1)) / 3, rollout = T(1) - epoch), and what the rollout costs beyond its
physics. Each call is warmed up until two windows of 10 agree within 5% (at least 50 calls: an update
takes a third of a second here).
Appends one JSON line per precision to OUT.jsonl.
"""
import json
import os
import sys

from mjx_graphrl.algos.ppo import PPOConfig
from mjx_graphrl.benchmarks.common import machine_info
from mjx_graphrl.benchmarks.ppo import BRAX_SETTINGS, raw_steps_per_s, update_breakdown
from mjx_graphrl.envs import make_env
from mjx_graphrl.policies import make_policy

out_path, precisions = sys.argv[1], sys.argv[2:] or ["tf32"]
n = int(os.environ.get("NUM_ENVS", 4096))
env = make_env("ant")
cfg = PPOConfig(**{**BRAX_SETTINGS, "num_envs": n}, total_timesteps=10**9)
physics_s = cfg.steps_per_update / raw_steps_per_s(env, n, cfg.unroll_length * cfg.num_unrolls)
print(f"physics: {physics_s:.4f} s per {cfg.steps_per_update} steps", file=sys.stderr, flush=True)
for precision in precisions:
  policy = make_policy("mlp", env, hidden_sizes=(256, 256), activation="swish", precision=precision)
  # time_steady's own warm-up (windows of 10, at least 50 calls): an update is a third of a second here
  r = update_breakdown(cfg, env, policy, timed_calls=20, window=10, min_warmup_calls=50, max_warmup_calls=400)
  row = {"benchmark": "ant_overhead", "precision": policy.precision, "num_envs": n, **r, "physics_s": physics_s,
         "rollout_beyond_physics_s": r["rollout_s"] - physics_s, **machine_info()}
  with open(out_path, "a") as f:
    f.write(json.dumps(row) + "\n")
  print(json.dumps(row))
