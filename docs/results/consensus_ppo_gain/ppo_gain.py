"""Why PPO's swarm controller does not carry over to 100 robots: its gain near consensus.

Trains seed 000's consensus network by PPO on the study's training swarm (N = 6; complete, cycle, line
and random graphs; the study's full-scale PPO settings, one seed, --timesteps steps), then measures,
on complete graphs of N robots, the one-step contraction of the disagreement near consensus:
rho = spread after one env step / spread before, from a small perturbation (so that the observation
normalizer does not clip), for the learned mean action and for the expert. |rho| > 1 is unstable.
The expert u = gain * sum_j (p_j - p_i) contracts by |1 - gain * dt * N| on a complete graph: a gain
of 1 / (dt N) is dead-beat (rho = 0), 2 / (dt N) the stability limit (rho = 1). A finished run of the
same settings under --out is reused.

  python docs/results/consensus_ppo_gain/ppo_gain.py --timesteps 10000000 --out /tmp/ppo_gain
"""

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp

from mjx_graphrl.algos import normalization as norm
from mjx_graphrl.render import load_run
from mjx_graphrl.studies import common
from mjx_graphrl.studies import consensus as study


def spread(p):
  return float(jnp.sqrt(jnp.mean(jnp.sum((p - p.mean(0)) ** 2, -1))))


def contraction(run_dir, n, eps, seed=0):
  """(rho of the learned mean action, rho of the expert, learned gain u.x / x.x) on a complete graph of n
  robots, from a reset's positions shrunk to spread eps around their centre."""
  loaded = load_run(run_dir, {"num_robots": n, "topology": "complete"})  # the same params on n robots
  env, policy = loaded.env, loaded.policy
  state = env.reset(jax.random.PRNGKey(seed))
  p = state.pipeline_state.positions
  p = p.mean(0) + eps * (p - p.mean(0)) / spread(p)
  pipeline = state.pipeline_state.replace(positions=p)
  state = state.replace(pipeline_state=pipeline, obs=env._obs(pipeline))

  def mean_action(obs):
    obs = norm.normalize(loaded.obs_stats, obs) if loaded.obs_stats is not None else obs
    return policy.apply(loaded.params, obs)[1].mean.reshape(n, 2)

  # Less the action at consensus (all inputs zero), a drift common to all robots that moves no spread.
  u = mean_action(state.obs) - mean_action({**state.obs, "nodes": jnp.zeros_like(state.obs["nodes"])})
  x = state.obs["nodes"]  # sum_j A_ij (p_j - p_i): the expert's action at gain 1
  gain = float(jnp.sum(u * x) / jnp.sum(x * x))
  rho = spread(p + env.dt * u) / spread(p)
  rho_expert = spread(p + env.dt * env.expert_action(state)) / spread(p)
  return rho, rho_expert, gain


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--timesteps", type=int, default=3_000_000)
  parser.add_argument("--out", type=Path, default=Path("/tmp/ppo_gain"))
  parser.add_argument("--eps", type=float, default=1e-3)
  args = parser.parse_args()
  algo = dataclasses.replace(study.settings("full").ppo, num_seeds=1, total_timesteps=args.timesteps, num_evals=5)
  # The studies' trainer: it reuses a finished run of the same config under --out, else trains anew.
  run_dir = common.train_ppo(args.out, "consensus", study.TRAIN_ENV, study.POLICY, {}, algo, seed=0).run_dir
  dt = load_run(run_dir).env.dt
  rows = []
  for n in (6, 10, 20, 50, 100):
    rho, rho_expert, gain = contraction(run_dir, n, args.eps)
    rows.append({"N": n, "rho_ppo": rho, "rho_expert": rho_expert, "gain_ppo": gain,
                 "deadbeat_gain": 1 / (dt * n), "stable_gain_below": 2 / (dt * n)})  # rho = 0 and rho = 1
    print(json.dumps(rows[-1]))
  (args.out / "gain.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
  main()
