"""Zero-shot size transfer in the manner of NerveNet: a GCN / RecGCN trained on a small creature runs,
without retraining, on bigger ones, against a policy trained on the bigger one from scratch with the
same budget.

Graph policies' parameters do not depend on the number of nodes, and PPO's observation normalizer keeps
per-feature statistics of `obs["nodes"]` [F], so both carry over; the flat `obs["state"]` statistics
(size-specific, unread by graph policies) are dropped. Zero-shot and from-scratch returns come from the
same evaluation (PPO's deterministic `evaluate`, the same `eval_envs` episodes from the same keys), per
seed; the table gives means with 95% Student-t intervals and the zero-shot / scratch ratio of the means
(the issue's target: >= 50% on legged18).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import numpy as np

from mjx_graphrl.algos.ppo import PPOConfig, PPOState, make_train
from mjx_graphrl.algos.ppo_run import latest_policy, load_policy, seed_keys
from mjx_graphrl.envs import make_env
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.policies import GRAPH_POLICIES, make_policy
from mjx_graphrl.studies import common

TARGET_RATIO = 0.5
CREATURES = ("legged6", "legged10", "legged18")


@dataclasses.dataclass(frozen=True)
class TransferSettings:
  """What one scale of the study runs."""

  policies: tuple[str, ...]
  """Graph policies compared."""
  transfers: tuple[tuple[str, str], ...]
  """(source creature, target creature) pairs."""
  algo: PPOConfig
  """PPO settings of every run (source and from-scratch alike: the same budget)."""
  env_overrides: tuple[tuple[str, object], ...] = ()
  policy_overrides: tuple[tuple[str, tuple[tuple[str, object], ...]], ...] = ()


def settings(scale: str, seeds: int | None = None, timesteps: int | None = None, ppo_set: dict | None = None,
             policies: tuple[str, ...] | None = None,
             transfers: tuple[tuple[str, str], ...] | None = None) -> TransferSettings:
  """The scale's settings with the overrides (common.override_ppo); `policies` (of GRAPH_POLICIES) and
  `transfers` ((source, target) pairs of CREATURES) replace the scale's own."""
  if scale == "small":
    algo = PPOConfig(total_timesteps=80, num_envs=4, unroll_length=5, num_unrolls=2, num_minibatches=2,
                     update_epochs=2, num_seeds=2, num_evals=1, eval_envs=2)
    s = TransferSettings(("gcn",), (("legged6", "legged10"),), algo, (("episode_length", 20),),
                         (("gcn", (("hidden_size", 16),)), ("recgcn", (("k", 2), ("hidden_size", 16)))))
  else:
    algo = PPOConfig(total_timesteps=10_000_000, reward_scaling=10.0, num_seeds=5, num_evals=20)
    s = TransferSettings(("gcn", "recgcn"), (("legged6", "legged10"), ("legged6", "legged18"),
                                             ("legged10", "legged18")), algo)
  if policies is not None:
    bad = [p for p in policies if p not in GRAPH_POLICIES]
    if bad:
      raise ConfigError(f"transfer: unknown or untransferable policy '{bad[0]}'; valid choices: "
                        f"{', '.join(GRAPH_POLICIES)} (mlp is tied to one creature's size)")
    if not policies:
      raise ConfigError(f"transfer: no policy named; valid choices: {', '.join(GRAPH_POLICIES)}")
    s = dataclasses.replace(s, policies=tuple(dict.fromkeys(policies)))
  if transfers is not None:
    for pair in transfers:
      if len(pair) != 2 or any(c not in CREATURES for c in pair) or pair[0] == pair[1]:
        raise ConfigError(f"transfer: '{':'.join(pair)}' is not SOURCE:TARGET of two different creatures of "
                          f"{', '.join(CREATURES)}")
    if not transfers:
      raise ConfigError("transfer: no SOURCE:TARGET pair named")
    s = dataclasses.replace(s, transfers=tuple(dict.fromkeys(tuple(p) for p in transfers)))
  return dataclasses.replace(s, algo=common.override_ppo(s.algo, seeds, timesteps, ppo_set))


def restore_params(run: common.PPORun, algo: PPOConfig):
  """(params, obs_stats) of every seed [S, ...] from the run's latest saved policy (or checkpoint)."""
  env = make_env(run.env, **run.env_overrides)
  policy = make_policy(run.policy, env, **run.policy_overrides)
  return load_policy(latest_policy(run.run_dir), algo, env, policy)


def zero_shot_returns(params, obs_stats, env, policy_name: str, policy_overrides: dict, algo: PPOConfig,
                      seed: int) -> tuple[np.ndarray, np.ndarray]:
  """Deterministic evaluation of per-seed params [S, ...] on the target `env`, with PPO's evaluate and
  the evaluation keys run_ppo uses, so that it matches the from-scratch run's own final evaluation.
  Returns (mean return [S], mean episode length [S])."""
  policy = make_policy(policy_name, env, **policy_overrides)
  evaluate = make_train(algo, env, policy).evaluate
  stats = {k: v for k, v in obs_stats.items() if k != "state"}  # [obs_dim] statistics are size-specific
  # evaluate reads only params and obs_stats of the state.
  state = PPOState(params, None, stats, None, None, None, None, None, None)
  out = jax.device_get(jax.jit(jax.vmap(evaluate))(state, seed_keys(seed + 10_000, algo.num_seeds)))
  return np.asarray(out["eval_return"]), np.asarray(out["eval_length"])


def run(out_dir, scale: str = "small", seeds: int | None = None, timesteps: int | None = None, seed: int = 0,
        ppo_set: dict | None = None, policies: tuple[str, ...] | None = None,
        transfers: tuple[tuple[str, str], ...] | None = None) -> dict:
  """Train every (creature, policy), evaluate each source's params on its targets, and write
  transfer.md, results.json, transfer.png and curves.png under <out_dir>/transfer/. `policies` and
  `transfers` replace the scale's own (see `settings`)."""
  s = settings(scale, seeds, timesteps, ppo_set, policies, transfers)
  out = Path(out_dir) / "transfer"
  out.mkdir(parents=True, exist_ok=True)
  env_over = dict(s.env_overrides)
  policy_over = {name: dict(kv) for name, kv in s.policy_overrides}
  creatures = list(dict.fromkeys(c for pair in s.transfers for c in pair))
  pairs = [(c, p) for p in s.policies for c in creatures]
  evals = len(s.transfers) * len(s.policies)
  print(f"transfer ({scale}): {len(pairs)} PPO runs x {s.algo.num_seeds} seeds, then {evals} zero-shot "
        f"evaluation{'s' if evals != 1 else ''}", flush=True)
  runs, curves = common.train_pairs(out / "runs", pairs, env_over, policy_over, s.algo, seed)

  results = {"scale": scale, "first_seed": seed, "algo": dataclasses.asdict(s.algo),
             "interval": "95% Student-t over seeds",
             "target_ratio": TARGET_RATIO, "transfers": []}
  rows = []
  from tqdm.auto import tqdm
  target_envs = {t: make_env(t, **env_over) for t in dict.fromkeys(t for _, t in s.transfers)}  # one per target
  for policy in s.policies:
    # One restore per source (legged6 feeds two targets at full scale).
    sources = dict.fromkeys(src for src, _ in s.transfers)
    restored = {src: restore_params(runs[(src, policy)], s.algo) for src in sources}
    for source, target in tqdm(s.transfers, desc=f"zero-shot {policy}"):
      params, stats = restored[source]
      target_env = target_envs[target]
      zero, zero_len = zero_shot_returns(params, stats, target_env, policy, policy_over.get(policy, {}), s.algo, seed)
      scratch = curves[(target, policy)][1][-1]  # the target run's final evaluation, per seed
      scratch_len = common.final_eval_length(runs[(target, policy)].run_dir)
      on_source = curves[(source, policy)][1][-1]
      z, sc, src = common.mean_ci(zero), common.mean_ci(scratch), common.mean_ci(on_source)
      # Only against a positive from-scratch mean: below 0, a worse zero-shot return gives a larger ratio.
      ratio = float(z[0] / sc[0]) if sc[0] > 0 else float("nan")
      ratio_low, ratio_high = common.ratio_ci(zero, scratch)
      # A creature that only stays upright earns healthy_reward per step: what is left is walking.
      bonus = target_env.config.healthy_reward
      above = (float(z[0] - bonus * zero_len.mean()), float(sc[0] - bonus * scratch_len))
      results["transfers"].append({
        "policy": policy, "source": source, "target": target, "zero_shot": zero, "scratch": scratch,
        "source_return": on_source, "zero_shot_ci": z, "scratch_ci": sc, "source_ci": src, "ratio": ratio,
        "ratio_ci": [ratio_low, ratio_high],
        "meets_target": bool(ratio >= TARGET_RATIO) if target == "legged18" else None,
        "zero_shot_length": zero_len, "scratch_length": scratch_len, "healthy_reward": bonus,
        "above_healthy": {"zero_shot": above[0], "scratch": above[1]}})
      mark = ("yes" if ratio >= TARGET_RATIO else "no") if target == "legged18" else ""
      rows.append([policy, source, target, common.format_ci(*src), common.format_ci(*z), common.format_ci(*sc),
                   (f"{ratio:.0%}" + (f" [{ratio_low:.0%}, {ratio_high:.0%}]" if np.isfinite(ratio_low) else ""))
                   if np.isfinite(ratio) else "-", mark,
                   f"{zero_len.mean():.0f} / {scratch_len:.0f}", " / ".join(map(common.format_number, above))])

  # Bars: zero-shot vs scratch per transfer, with the intervals.
  fig, (ax,) = common.figure(1, size=(max(5.0, 1.6 * len(rows)), 3.6))
  labels = [f"{t['policy']}\n{t['source']}->{t['target']}" for t in results["transfers"]]
  x = np.arange(len(labels))
  for j, (key, name) in enumerate((("zero_shot_ci", "zero-shot"), ("scratch_ci", "from scratch"))):
    mean = np.array([t[key][0] for t in results["transfers"]])
    err = np.array([[m - t[key][1], t[key][2] - m] for m, t in zip(mean, results["transfers"])]).T
    ax.bar(x + (j - 0.5) * 0.38, mean, 0.38, yerr=np.nan_to_num(err), capsize=3, label=name)
  ax.set_xticks(x, labels, fontsize=7)
  ax.set_ylabel("final evaluation return")
  ax.set_title("zero-shot size transfer vs training on the target", fontsize=10)
  ax.legend(fontsize=7)
  ax.grid(True, axis="y", alpha=0.3)
  common.save(fig, out / "transfer.png")
  fig, axes = common.figure(len(creatures))
  for ax, c in zip(axes, creatures):
    common.plot_return_curves(ax, {p: curves[(c, p)] for p in s.policies}, f"{c}: training curves")
  common.save(fig, out / "curves.png")

  budget = f"{s.algo.num_updates * s.algo.steps_per_update:,} env steps per seed, {s.algo.num_seeds} seeds"
  md = [f"# Zero-shot size transfer, scale `{scale}`", "",
        *common.overrides_note(seeds, timesteps, ppo_set, seed, policies=policies, transfers=transfers),
        (f"PPO, {budget}, for every run (sources and from-scratch targets alike). Returns: mean over seeds of "
        "the deterministic evaluation, 95% Student-t interval; ratio = zero-shot mean / from-scratch mean "
        "(only where that is positive) [95% Fieller interval, Welch's t; none where the from-scratch mean "
        "is not significantly above 0]. "
        f"Target: >= {TARGET_RATIO:.0%} of the from-scratch return on legged18."), "",
        common.markdown_table(["policy", "trained on", "tested on", "return on source", "zero-shot on target",
                               "from scratch on target", "ratio", f">= {TARGET_RATIO:.0%} on legged18",
                               "episode length zero-shot / scratch", "return above the healthy bonus zero-shot / "
                               "scratch"], rows), "",
        ("The last two columns tell standing from walking: a creature that only stays upright earns the healthy "
         "bonus (`healthy_reward` per step, 1 by default) for every step it lasts, so a ratio near 100% can "
         "mean both policies merely stand; the return above the bonus is what walking (forward progress less "
         "the costs) earned, from the means over seeds."), "",
        "Figures: `transfer.png` (zero-shot vs from scratch), `curves.png` (training curves); runs under `runs/`."]
  if scale == "small":
    md += ["", "Small scale: far too little training for the numbers to mean anything; it checks the pipeline."]
  common.write_report(out, "transfer", md, results)
  return results
