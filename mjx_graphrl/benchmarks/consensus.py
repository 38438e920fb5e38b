"""`python -m mjx_graphrl.benchmarks consensus`: agent-steps/s of the jitted swarm simulator.

Each measured call is one jitted `lax.scan` of `--steps-per-call` steps of B vmapped envs driven by
the expert (expert action, dynamics, graph update, observations and metrics: everything `step` does).
agent-steps/s = B * N * steps / seconds, at steady state after the GPU warm-up (see common.time_steady).
"""

from __future__ import annotations

import jax

from mjx_graphrl.benchmarks.common import format_table, machine_info, time_steady, write_jsonl
from mjx_graphrl.envs import make_env
from mjx_graphrl.errors import ArgumentParser, positive_int, writable_file


def make_call(env, steps: int):
  step = jax.vmap(lambda s: env.step(s, env.expert_action(s)))

  @jax.jit
  def call(states):
    return jax.lax.scan(lambda s, _: (step(s), None), states, None, length=steps)[0]

  return call


def main(argv: list[str]) -> int:
  parser = ArgumentParser(prog="python -m mjx_graphrl.benchmarks consensus", description=__doc__)
  parser.add_argument("--sizes", type=positive_int, nargs="+", default=[6, 100], help="swarm sizes N")
  parser.add_argument("--batch-sizes", type=positive_int, nargs="+", default=[1024, 16384, 131072], help="envs B")
  parser.add_argument("--topologies", nargs="+", default=["complete", "disk"], help="default: complete disk")
  parser.add_argument("--steps-per-call", type=positive_int, default=100, help="default: %(default)s")
  parser.add_argument("--timed-calls", type=positive_int, default=20, help="default: %(default)s")
  parser.add_argument("--out", type=writable_file, default=None, help="append JSON lines here")
  args = parser.parse_args(argv)
  # Every env first: a bad size or topology fails (one line) before anything is timed.
  envs = {(t, n): make_env("consensus", num_robots=n, topology=t, episode_length=10**9)
          for t in args.topologies for n in args.sizes}
  info, rows = machine_info(), []
  for topology in args.topologies:
    for n in args.sizes:
      env = envs[(topology, n)]
      call = make_call(env, args.steps_per_call)
      for b in args.batch_sizes:
        states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), b))
        t = time_steady(call, states, timed_calls=args.timed_calls)
        per_call_steps = b * args.steps_per_call
        rows.append({
          "benchmark": "consensus_sim", "topology": topology, "num_robots": n, "num_envs": b,
          "steps_per_call": args.steps_per_call, **t,
          "env_steps_per_s": per_call_steps / t["per_call_s"],
          "agent_steps_per_s": per_call_steps * n / t["per_call_s"],
          "warmup_agent_steps_per_s": per_call_steps * n * t["warmup_calls"] / t["warmup_s"],
          **info,
        })
        write_jsonl(rows[-1:], args.out)
  print(format_table(rows, [("topology", "topology"), ("num_robots", "N"), ("num_envs", "envs"),
                            ("agent_steps_per_s", "agent-steps/s (steady)"),
                            ("warmup_agent_steps_per_s", "agent-steps/s (warm-up)"),
                            ("env_steps_per_s", "env-steps/s"), ("compile_s", "compile s")]))
  return 0
