"""Deterministic evaluation rollouts, and the swarm's expert-vs-policy consensus table."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.envs import make_env
from mjx_graphrl.envs.base import Env, State
from mjx_graphrl.policies import make_policy


def rollout(env: Env, act: Callable[[State], jax.Array], key: jax.Array, num_envs: int, steps: int):
  """Run `num_envs` episodes of `steps` steps without auto-reset.

  act(batched_state) -> batched actions. Returns metrics with a leading time axis [steps + 1, B]
  (index 0 is the reset state) and the final batched state.
  """
  states = jax.vmap(env.reset)(jax.random.split(key, num_envs))

  def step(s, _):
    s = jax.vmap(env.step)(s, act(s))
    return s, s.metrics

  final, metrics = jax.lax.scan(step, states, None, length=steps)
  metrics = jax.tree_util.tree_map(lambda first, rest: jnp.concatenate([first[None], rest]),
                                   states.metrics, metrics)
  return metrics, final


def policy_actor(policy, params) -> Callable[[State], jax.Array]:
  """The deterministic (mean) action of a stateless policy, batched over envs."""
  def act(s: State) -> jax.Array:
    _, out = jax.vmap(policy.apply, in_axes=(None, 0, None))(params, s.obs, ())
    return out.mean
  return act


def _summary(consensus_time: np.ndarray) -> tuple[float, float]:
  """(mean consensus time over episodes that reached consensus, fraction that reached it)."""
  reached = consensus_time >= 0
  mean = float(consensus_time[reached].mean()) if reached.any() else math.nan
  return mean, float(reached.mean())


def paired_time_ratio(expert_ct: np.ndarray, policy_ct: np.ndarray) -> np.ndarray:
  """Mean over episodes of policy / expert consensus time, over the episodes where both reached it.

  expert_ct [B], policy_ct [..., B] (-1 = not reached; same initial states episode by episode) -> [...],
  NaN where no episode was reached by both. Pairing matters: each side's mean over its own reached
  episodes compares different episodes when one reaches consensus more often.
  """
  both = (expert_ct > 0) & (policy_ct > 0)
  r = np.where(both, policy_ct / np.where(expert_ct > 0, expert_ct, 1.0), np.nan)
  with warnings.catch_warnings():
    warnings.simplefilter("ignore", RuntimeWarning)  # no such episode: NaN
    return np.nanmean(r, axis=-1)


def consensus_evaluation(env_overrides: dict[str, Any], policy_name: str, policy_overrides: dict[str, Any],
                         params, topologies, sizes, num_envs: int, steps: int, key: jax.Array):
  """Expert and policy on every (topology, N): the same initial states and graphs for both.

  Returns (rows, curves): rows are dicts for the table; curves[(topology, N)] holds the mean
  disagreement over episodes vs time for "expert" and "policy" [steps + 1], and "time" [steps + 1].
  """
  from tqdm.auto import tqdm

  rows, curves = [], {}
  for n, topology in tqdm([(n, t) for n in sizes for t in topologies], desc="evaluating", unit="cell"):
    env = make_env("consensus", **{**env_overrides, "num_robots": n, "topology": topology,
                                   "episode_length": steps})
    policy = make_policy(policy_name, env, **policy_overrides)

    def both(k, env=env, policy=policy):
      expert, _ = rollout(env, jax.vmap(env.expert_action), k, num_envs, steps)
      learned, _ = rollout(env, policy_actor(policy, params), k, num_envs, steps)
      return expert, learned

    expert, learned = jax.device_get(jax.jit(both)(key))
    e_time, e_frac = _summary(expert["consensus_time"][-1])
    p_time, p_frac = _summary(learned["consensus_time"][-1])
    ratio = paired_time_ratio(expert["consensus_time"][-1], learned["consensus_time"][-1])
    rows.append({
      "topology": topology, "N": n,
      "expert_consensus_time": e_time, "policy_consensus_time": p_time,
      "expert_reached": e_frac, "policy_reached": p_frac, "time_ratio": float(ratio),
      "expert_final_disagreement": float(expert["disagreement"][-1].mean()),
      "policy_final_disagreement": float(learned["disagreement"][-1].mean()),
    })
    curves[(topology, n)] = {
      "time": np.arange(steps + 1) * env.dt,
      "expert": expert["disagreement"].mean(axis=1), "policy": learned["disagreement"].mean(axis=1),
    }
  return rows, curves


def format_consensus_table(rows: list[dict]) -> str:
  """Markdown table: times in seconds ('-' where no episode reached consensus in the horizon); the
  ratio is paired (paired_time_ratio), the two times are each over their own reached episodes."""
  def t(value, frac):
    return "-" if math.isnan(value) else f"{value:.2f} ({frac:.0%})"
  header = ("| topology | N | expert consensus time [s] (reached) | policy consensus time [s] (reached) "
            "| policy / expert time (episodes both reached) | expert final disagreement | policy final disagreement |")
  lines = [header, "|---|---|---|---|---|---|---|"]
  for r in rows:
    ratio = "-" if math.isnan(r["time_ratio"]) else f"{r['time_ratio']:.2f}"
    lines.append(f"| {r['topology']} | {r['N']} | {t(r['expert_consensus_time'], r['expert_reached'])} "
                 f"| {t(r['policy_consensus_time'], r['policy_reached'])} | {ratio} "
                 f"| {r['expert_final_disagreement']:.2e} | {r['policy_final_disagreement']:.2e} |")
  return "\n".join(lines)
