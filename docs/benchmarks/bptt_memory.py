"""What algo.remat and algo.unroll_bptt do to recgcn's legged18 update, on whatever device runs this.

  python docs/benchmarks/bptt_memory.py [NUM_ENVS]   (default 256: a CPU-sized batch)

For each setting: compile seconds, XLA's temporary memory of the compiled update (memory_analysis)
and the seconds of one update after a first one. Prints one JSON line per setting.
"""
import json
import sys
import time

import jax

from mjx_graphrl.algos.ppo import make_train
from mjx_graphrl.benchmarks.ppo import legged_config
from mjx_graphrl.envs import make_env
from mjx_graphrl.policies import make_policy

num_envs = int(sys.argv[1]) if len(sys.argv) > 1 else 256
env = make_env("legged18")
policy = make_policy("recgcn", env)
for over in ({}, {"remat": True}, {"unroll_bptt": True}, {"remat": True, "unroll_bptt": True}):
  fns = make_train(legged_config(num_envs, 10**9, **over), env, policy)
  state = jax.jit(fns.init)(jax.random.PRNGKey(0))
  t = time.perf_counter()
  update = jax.jit(lambda s, fns=fns: fns.update(s)[0]).lower(state).compile()
  compile_s = time.perf_counter() - t
  state = jax.block_until_ready(update(state))
  t = time.perf_counter()
  state = jax.block_until_ready(update(state))
  update_s = time.perf_counter() - t
  temp_mb = update.memory_analysis().temp_size_in_bytes / 1e6
  print(json.dumps({**over, "num_envs": num_envs, "device": jax.devices()[0].device_kind, "jax": jax.__version__,
                    "compile_s": round(compile_s, 1), "temp_MB": round(temp_mb), "update_s": round(update_s, 3)}),
        flush=True)
