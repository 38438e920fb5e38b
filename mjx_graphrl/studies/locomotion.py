"""Seed 001's locomotion experiments: GCN vs RecGCN on legged6 (its Fig. 5.1), FNN (mlp) vs RecGCN on
legged6, legged10, legged18 (Figs. 5.3-5.5) and legged6_multijoint (Fig. 5.6).

Every (creature, policy) is one PPO run of all seeds at once (`algo.num_seeds`, vmapped); its
deterministic evaluations give return curves (mean over seeds, 95% Student-t band) and the final return
with its interval. The table then says, for each of the seed's claims, whether it holds here: a claim
"A beats B" holds where A's final mean is higher and the two intervals do not overlap, is "not
significant" where the means order as claimed but the intervals overlap, is "not supported" where they
order the other way but overlap, and does not hold only where the reverse order is significant. A claim
"A >= B" (A does as well as B) is only refuted by the reverse order being significant; where the
intervals overlap it is "consistent" (a tie), whichever way the means order. Fig. 5.5's claim also says
that the FNN declines: that part holds only where its last evaluation is below an earlier one for the
seeds together (a Student-t interval of the per-seed change wholly below 0, 95% Bonferroni-corrected
over the earlier evaluations); where it does not, the claim is "not supported" whatever the final order.
Non-overlap of two 95% intervals is stricter than a 5% two-sample test, so "not significant" is the
usual verdict for "beats" at a few seeds. Episode lengths and the return above the healthy bonus tell a
creature that walks from one that only stands.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np

from mjx_graphrl.algos.ppo import PPOConfig
from mjx_graphrl.envs import make_env
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.studies import common

# (key, title, creature, policies)
EXPERIMENTS = {
  "fig5_1": ("GCN vs RecGCN, legged6 (seed 001 Fig. 5.1)", "legged6", ("gcn", "recgcn")),
  "fig5_3": ("FNN vs RecGCN, legged6 (Fig. 5.3)", "legged6", ("mlp", "recgcn")),
  "fig5_4": ("FNN vs RecGCN, legged10 (Fig. 5.4)", "legged10", ("mlp", "recgcn")),
  "fig5_5": ("FNN vs RecGCN, legged18 (Fig. 5.5)", "legged18", ("mlp", "recgcn")),
  "fig5_6": ("FNN vs RecGCN, legged6_multijoint (Fig. 5.6)", "legged6_multijoint", ("mlp", "recgcn")),
}
# The seed's claims: (experiment, winner, loser, at_least, declines, what the seed says); at_least: the
# claim is "winner >= loser" (does as well), not "winner beats loser"; declines: a policy whose return
# the seed says falls over training (None: no such part).
CLAIMS = (
  ("fig5_1", "recgcn", "gcn", False, None, "RecGCN beats GCN at 6 legs"),
  ("fig5_3", "mlp", "recgcn", False, None, "the FNN beats RecGCN at 6 legs"),
  ("fig5_4", "mlp", "recgcn", False, None, "the FNN beats RecGCN at 10 legs"),
  ("fig5_5", "recgcn", "mlp", True, "mlp",
   "at 18 legs the FNN declines while RecGCN holds (the FNN's return falls; RecGCN >= FNN)"),
  # Its discussion (chapter VI): "the FNN has effectively leveraged the capabilities of RecGCN", read as
  # "matched or beat it".
  ("fig5_6", "mlp", "recgcn", True, None,
   "on the multi-joint creature the FNN does as well as RecGCN (FNN >= RecGCN)"),
)


@dataclasses.dataclass(frozen=True)
class LocomotionSettings:
  """What one scale of the study runs."""

  experiments: tuple[str, ...]
  """Keys of EXPERIMENTS."""
  algo: PPOConfig
  """PPO settings of every run (num_seeds seeds each)."""
  env_overrides: tuple[tuple[str, object], ...] = ()
  """Fields replaced in every creature's config."""
  policy_overrides: tuple[tuple[str, tuple[tuple[str, object], ...]], ...] = ()
  """Per policy name, fields replaced in its config."""


def settings(scale: str, seeds: int | None = None, timesteps: int | None = None, ppo_set: dict | None = None,
             experiments: tuple[str, ...] | None = None) -> LocomotionSettings:
  """The scale's settings with the overrides (common.override_ppo); `experiments` (keys of EXPERIMENTS)
  replaces the scale's own list."""
  if scale == "small":  # 2 updates of 4 envs per run: the pipeline, not learning (~1 min per run on a CPU)
    algo = PPOConfig(total_timesteps=80, num_envs=4, unroll_length=5, num_unrolls=2, num_minibatches=2,
                     update_epochs=2, num_seeds=2, num_evals=2, eval_envs=2)
    s = LocomotionSettings(("fig5_3",), algo, (("episode_length", 20),),
                           (("recgcn", (("k", 2), ("hidden_size", 16), ("head_sizes", (16,)))),
                            ("gcn", (("hidden_size", 16),)), ("mlp", (("hidden_sizes", (16, 16)),))))
  else:  # the issue's budget with the massively parallel preset (configs/algo/ppo.yaml), seed 001's K = 6
    algo = PPOConfig(total_timesteps=10_000_000, reward_scaling=10.0, num_seeds=5, num_evals=20)
    s = LocomotionSettings(tuple(EXPERIMENTS), algo)
  if experiments is not None:
    unknown = [e for e in experiments if e not in EXPERIMENTS]
    if unknown:
      raise ConfigError(f"unknown locomotion experiment '{unknown[0]}'; valid choices: {', '.join(EXPERIMENTS)}")
    if not experiments:
      raise ConfigError(f"no locomotion experiment named; valid choices: {', '.join(EXPERIMENTS)}")
    s = dataclasses.replace(s, experiments=tuple(dict.fromkeys(experiments)))
  return dataclasses.replace(s, algo=common.override_ppo(s.algo, seeds, timesteps, ppo_set))


def _separated(above: np.ndarray, below: np.ndarray) -> bool:
  """Whether `above`'s 95% interval lies wholly above `below`'s (per-seed values [S] each)."""
  (_, low, _), (_, _, high) = common.mean_ci(above), common.mean_ci(below)
  return bool(np.isfinite(low) and np.isfinite(high) and low > high)


def claim_verdict(winner: np.ndarray, loser: np.ndarray, at_least: bool = False) -> str:
  """Whether "winner beats loser" (at_least: "winner >= loser") holds on final returns per seed [S] each
  (see the module docstring). Non-finite seeds are left out, as in the table's means and intervals
  (mean_ci)."""
  wm, lm = float(common.mean_ci(winner)[0]), float(common.mean_ci(loser)[0])
  if not (np.isfinite(wm) and np.isfinite(lm)):
    return "no finite returns"
  if min(int(np.isfinite(np.asarray(v, float)).sum()) for v in (winner, loser)) < 2:  # no interval to compare
    order = "in the claimed order" if wm > lm else "in the other order"
    return f"untested (fewer than 2 finite seeds, no interval; means {order})"
  if wm > lm and _separated(winner, loser):
    return "holds"
  if _separated(loser, winner):
    return "does not hold (the reverse is significant)"
  if at_least:  # a tie is what the claim allows
    order = "in the claimed order" if wm >= lm else "in the other order"
    return f"consistent (a tie: intervals overlap, means {order})"
  if wm > lm:
    return "not significant (intervals overlap)"
  return "not supported (means in the other order; intervals overlap)"


def decline_verdict(steps, returns) -> tuple[bool | None, str]:
  """Whether a return curve (env steps [E], returns evaluations x seeds [E, S]) declines: its last
  evaluation below an earlier one for the seeds together, the Student-t interval of the per-seed
  change wholly below 0. The interval is 95% Bonferroni-corrected over the E - 1 earlier evaluations
  (each at 1 - 0.05 / (E - 1)): testing the change from the best of them alone, picked from the same
  data, read a flat curve of 10 evaluations x 5 seeds as falling 11% of the time, not 2.5%. Returns
  (declines, what was seen); declines is None where there is nothing to compare (fewer than 2
  evaluations with a finite mean)."""
  x = np.asarray(returns, np.float64)
  with np.errstate(invalid="ignore"), warnings.catch_warnings():
    warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN evaluation has a NaN mean
    means = np.nanmean(np.where(np.isfinite(x), x, np.nan), axis=1)
  if x.shape[0] < 2 or not np.isfinite(means[-1]) or not np.isfinite(means[:-1]).any():
    return None, "fewer than 2 evaluations with finite returns"
  best = int(np.nanargmax(means[:-1]))
  if means[-1] >= means[best]:
    return False, f"its last evaluation is its best, {means[-1]:,.0f}"
  level = 1 - (1 - common.LEVEL) / (x.shape[0] - 1)
  change, low, high = common.mean_ci(x[-1] - x[:-1], level=level)  # [E - 1] each
  fell = np.isfinite(high) & (high < 0)
  ref = int(np.argmin(np.where(np.isfinite(high), high, np.inf))) if fell.any() else best  # the surest fall
  seen = (f"{means[ref]:,.0f} at {steps[ref]:,} env steps, {means[-1]:,.0f} at the last evaluation; "
          f"change per seed {change[ref]:,.0f} [{low[ref]:,.0f}, {high[ref]:,.0f}]")
  if fell.any():
    return True, seen
  return False, f"a fall within the seeds' spread: {seen}"


def with_decline(verdict: str, policy: str, fell: bool | None, seen: str) -> str:
  """A claim's verdict on final returns (claim_verdict) joined with its "`policy` declines" part
  (decline_verdict's (fell, seen)): without the fall the claim is not supported, whatever the order."""
  if fell is None:
    return f"untested: {policy} has {seen}; final returns: {verdict}"
  if fell:
    return f"{verdict}; {policy} declines: {seen}"
  return f"not supported: {policy} does not decline ({seen}); final returns: {verdict}"


def run(out_dir, scale: str = "small", seeds: int | None = None, timesteps: int | None = None, seed: int = 0,
        ppo_set: dict | None = None, experiments: tuple[str, ...] | None = None) -> dict:
  """Train every run, then write locomotion.md, results.json and a figure per experiment under
  <out_dir>/locomotion/. `experiments` picks some of EXPERIMENTS (default: the scale's). Returns the
  results dict."""
  s = settings(scale, seeds, timesteps, ppo_set, experiments)
  out = Path(out_dir) / "locomotion"
  out.mkdir(parents=True, exist_ok=True)
  env_over = dict(s.env_overrides)
  policy_over = {name: dict(kv) for name, kv in s.policy_overrides}
  pairs = list(dict.fromkeys((EXPERIMENTS[e][1], p) for e in s.experiments for p in EXPERIMENTS[e][2]))
  print(f"locomotion ({scale}): {len(pairs)} PPO runs x {s.algo.num_seeds} seeds x "
        f"{s.algo.num_updates * s.algo.steps_per_update:,} env steps", flush=True)
  # Only metrics.csv is read: runs copied back without their checkpoints are reused too.
  runs, curves = common.train_pairs(out / "runs", pairs, env_over, policy_over, s.algo, seed,
                                    need_policy=False)

  results = {"scale": scale, "first_seed": seed, "algo": dataclasses.asdict(s.algo),
             "interval": "95% Student-t over seeds",
             "runs": {}, "experiments": {}, "claims": []}
  # A creature that only stays upright earns healthy_reward per step: what is left is walking.
  bonus = {env: make_env(env, **env_over).config.healthy_reward for env, _ in pairs}
  for (env, policy), (steps, returns) in curves.items():
    mean, low, high = common.mean_ci(returns[-1])
    length = common.final_eval_length(runs[(env, policy)].run_dir)
    results["runs"][f"{env}/{policy}"] = {"env_steps": steps, "returns": returns, "final_mean": mean,
                                          "final_low": low, "final_high": high, "final_length": length,
                                          "above_healthy": float(mean - bonus[env] * length),
                                          "run_dir": str(runs[(env, policy)].run_dir)}
  fig, axes = common.figure(len(s.experiments))
  rows = []
  for ax, key in zip(axes, s.experiments):
    title, env, policies = EXPERIMENTS[key]
    common.plot_return_curves(ax, {p: curves[(env, p)] for p in policies}, title)
    results["experiments"][key] = {"title": title, "env": env, "policies": list(policies)}
    for p in policies:
      r = results["runs"][f"{env}/{p}"]
      ci = common.format_ci(r["final_mean"], r["final_low"], r["final_high"])
      finite = int(np.isfinite(np.asarray(r["returns"][-1], float)).sum())  # those the mean and interval use
      rows.append([key, env, p, finite, ci, f"{r['final_length']:.0f}", common.format_number(r["above_healthy"])])
  common.save(fig, out / "locomotion.png")
  for key in s.experiments:  # one figure per experiment as well, as the seed's
    title, env, policies = EXPERIMENTS[key]
    f, (ax,) = common.figure(1)
    common.plot_return_curves(ax, {p: curves[(env, p)] for p in policies}, title)
    common.save(f, out / f"{key}.png")

  claim_rows = []
  for key, winner, loser, at_least, declines, text in CLAIMS:
    if key not in s.experiments:
      verdict = "experiment not run"
    else:
      env = EXPERIMENTS[key][1]
      verdict = claim_verdict(curves[(env, winner)][1][-1], curves[(env, loser)][1][-1], at_least)
      if declines is not None:  # the claim holds only with the fall it names
        verdict = with_decline(verdict, declines, *decline_verdict(*curves[(env, declines)]))
    results["claims"].append({"experiment": key, "claim": text, "verdict": verdict})
    claim_rows.append([key, text, verdict])
  budget = f"{s.algo.num_updates * s.algo.steps_per_update:,} env steps per seed, {s.algo.num_seeds} seeds"
  md = [f"# Locomotion (seed 001), scale `{scale}`", "",
        *common.overrides_note(seeds, timesteps, ppo_set, seed, experiments=experiments),
        (f"PPO, {budget}, {s.algo.num_envs} envs per seed. Final return: mean over seeds of the last "
        "deterministic evaluation, with its 95% Student-t interval."), "",
        common.markdown_table(["experiment", "creature", "policy", "seeds", "final return [95% CI]",
                               "episode length", "return above the healthy bonus"], rows), "",
        ("The last two columns tell standing from walking: a creature that only stays upright earns the healthy "
         "bonus (`healthy_reward` per step, 1 by default) for every step it lasts; the return above the bonus "
         "(mean over seeds) is what forward progress less the costs earned."), "",
        "## The seed's claims", "",
        common.markdown_table(["experiment", "seed 001 says", "here"], claim_rows), "",
        "Figures: `locomotion.png` (all panels) and one `<experiment>.png` each; run directories under `runs/`."]
  if scale == "small":
    md += ["", "Small scale: far too little training for the verdicts to mean anything; it checks the pipeline."]
  common.write_report(out, "locomotion", md, results)
  return results
