"""Where our PPO update on Brax's ant spends the time that physics does not: the ant's side of
`benchmarks ppo --parts brax`, split as `--parts breakdown` splits legged18's.

  python docs/benchmarks/ant_overhead.py OUT.jsonl [PRECISION ...]

At Brax's notebook settings (4096 envs, unroll 5 x 16, 32 minibatches; NUM_ENVS=64 in the environment
for a quick try on a CPU), with the brax part's policy (MLPs 256 x 256, swish) at each PRECISION
(default tf32): the steady seconds of the random-action stepping of those 80 x B steps with auto-reset
(physics), of one update at 4 epochs and at 1; then, as the breakdown part does, epoch = (T(4) - T(1)) / 3,
rollout = T(1) - epoch, and what the rollout costs beyond its physics. Each call is warmed up until two
windows of 10 agree within 5% (at least 50 calls: an update takes a third of a second here).
Appends one JSON line per precision to OUT.jsonl.
"""
import dataclasses
import json
import os
import sys

import jax

from mjx_graphrl.algos.ppo import PPOConfig, make_train
from mjx_graphrl.benchmarks.common import machine_info, time_steady
from mjx_graphrl.benchmarks.envs import make_stepper
from mjx_graphrl.benchmarks.ppo import BRAX_SETTINGS
from mjx_graphrl.envs import make_env
from mjx_graphrl.envs.wrappers import AutoReset
from mjx_graphrl.policies import make_policy

out_path, precisions = sys.argv[1], sys.argv[2:] or ["tf32"]
n = int(os.environ.get("NUM_ENVS", 4096))
env = make_env("ant")
cfg = PPOConfig(**{**BRAX_SETTINGS, "num_envs": n}, total_timesteps=10**9)
steps = cfg.unroll_length * cfg.num_unrolls
init, call = make_stepper(AutoReset(env), n, steps)
physics = time_steady(call, init(jax.random.PRNGKey(0)))
converged = [physics["warmup_converged"]]
print(f"physics: {physics['per_call_s']:.4f} s per {steps} x {n} steps", file=sys.stderr, flush=True)
for precision in precisions:
  policy = make_policy("mlp", env, hidden_sizes=(256, 256), activation="swish", precision=precision)
  per_update = {}
  for epochs in (cfg.update_epochs, 1):
    fns = make_train(dataclasses.replace(cfg, update_epochs=epochs), env, policy)
    update = jax.jit(lambda s, fns=fns: fns.update(s)[0])
    timing = time_steady(update, jax.jit(fns.init)(jax.random.PRNGKey(0)))
    per_update[epochs] = timing["per_call_s"]
    converged.append(timing["warmup_converged"])
    print(f"{precision}: update at {epochs} epoch(s) {per_update[epochs]:.4f} s", file=sys.stderr, flush=True)
  epoch_s = (per_update[cfg.update_epochs] - per_update[1]) / (cfg.update_epochs - 1)
  rollout_s = per_update[1] - epoch_s
  row = {"benchmark": "ant_overhead", "precision": policy.precision, "num_envs": n, "steps_per_update": n * steps,
         "physics_s": physics["per_call_s"], "update_s": per_update[cfg.update_epochs],
         "update_one_epoch_s": per_update[1], "epoch_s": epoch_s, "rollout_s": rollout_s,
         "rollout_beyond_physics_s": rollout_s - physics["per_call_s"],
         "sgd_step_ms": 1e3 * epoch_s / cfg.num_minibatches,
         "steady_steps_per_s": n * steps / per_update[cfg.update_epochs],
         "warmup_converged": all(converged[:1] + converged[-2:]), **machine_info()}
  with open(out_path, "a") as f:
    f.write(json.dumps(row) + "\n")
  print(json.dumps(row))
