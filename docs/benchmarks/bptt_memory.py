"""What algo.remat and algo.unroll_bptt do to recgcn's update (legged18 unless --env), on whatever device runs this.

  python docs/benchmarks/bptt_memory.py [NUM_ENVS] [--precision tf32] [--warmup 2] [--rounds 3] [--out FILE.jsonl]
      [--thesis] [--env legged18] [--serial]

NUM_ENVS defaults to 256 (a CPU-sized batch; the GPU's is 4096). --thesis takes the PPO settings of
configs/algo/ppo_thesis.yaml (seed 001's: 16-step replays, 10 epochs) instead of algo=ppo's shape. The
four settings' updates are compiled at once on worker threads (XLA compiles outside the GIL: on a
16-core GPU host this costs about one compile, not four; --serial compiles them one at a time, so that
each compile's seconds are its own), each is warmed up (--warmup updates), and then they are timed
interleaved, one update of each per round, so that a drift of the card's clock or temperature hits all
of them alike. One JSON line per setting: compile seconds, XLA's temporary memory of the compiled update
(memory_analysis), the median and the minimum seconds per update over the rounds.
"""
import argparse
import json
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax

from mjx_graphrl.algos.ppo import PPOConfig, make_train
from mjx_graphrl.benchmarks.common import machine_info
from mjx_graphrl.benchmarks.ppo import legged_config
from mjx_graphrl.config import build_config
from mjx_graphrl.envs import make_env
from mjx_graphrl.policies import make_policy

# both switches named in each setting: their defaults moved (unroll_bptt on since session 34)
SETTINGS = tuple({"remat": r, "unroll_bptt": u} for u in (False, True) for r in (False, True))

parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("num_envs", type=int, nargs="?", default=256)
parser.add_argument("--precision", default="float32", help="policy.precision (tf32 is what the GPU runs timed)")
parser.add_argument("--warmup", type=int, default=2, help="untimed updates of each setting first")
parser.add_argument("--rounds", type=int, default=3, help="timed updates of each setting, interleaved")
parser.add_argument("--out", default=None, help="append the JSON lines here too")
parser.add_argument("--thesis", action="store_true", help="configs/algo/ppo_thesis.yaml's PPO settings")
parser.add_argument("--env", default="legged18")
parser.add_argument("--serial", action="store_true", help="compile one setting at a time")
args = parser.parse_args()


thesis = None
if args.thesis:  # read once: each of the four settings starts from it
  import yaml
  thesis = yaml.safe_load((Path(__file__).parents[2] / "configs/algo/ppo_thesis.yaml").read_text())["algo"]
  thesis = {k: v for k, v in thesis.items() if k != "name"}


def config(**over):
  if thesis is None:
    return legged_config(args.num_envs, 10**9, **over)
  return build_config(PPOConfig, {**thesis, "num_envs": args.num_envs, "total_timesteps": 10**9, **over}, "ppo_thesis")


env = make_env(args.env)
policy = make_policy("recgcn", env, precision=args.precision)
runs = []
for over in SETTINGS:
  fns = make_train(config(**over), env, policy)
  runs.append({"over": over, "update": jax.jit(lambda s, fns=fns: fns.update(s)[0]),
               "state": jax.jit(fns.init)(jax.random.PRNGKey(0))})


def compile_one(run):
  t = time.perf_counter()
  exe = run["update"].lower(run["state"]).compile()
  return exe, time.perf_counter() - t


t0 = time.perf_counter()
with ThreadPoolExecutor(1 if args.serial else len(runs)) as pool:
  for run, (exe, seconds) in zip(runs, pool.map(compile_one, runs)):
    run.update(exe=exe, compile_s=seconds, times=[])
print(f"compiled {len(runs)} updates in {time.perf_counter() - t0:.1f} s", flush=True)
for run in runs:  # warm-up: the GPUs here run their first calls slowly
  for _ in range(args.warmup):
    run["state"] = jax.block_until_ready(run["exe"](run["state"]))
for _ in range(args.rounds):
  for run in runs:
    t = time.perf_counter()
    run["state"] = jax.block_until_ready(run["exe"](run["state"]))
    run["times"].append(time.perf_counter() - t)
lines = [json.dumps({**run["over"], "env": args.env, "preset": "ppo_thesis" if args.thesis else "ppo",
                     "serial_compile": args.serial, "num_envs": args.num_envs,
                     "precision": policy.precision, **machine_info(),
                     "compile_s": round(run["compile_s"], 1),
                     "temp_MB": round(run["exe"].memory_analysis().temp_size_in_bytes / 1e6),
                     "update_s_median": round(statistics.median(run["times"]), 4),
                     "update_s_min": round(min(run["times"]), 4), "rounds": args.rounds}) for run in runs]
if args.out:
  Path(args.out).parent.mkdir(parents=True, exist_ok=True)
  with open(args.out, "a") as f:
    f.write("\n".join(lines) + "\n")
print("\n".join(lines), flush=True)
