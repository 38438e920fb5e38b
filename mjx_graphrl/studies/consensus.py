"""Seed 000's swarm study: the expert `u_i = -sum_j A_ij (p_i - p_j)` against seed 000's consensus network
trained on N = 6 robots by DAgger, by behavioural cloning and by PPO (reward = -disagreement).

  1. disagreement vs time for the expert and every learned controller on complete, cycle, line and
     weak graphs at the training size (seed 000's figure);
  2. generalization: the same parameters on N in {20, 50, 100} and on random and disk graphs, with the
     consensus time (from when disagreement stays below `consensus_eps` x its start) relative to the expert's on the
     same initial positions and graphs; target: within 1.5x the expert on unseen N = 100 graphs;
  3. BC vs DAgger and imitation vs PPO side by side in every row.
Seeds are trained at once (`jax.vmap` over the imitation `train` chunks; `algo.num_seeds` for PPO);
intervals are 95% Student-t over seeds of the per-seed mean ratio.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.algos import normalization as norm
from mjx_graphrl.algos.evaluate import paired_time_ratio, rollout
from mjx_graphrl.algos.imitation import ImitationConfig, make_imitation
from mjx_graphrl.algos.ppo import PPOConfig
from mjx_graphrl.envs import make_env
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.policies import make_policy
from mjx_graphrl.studies import common

POLICY = "consensus"
TRAIN_ENV = {"num_robots": 6, "topology": ("complete", "cycle", "line", "random"), "episode_length": 500}
FIGURE_TOPOLOGIES = ("complete", "cycle", "line", "weak")
TARGET_RATIO = 1.5
METHODS = ("dagger", "bc", "ppo")


@dataclasses.dataclass(frozen=True)
class ConsensusSettings:
  """What one scale of the study runs."""

  seeds: int
  imitation: ImitationConfig
  """DAgger's settings; BC uses the same with mode=bc."""
  ppo: PPOConfig
  generalization: tuple[tuple[str, int], ...]
  """(topology, N) evaluated besides the figure's topologies at N = 6."""
  eval_envs: int
  eval_steps: int
  chunk: int = 10
  """Imitation iterations per jitted call (between progress updates)."""


def settings(scale: str, seeds: int | None = None, timesteps: int | None = None,
             ppo_set: dict | None = None) -> ConsensusSettings:
  """The scale's settings; --seeds applies to imitation and PPO, --timesteps and --ppo-set to PPO."""
  if scale == "small":
    imitation = ImitationConfig(num_envs=16, rollout_length=25, num_iterations=10, sgd_steps=25, batch_size=64,
                                buffer_size=4000, learning_rate=3e-3)
    ppo = PPOConfig(total_timesteps=2 * 16 * 5 * 4, num_envs=16, unroll_length=5, num_unrolls=4, num_minibatches=4,
                    update_epochs=2, num_evals=1, eval_envs=2, distribution="normal", num_seeds=2)
    s = ConsensusSettings(2, imitation, ppo, (("complete", 20), ("random", 20), ("disk", 20)), 4, 600, 5)
  else:
    imitation = ImitationConfig(num_iterations=300)
    ppo = PPOConfig(total_timesteps=10_000_000, num_envs=1024, unroll_length=10, num_unrolls=8, num_minibatches=32,
                    distribution="normal", num_seeds=5, num_evals=20)
    grid = tuple((t, n) for n in (20, 50, 100) for t in ("complete", "cycle", "line", "random", "disk"))
    s = ConsensusSettings(5, imitation, ppo, grid, 64, 2000)
  seeds = seeds or s.seeds
  ppo = common.override_ppo(s.ppo, seeds, timesteps, ppo_set)
  if ppo.distribution != "normal":  # evaluate_grid acts with every controller's raw mean, as imitation learns it
    raise ConfigError(f"consensus study: PPO's distribution must stay 'normal' (its mean is compared as the action "
                      f"with imitation's), got --ppo-set distribution={ppo.distribution}")
  return dataclasses.replace(s, seeds=seeds, ppo=ppo)


def train_imitation(config: ImitationConfig, seeds: int, seed: int, chunk: int):
  """All seeds of one imitation mode at once. Returns (params [S, ...], loss per iteration [I, S])."""
  from tqdm.auto import tqdm

  env = make_env("consensus", **TRAIN_ENV)
  init, update, _ = make_imitation(config, env, make_policy(POLICY, env))
  step = jax.jit(lambda s, n: jax.lax.scan(lambda c, _: jax.vmap(update)(c), s, None, length=n), static_argnums=1)
  state = jax.jit(jax.vmap(init))(jnp.stack([jax.random.PRNGKey(seed + i) for i in range(seeds)]))
  losses, done = [], 0
  with tqdm(total=config.num_iterations, desc=f"imitation ({config.mode}) x {seeds} seeds", unit="it") as bar:
    while done < config.num_iterations:
      n = min(chunk, config.num_iterations - done)
      state, metrics = step(state, n)
      losses.append(np.asarray(metrics["loss"]))
      done += n
      bar.update(n)
      bar.set_postfix(loss=f"{float(np.mean(losses[-1][-1])):.2e}")
  return state.params, np.concatenate(losses)


def _identity_stats(like: dict) -> dict:
  """Normalizer statistics with count 0 (normalize is then the identity), shaped as `like` [M, ...]."""
  return jax.tree_util.tree_map(jnp.zeros_like, like)


def evaluate_grid(cells, params, stats, num_envs: int, steps: int, key: jax.Array):
  """Expert and every learned controller [P] on each (topology, N), from the same initial states.

  params/stats: leaves [P, ...] (stats: obs_stats of `nodes`, count 0 = identity). Returns per cell
  {"time" [T+1], "expert" [T+1, B] and "policy" [P, T+1, B] disagreement, "expert_ct" [B], "policy_ct" [P, B]
  consensus times (-1 = not reached)}.
  """
  from tqdm.auto import tqdm

  out = {}
  for topology, n in tqdm(cells, desc="evaluating"):
    env = make_env("consensus", **{**TRAIN_ENV, "num_robots": n, "topology": topology, "episode_length": steps})
    policy = make_policy(POLICY, env)

    def learned(p, st, env=env, policy=policy):
      def act(s):
        obs = norm.normalize(st, s.obs)
        return jax.vmap(policy.apply, in_axes=(None, 0, None))(p, obs, ())[1].mean
      m, _ = rollout(env, act, key, num_envs, steps)
      return m["disagreement"], m["consensus_time"][-1]

    def both(params, stats, env=env):
      e, _ = rollout(env, jax.vmap(env.expert_action), key, num_envs, steps)
      dis, ct = jax.vmap(learned)(params, stats)
      return e["disagreement"], e["consensus_time"][-1], dis, ct

    e_dis, e_ct, p_dis, p_ct = jax.device_get(jax.jit(both)(params, stats))
    out[(topology, n)] = {"time": np.arange(steps + 1) * env.dt, "expert": e_dis, "policy": p_dis,
                          "expert_ct": e_ct, "policy_ct": p_ct}
  return out


def _meets_target(cell: dict, method: str) -> bool:
  """Within TARGET_RATIO of the expert's consensus time, and reaching consensus in at least as many
  episodes as the expert (a policy fast on the few episodes it solves does not count)."""
  ratio, reached = cell[method]["ratio"], cell[method]["reached"]
  return bool(np.isfinite(ratio) and ratio <= TARGET_RATIO and reached >= cell["expert_reached"])


def target_verdict(cells: list[dict]) -> str:
  """The issue's target over the unseen N = 100 cells where the expert reaches consensus at all (on
  the others, e.g. a 100-robot line within the horizon, there is no consensus time to compare)."""
  n100 = [c for c in cells if c["N"] == 100 and c["topology"] != "weak"]
  judged = [c for c in n100 if c["expert_reached"] > 0]
  if not judged:
    return "not evaluated at this scale (no N = 100 cell where the expert reaches consensus)"
  skipped = sorted(c["topology"] for c in n100 if c["expert_reached"] == 0)
  verdict = ", ".join(f"{m}: " + ("met" if all(_meets_target(c, m) for c in judged) else "not met") for m in METHODS)
  where = f"judged on {', '.join(c['topology'] for c in judged)}"
  return f"{verdict} ({where}" + (f"; the expert never reaches consensus on {', '.join(skipped)})" if skipped else ")")


def run(out_dir, scale: str = "small", seeds: int | None = None, timesteps: int | None = None, seed: int = 0,
        ppo_set: dict | None = None) -> dict:
  """Train DAgger, BC and PPO (all seeds), evaluate on the grid and write consensus.md, results.json,
  consensus_curves.png, generalization.png and imitation_loss.png under <out_dir>/consensus/."""
  s = settings(scale, seeds, timesteps, ppo_set)
  out = Path(out_dir) / "consensus"
  out.mkdir(parents=True, exist_ok=True)
  print(f"consensus ({scale}): DAgger, BC ({s.imitation.num_iterations} iterations) and PPO "
        f"({s.ppo.num_updates * s.ppo.steps_per_update:,} env steps) x {s.seeds} seeds on N=6", flush=True)
  params, losses = {}, {}
  for mode in ("dagger", "bc"):
    params[mode], losses[mode] = train_imitation(dataclasses.replace(s.imitation, mode=mode), s.seeds, seed, s.chunk)
  ppo_run = common.train_ppo(out / "runs", "consensus", TRAIN_ENV, POLICY, {}, s.ppo, seed)
  from mjx_graphrl.studies.transfer import restore_params
  params["ppo"], ppo_stats = restore_params(ppo_run, s.ppo)

  # Stack methods x seeds into one leading axis [M * S]; imitation sees raw observations.
  nodes_stats = {"nodes": ppo_stats["nodes"]}
  stats = {m: (nodes_stats if m == "ppo" else _identity_stats(nodes_stats)) for m in METHODS}
  stack = lambda trees: jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *trees)
  all_params, all_stats = stack([params[m] for m in METHODS]), stack([stats[m] for m in METHODS])
  cells = [(t, 6) for t in FIGURE_TOPOLOGIES] + [c for c in s.generalization if c not in
                                                  [(t, 6) for t in FIGURE_TOPOLOGIES]]
  grid = evaluate_grid(cells, all_params, all_stats, s.eval_envs, s.eval_steps, jax.random.PRNGKey(seed + 1))

  rows, results = [], {"scale": scale, "first_seed": seed, "seeds": s.seeds, "interval": "95% Student-t over seeds",
                       "imitation": dataclasses.asdict(s.imitation), "ppo": dataclasses.asdict(s.ppo),
                       "target_ratio": TARGET_RATIO, "cells": []}
  k = s.seeds
  for (topology, n), g in grid.items():
    cell = {"topology": topology, "N": n, "seen": n == 6 and topology in TRAIN_ENV["topology"],
            "expert_reached": float(np.mean(g["expert_ct"] > 0)),
            "expert_time": (float(np.mean(g["expert_ct"][g["expert_ct"] > 0])) if (g["expert_ct"] > 0).any()
                            else math.nan)}
    row = [topology, n, "yes" if cell["seen"] else "no",
           "-" if math.isnan(cell["expert_time"]) else f"{cell['expert_time']:.2f} ({cell['expert_reached']:.0%})"]
    for i, m in enumerate(METHODS):
      ct = g["policy_ct"][i * k:(i + 1) * k]
      ratio = paired_time_ratio(g["expert_ct"], ct)  # [S]
      mean, low, high = common.mean_ci(ratio)
      reached = float(np.mean(ct > 0))
      cell[m] = {"reached": reached, "reached_per_seed": np.mean(ct > 0, axis=1), "ratio_per_seed": ratio,
                 "ratio": mean, "ratio_low": low, "ratio_high": high,
                 "final_disagreement": float(np.mean(g["policy"][i * k:(i + 1) * k, -1]))}
      judged = int(np.sum(np.isfinite(ratio)))  # seeds with an episode both reached: what the mean is over
      row.append(f"{common.format_ci(mean, low, high)} ({reached:.0%}" + (f"; {judged} of {k} seeds)" if judged < k
                                                                          else ")"))
    results["cells"].append(cell)
    rows.append(row)

  verdict = target_verdict(results["cells"])
  results["target_verdict"] = verdict
  _figures(out, grid, k, losses, results)
  md = [f"# Swarm consensus (seed 000), scale `{scale}`", "",
        *common.overrides_note(seeds, timesteps, ppo_set, seed),
        (f"Seed 000's consensus network trained on N = 6 ({', '.join(TRAIN_ENV['topology'])} graphs) by DAgger and "
        f"BC ({s.imitation.num_iterations} iterations of {s.imitation.num_envs} x {s.imitation.rollout_length} "
        f"steps) and by PPO ({s.ppo.num_updates * s.ppo.steps_per_update:,} env steps), {s.seeds} seeds each. "
        f"Every cell: {s.eval_envs} episodes of {s.eval_steps} steps from the same initial positions and graphs "
        "for the expert and every controller. Expert: mean consensus time [s] (fraction of episodes that "
        "reached consensus). Methods: consensus time / the expert's on the same episode, mean over seeds "
        "[95% Student-t CI] (fraction of episodes that reached consensus; where fewer than all, the seeds "
        "with an episode that both reached, which the mean is over). Only episodes that both the expert "
        "and the controller brought to consensus are timed, so read a ratio with its fraction."), "",
        common.markdown_table(["topology", "N", "seen in training", "expert time [s]",
                               *[f"{m} time / expert" for m in METHODS]], rows), "",
        f"Target (within {TARGET_RATIO}x the expert on unseen N = 100 graphs): {verdict}.", "",
        ("Figures: `consensus_curves.png` (disagreement vs time at N = 6, expert dashed), `generalization.png` "
        "(time ratio per cell), `imitation_loss.png` (BC vs DAgger); the PPO run is under `runs/`.")]
  if scale == "small":
    md += ["", "Small scale: short training and few episodes; it checks the pipeline."]
  common.write_report(out, "consensus", md, results)
  return results


def _figures(out: Path, grid: dict, k: int, losses: dict, results: dict) -> None:
  fig, axes = common.figure(len(FIGURE_TOPOLOGIES), cols=2)
  for ax, topology in zip(axes, FIGURE_TOPOLOGIES):
    g = grid[(topology, 6)]
    ax.semilogy(g["time"], g["expert"].mean(axis=1), "k--", label="expert")
    for i, m in enumerate(METHODS):
      curve = g["policy"][i * k].mean(axis=1)  # seed 0, mean over episodes
      ax.semilogy(g["time"], np.maximum(curve, 1e-12), "-", color=f"C{i}", label=f"{m} (seed 0)")
    ax.set_title(f"{topology}, N = 6", fontsize=10)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("disagreement")
    ax.grid(True, which="both", alpha=0.3)
  axes[0].legend(fontsize=7)
  common.save(fig, out / "consensus_curves.png")

  plot_generalization(results, out / "generalization.png")

  plot_imitation_loss(losses, out / "imitation_loss.png")


def plot_imitation_loss(losses: dict[str, np.ndarray], path: Path) -> None:
  """Per mode, the loss [iterations, seeds]: mean over seeds and its interval on a log axis, the band
  cut at the lowest seed's loss (a t-interval of a positive loss may reach below 0, which a log axis
  once drew as a spike to 1e-12, as if the loss had vanished)."""
  fig, (ax,) = common.figure(1)
  for i, (mode, loss) in enumerate(losses.items()):
    mean, low, high = common.mean_ci(loss, axis=1)
    it = np.arange(1, len(loss) + 1)
    ax.semilogy(it, mean, color=f"C{i}", label=mode)
    if np.isfinite(low).any():
      ax.fill_between(it, np.maximum(low, np.nanmin(loss, axis=1)), high, color=f"C{i}", alpha=0.2, lw=0)
  ax.set_xlabel("iteration")
  ax.set_ylabel("imitation loss (MSE to expert)")
  ax.set_title("BC vs DAgger", fontsize=10)
  ax.grid(True, which="both", alpha=0.3)
  ax.legend(fontsize=7)
  common.save(fig, path)


def untimed_label(cell: dict, method: str) -> str:
  """Why a cell of the generalization figure has no ratio for `method`: the expert or the method never
  reached consensus there, or no episode where both did ("none reached" once said so of a method that
  reached it in every episode where the expert never did)."""
  if not cell["expert_reached"]:
    return "expert never reached" if cell[method]["reached"] else "neither reached"
  return "none reached" if not cell[method]["reached"] else "no common episode"


def plot_generalization(results: dict, path: Path) -> None:
  """Bars of each method's consensus time / the expert's per cell, with their intervals, on a log axis
  (ratios from 0.05 to 40 sit side by side: on a linear one a 24x [-278, 326] flattened every bar near
  1); an interval reaching 0 or below is drawn down to the axis' bottom. A cell where no episode was
  timed gets no bar (not a zero-height one, which would read as the best ratio)."""
  cells = results["cells"]
  fig, (ax,) = common.figure(1, size=(max(5.0, 0.9 * len(cells)), 3.6))
  x = np.arange(len(cells))
  ratios = {m: tuple(np.array([np.nan if c[m][key] is None else c[m][key] for c in cells], np.float64)
                     for key in ("ratio", "ratio_low", "ratio_high"))  # None: a NaN read back from results.json
            for m in METHODS}
  positive = [r for mean, _, _ in ratios.values() for r in mean if np.isfinite(r) and r > 0]
  bottom = min([0.01, 0.5 * min(positive)] if positive else [0.01])
  for i, m in enumerate(METHODS):
    mean, low, high = ratios[m]
    err = np.stack([mean - np.maximum(low, bottom), high - mean])
    at = x + (i - 1) * 0.27
    timed = np.isfinite(mean)
    ax.bar(at[timed], mean[timed], 0.27, yerr=np.nan_to_num(err[:, timed]), capsize=2, color=f"C{i}", label=m)
    for xi, c in zip(at[~timed], [c for c, t in zip(cells, timed) if not t]):
      ax.text(xi, 2 * bottom, untimed_label(c, m), rotation=90, fontsize=5, color=f"C{i}", ha="center",
              va="bottom")
  ax.set_yscale("log")
  ax.set_ylim(bottom=bottom)
  ax.axhline(1.0, color="k", lw=0.8)
  ax.axhline(TARGET_RATIO, color="r", lw=0.8, ls="--", label=f"{TARGET_RATIO}x expert")
  ax.set_xticks(x, [f"{c['topology']}\nN={c['N']}" for c in cells], fontsize=7)
  ax.set_ylabel("consensus time / expert")
  ax.set_title("trained on N = 6: consensus time relative to the expert", fontsize=10)
  ax.legend(fontsize=7)
  ax.grid(True, axis="y", alpha=0.3)
  common.save(fig, path)
