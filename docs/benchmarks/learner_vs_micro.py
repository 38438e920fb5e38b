"""recgcn's learner inside PPO against the policies micro-benchmark's train step, per minibatch.

  python docs/benchmarks/learner_vs_micro.py NUM_ENVS ['{"separate_critic": false}']

One legged18 update breakdown (`benchmarks ppo --parts breakdown`'s split into rollout and per-epoch
learner time) at NUM_ENVS envs, and the micro-benchmark's train step (`benchmarks policies`: one
vmapped forward + backward) on as many graphs as one PPO minibatch holds samples. ratio = PPO's
seconds per minibatch step (BPTT over unroll_length steps) / the micro step's; 1 means the PPO learner
costs what the policy's own gradient costs. Prints one JSON line (with the card and versions).
"""
import json
import sys

import jax
import jax.numpy as jnp

from mjx_graphrl.benchmarks.common import machine_info, time_steady
from mjx_graphrl.benchmarks.policies import batched, make_step
from mjx_graphrl.benchmarks.ppo import legged_config, update_breakdown
from mjx_graphrl.envs import make_env
from mjx_graphrl.policies import make_policy

env = make_env("legged18")
num_envs = int(sys.argv[1])
settings = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
policy = make_policy("recgcn", env, **settings)
cfg = legged_config(num_envs, 10**9)
r = update_breakdown(cfg, env, policy, timed_calls=2)
samples = cfg.num_envs * cfg.num_unrolls // cfg.num_minibatches * cfg.unroll_length  # per minibatch
obs = jax.jit(env.reset)(jax.random.PRNGKey(0)).obs
params = policy.init(jax.random.PRNGKey(0), obs)
carry = (params, batched(obs["nodes"], samples), batched(policy.initial_hidden(), samples), jnp.zeros(()))
t = time_steady(make_step(policy, "train"), carry, window=3, min_warmup_calls=3, max_warmup_calls=9, timed_calls=5)
micro_ms = 1e3 * t["per_call_s"]
print(json.dumps({**settings, "NE": num_envs, "minibatch_samples": samples, "sgd_step_ms": r["sgd_step_ms"],
                  "micro_train_ms": micro_ms, "ratio": r["sgd_step_ms"] / micro_ms, "rollout_s": r["rollout_s"],
                  "epoch_s": r["epoch_s"], **machine_info()}))  # card and versions, as the package's benchmarks
