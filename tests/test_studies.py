"""Each study at small scale through its CLI: the files it writes, and what its tables and numbers say."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, cpu_subprocess_env

from mjx_graphrl.studies import common
from mjx_graphrl.studies.locomotion import claim_verdict, decline_verdict, with_decline


def study(name, tmp_path, files, timeout=600):
  """Run a study at small scale through its CLI; check it wrote `files` (non-empty) and return its
  output folder and results.json."""
  env = cpu_subprocess_env()
  result = subprocess.run([sys.executable, "-m", "mjx_graphrl.studies", name, "--scale", "small", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env,
                          check=False)
  assert result.returncode == 0, result.stderr[-3000:]
  out = tmp_path / name
  for file in (*files, "results.json"):
    assert (out / file).stat().st_size > 0, file
  return out, json.loads((out / "results.json").read_text())


def assert_ci_contains_mean(mean, low, high):
  assert np.isfinite(mean) and low <= mean <= high, (mean, low, high)


def final_evals(run_dir):
  rows = [r for r in csv.DictReader((run_dir / "metrics.csv").open()) if r["eval_return"]]
  return np.array([float(rows[-1][f"eval_return_seed{i}"]) for i in range(2)])


def test_locomotion(tmp_path):
  out, res = study("locomotion", tmp_path, ("locomotion.md", "locomotion.png", "fig5_3.png"))
  table = (out / "locomotion.md").read_text()
  # the scale's own settings: no override named (the seeds column's count once overwrote --seeds' value)
  assert "Not the scale's own settings" not in table
  assert set(res["runs"]) == {"legged6/mlp", "legged6/recgcn"}
  for key, r in res["runs"].items():
    returns = np.array(r["returns"], float)
    assert returns.shape == (2, 2) and np.isfinite(returns).all()  # 2 evaluations x 2 seeds
    assert r["final_mean"] == pytest.approx(returns[-1].mean())
    assert_ci_contains_mean(r["final_mean"], r["final_low"], r["final_high"])
    env, policy = key.split("/")
    assert f"| fig5_3 | {env} | {policy} | 2 | {r['final_mean']:.3g} [" in table
    assert 1 <= r["final_length"] <= 20  # small scale: 20-step episodes
    assert r["above_healthy"] == pytest.approx(r["final_mean"] - r["final_length"])  # healthy_reward 1
    assert "name: " + policy in (out / "runs" / f"{env}-{policy}" / "config.yaml").read_text()  # renderable
  verdicts = {c["experiment"]: c["verdict"] for c in res["claims"]}
  assert set(verdicts) == {"fig5_1", "fig5_3", "fig5_4", "fig5_5", "fig5_6"}
  assert verdicts["fig5_1"] == "experiment not run"
  assert verdicts["fig5_3"] == claim_verdict(np.array(res["runs"]["legged6/mlp"]["returns"])[-1],
                                             np.array(res["runs"]["legged6/recgcn"]["returns"])[-1])


def test_decline_verdict():
  steps = np.array([100, 200, 300])
  rising = np.array([[1.0, 2.0, 3.0, 4.0], [4.0, 5.0, 6.0, 7.0], [7.0, 8.0, 9.0, 10.0]])  # evaluations x seeds
  assert decline_verdict(steps, rising) == (False, "its last evaluation is its best, 8")
  falling = np.array([[1.0, 2.0, 3.0, 4.0], [9.0, 10.0, 11.0, 12.0], [4.0, 5.0, 6.5, 7.0]])  # each seed -4.5..-5
  fell, seen = decline_verdict(steps, falling)
  assert fell and seen.startswith("10 at 200 env steps, 6 at the last evaluation; change per seed -5 [")
  # the mean falls, but one seed rises: the interval of the change per seed takes in 0
  mixed = np.array([[1.0, 2.0, 3.0, 4.0], [9.0, 10.0, 11.0, 12.0], [2.0, 3.0, 4.0, 30.0]])
  fell, seen = decline_verdict(steps, mixed)
  assert fell is False and seen.startswith("a fall within the seeds' spread: 10 at 200 env steps")
  # a seed NaN at the last evaluation is left out of the means and of the change
  falling[-1, 0] = np.nan
  assert decline_verdict(steps, falling)[0]
  assert decline_verdict(steps[:1], rising[:1])[0] is None
  assert decline_verdict(steps, np.full((3, 2), np.nan))[0] is None
  # The best of 9 earlier evaluations is picked from the data: a dip from it that an uncorrected 95%
  # interval calls a fall ([-1.98, -0.02]) is not one after correcting for the 9 candidates (flat
  # curves of 10 x 5 read as falling 11% of the time before, 2.4% after, by simulation).
  last = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
  dip = np.vstack([np.full((8, 5), -5.0), last + np.array([1.0, 2.0, 0.0, 1.5, 0.5]), last])
  assert common.mean_ci(dip[-1] - dip[-2])[2] < 0
  fell, seen = decline_verdict(np.arange(10), dip)
  assert fell is False and seen.startswith("a fall within the seeds' spread: 1 at 8 env steps")
  # Fig. 5.5's claim needs the fall: a tie at the end without it is not support
  tie = "consistent (a tie: intervals overlap, means in the other order)"
  assert with_decline(tie, "mlp", False, "its last evaluation is its best, 8") == (
    f"not supported: mlp does not decline (its last evaluation is its best, 8); final returns: {tie}")
  assert with_decline("holds", "mlp", True, "10 at 200 env steps") == "holds; mlp declines: 10 at 200 env steps"
  assert with_decline("holds", "mlp", None, "fewer than 2").startswith("untested: mlp has fewer than 2")


def test_claim_verdict():
  a, b = np.array([10.0, 11.0, 12.0]), np.array([1.0, 2.0, 3.0])
  assert claim_verdict(a, b) == "holds"
  assert claim_verdict(b, a) == "does not hold (the reverse is significant)"
  wide = np.array([0.0, 6.0, 12.0])  # mean 6, interval wider than the gap to b's mean 2
  assert claim_verdict(wide, b) == "not significant (intervals overlap)"
  assert claim_verdict(b, wide) == "not supported (means in the other order; intervals overlap)"
  # "winner >= loser": a tie either way is consistent with it; only the significant reverse refutes it
  assert claim_verdict(a, b, at_least=True) == "holds"
  assert claim_verdict(wide, b, at_least=True) == "consistent (a tie: intervals overlap, means in the claimed order)"
  assert claim_verdict(b, wide, at_least=True) == "consistent (a tie: intervals overlap, means in the other order)"
  assert claim_verdict(b, a, at_least=True) == "does not hold (the reverse is significant)"
  assert claim_verdict(np.array([np.nan, np.nan]), b) == "no finite returns"
  # one non-finite seed is left out, as in the table's mean and interval (it once made the verdict
  # "no finite returns" beside a finite mean)
  assert claim_verdict(np.array([10.0, np.nan, 11.0, 12.0]), b) == "holds"
  # One finite seed has no interval: nothing was tested (it once read "intervals overlap")
  assert claim_verdict(np.array([2000.0]), np.array([100.0])).startswith("untested (fewer than 2 finite seeds")
  assert claim_verdict(np.array([2000.0, np.nan]), b) == (
    "untested (fewer than 2 finite seeds, no interval; means in the claimed order)")
  assert claim_verdict(np.array([100.0]), np.array([2000.0]), at_least=True).endswith("means in the other order)")


def test_transfer(tmp_path):
  out, res = study("transfer", tmp_path, ("transfer.md", "transfer.png", "curves.png"))
  (t,) = res["transfers"]
  assert (t["policy"], t["source"], t["target"]) == ("gcn", "legged6", "legged10")
  zero, scratch = np.array(t["zero_shot"]), np.array(t["scratch"])
  assert zero.shape == scratch.shape == (2,) and np.isfinite(zero).all()
  # The from-scratch column is the target run's own final evaluation, seed by seed.
  np.testing.assert_allclose(scratch, final_evals(out / "runs" / "legged10-gcn"), rtol=1e-6)
  np.testing.assert_allclose(t["source_return"], final_evals(out / "runs" / "legged6-gcn"), rtol=1e-6)
  for key in ("zero_shot_ci", "scratch_ci", "source_ci"):
    assert_ci_contains_mean(*t[key])
  assert t["ratio"] == pytest.approx(zero.mean() / scratch.mean())
  lengths = np.array(t["zero_shot_length"])
  assert lengths.shape == (2,) and ((1 <= lengths) & (lengths <= 20)).all()  # small scale: 20-step episodes
  rows = [r for r in csv.DictReader((out / "runs" / "legged10-gcn" / "metrics.csv").open()) if r["eval_length"]]
  assert t["scratch_length"] == pytest.approx(float(rows[-1]["eval_length"]))
  assert t["above_healthy"]["zero_shot"] == pytest.approx(zero.mean() - t["healthy_reward"] * lengths.mean())
  assert t["above_healthy"]["scratch"] == pytest.approx(scratch.mean() - t["healthy_reward"] * t["scratch_length"])
  assert "| gcn | legged6 | legged10 | " in (out / "transfer.md").read_text()


def test_consensus(tmp_path):
  out, res = study("consensus", tmp_path,
                   ("consensus.md", "consensus_curves.png", "generalization.png", "imitation_loss.png"))
  table = (out / "consensus.md").read_text()
  cells = {(c["topology"], c["N"]): c for c in res["cells"]}
  assert set(cells) == {("complete", 6), ("cycle", 6), ("line", 6), ("weak", 6), ("complete", 20), ("random", 20),
                        ("disk", 20)}
  for (topology, n), c in cells.items():
    assert f"| {topology} | {n} | " in table
    for m in ("dagger", "bc", "ppo"):
      assert len(c[m]["ratio_per_seed"]) == 2 and 0 <= c[m]["reached"] <= 1
      if c[m]["ratio"] is not None and c[m]["ratio_low"] is not None:
        assert_ci_contains_mean(c[m]["ratio"], c[m]["ratio_low"], c[m]["ratio_high"])
  # Imitation learns the expert: consensus on complete graphs, at the training size and beyond, about as fast.
  for n in (6, 20):
    assert cells[("complete", n)]["expert_reached"] == 1.0
    for m in ("dagger", "bc"):
      assert cells[("complete", n)][m]["reached"] == 1.0, (n, m)
      assert 0.5 < cells[("complete", n)][m]["ratio"] < 1.5, (n, m)
  assert res["target_verdict"].startswith("not evaluated")
  assert (out / "runs" / "consensus-consensus" / "checkpoints").is_dir()


def test_bad_names_exit_2():
  env = {**os.environ, "PYTHONPATH": str(ROOT)}
  for args, message in ((["swim"], "error: unknown study 'swim'; valid choices: locomotion, transfer, consensus"),
                        (["consensus", "--scale", "huge"], "error: unknown scale 'huge'; valid choices: small, full"),
                        (["locomotion", "--experiments", "fig5_1,fig9"], "error: unknown locomotion experiment "
                         "'fig9'; valid choices: fig5_1, fig5_3, fig5_4, fig5_5, fig5_6"),
                        (["consensus", "--experiments", "fig5_1"],
                         "error: --experiments applies to the locomotion study only, not 'consensus'"),
                        (["transfer", "--ppo-set", "num_envs"], "error: --ppo-set expects KEY=VALUE, got 'num_envs'"),
                        (["transfer", "--ppo-set", "num_env=8"],
                         "error: unknown ppo option(s) num_env; valid options: "),
                        (["transfer", "--policies", "gcn,mlp"], "error: transfer: unknown or untransferable policy "
                         "'mlp'; valid choices: gcn, recgcn (mlp is tied to one creature's size)"),
                        (["transfer", "--transfers", "legged6:legged18,legged18"], "error: transfer: 'legged18' is "
                         "not SOURCE:TARGET of two different creatures of legged6, legged10, legged18"),
                        (["transfer", "--transfers", "legged6:legged6"], "error: transfer: 'legged6:legged6' is not"),
                        (["locomotion", "--policies", "gcn"],
                         "error: --policies applies to the transfer study only, not 'locomotion'"),
                        (["consensus", "--ppo-set", "distribution=tanh_normal"],
                         "error: consensus study: PPO's distribution must stay 'normal'"),
                        (["locomotion", "--scale", "full", "--ppo-set", "num_envs=3"],
                         "error: ppo: num_envs * num_unrolls = 48 sequences do not split into num_minibatches = 32")):
    result = subprocess.run([sys.executable, "-m", "mjx_graphrl.studies", *args], capture_output=True, text=True,
                            timeout=120, cwd=ROOT, env=env, check=False)
    assert result.returncode == 2 and result.stderr.strip().startswith(message), result.stderr
    assert "\n" not in result.stderr.strip()  # one line, no traceback


def test_transfer_policies_and_pairs_reach_the_study(monkeypatch, tmp_path):
  """--policies / --transfers replace the scale's own and are passed on to the study's run."""
  from mjx_graphrl.studies import __main__ as cli
  from mjx_graphrl.studies import transfer
  seen = {}
  monkeypatch.setattr(transfer, "run", lambda out, scale, **kw: seen.update(kw))
  assert cli.main(["transfer", "--out", str(tmp_path), "--policies", "recgcn", "--transfers",
                   "legged10:legged18, legged6:legged10,legged10:legged18"]) == 0
  assert seen["policies"] == ("recgcn",)
  assert seen["transfers"] == (("legged10", "legged18"), ("legged6", "legged10"), ("legged10", "legged18"))
  s = transfer.settings("small", policies=seen["policies"], transfers=seen["transfers"])
  assert s.policies == ("recgcn",) and s.transfers == (("legged10", "legged18"), ("legged6", "legged10"))
  assert transfer.settings("full").policies == ("gcn", "recgcn")  # untouched without them


def test_a_report_names_the_flags_that_changed_its_scale():
  from mjx_graphrl.studies.common import overrides_note
  assert overrides_note() == [] and overrides_note(policies=None, ppo_set={}) == []
  (line, _) = overrides_note(3, 500000, {"num_envs": 128, "num_unrolls": 4}, policies=("gcn",),
                             transfers=(("legged6", "legged18"), ("legged6", "legged10")))
  assert line == ("Not the scale's own settings: run with `--seeds 3 --timesteps 500000 --ppo-set num_envs=128 "
                  "num_unrolls=4 --policies gcn --transfers legged6:legged18,legged6:legged10`.")
  assert overrides_note(seed=0) == [] and overrides_note(seed=5)[0] == (  # --seed once went unsaid
    "Not the scale's own settings: run with `--seed 5`.")


def test_ctrl_c_gives_one_line_and_exit_130(tmp_path):
  """SIGINT while the imitation's jitted calls run: one line and exit 130, no traceback and no crash
  (exiting with a call in flight once ended in SIGSEGV)."""
  env = cpu_subprocess_env()
  proc = subprocess.Popen([sys.executable, "-m", "mjx_graphrl.studies", "consensus", "--out", str(tmp_path)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
  deadline = time.monotonic() + 120
  while not (tmp_path / "consensus").is_dir() and proc.poll() is None and time.monotonic() < deadline:
    time.sleep(0.2)  # the study makes its folder, then compiles and runs the imitation
  time.sleep(4)
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=120)
  assert proc.returncode == 130, err[-2000:]
  assert "Traceback" not in err
  assert err.strip().splitlines()[-1].startswith(
    f"interrupted: the PPO runs are kept under {tmp_path}/consensus/runs/"), err[-2000:]


GC_CTRL_C = """
import gc, sys, time
if sys.argv[1] == "redeliver":
  from mjx_graphrl.interrupt import redeliver_swallowed_ctrl_c
  redeliver_swallowed_ctrl_c()
fired = []
def callback(phase, info):  # Ctrl-C landing in a garbage-collector callback, as jax's _xla_gc_callback
  if not fired:
    fired.append(1)
    raise KeyboardInterrupt
gc.callbacks.append(callback)
try:
  gc.collect()
  for _ in range(200):
    time.sleep(0.01)
  print("lost")
except KeyboardInterrupt:
  print("stopped")
"""


@pytest.mark.parametrize("mode,expected", [("redeliver", "stopped"), ("plain", "lost")])
def test_a_ctrl_c_swallowed_by_a_gc_callback_is_delivered_again(mode, expected):
  """CI once saw the study's Ctrl-C land in jax's gc callback, where Python drops exceptions: the
  study ran on. The CLIs install redeliver_swallowed_ctrl_c; without it the Ctrl-C is lost."""
  result = subprocess.run([sys.executable, "-c", GC_CTRL_C, mode], capture_output=True, text=True, timeout=60,
                          cwd=ROOT, env=cpu_subprocess_env(), check=False)
  assert result.stdout.strip() == expected, result.stderr[-2000:]


def test_locomotion_runs_the_chosen_experiments_in_order():
  from mjx_graphrl.errors import ConfigError
  from mjx_graphrl.studies.locomotion import EXPERIMENTS, settings

  assert settings("full").experiments == tuple(EXPERIMENTS)
  picked = settings("full", seeds=3, experiments=("fig5_5", "fig5_1", "fig5_5"))
  assert picked.experiments == ("fig5_5", "fig5_1") and picked.algo.num_seeds == 3
  assert picked.algo.total_timesteps == settings("full").algo.total_timesteps
  with pytest.raises(ConfigError, match="no locomotion experiment named; valid choices: fig5_1, "):
    settings("full", experiments=())


def test_ppo_set_overrides_the_scale_but_not_the_seeds_or_steps():
  from mjx_graphrl.errors import ConfigError
  from mjx_graphrl.studies import consensus, locomotion, transfer

  for module in (locomotion, transfer, consensus):
    full = module.settings("full")
    algo = full.algo if hasattr(full, "algo") else full.ppo
    s = module.settings("full", seeds=3, ppo_set={"num_envs": 128, "eval_envs": 16})
    got = s.algo if hasattr(s, "algo") else s.ppo
    assert (got.num_envs, got.eval_envs, got.num_seeds) == (128, 16, 3), module.__name__
    assert got.num_unrolls == algo.num_unrolls and got.total_timesteps == algo.total_timesteps
    # The two settings with flags of their own go there only (a flag given too used to win silently).
    with pytest.raises(ConfigError, match="--ppo-set: set num_seeds with --seeds"):
      module.settings("full", ppo_set={"num_seeds": 5})
    with pytest.raises(ConfigError, match="--ppo-set: set total_timesteps with --timesteps"):
      module.settings("full", ppo_set={"total_timesteps": 800})


def test_an_out_that_is_a_file_is_refused_before_training(tmp_path, capsys):
  from mjx_graphrl.studies.__main__ import main

  a_file = tmp_path / "a_file"
  a_file.write_text("")
  assert main(["consensus", "--out", str(a_file)]) == 2
  assert capsys.readouterr().err.strip() == f"error: --out: {a_file} is a file, not a directory"


def test_consensus_target_is_judged_where_the_expert_reaches_consensus():
  from mjx_graphrl.studies.consensus import target_verdict

  def cell(topology, expert_reached, ratio, reached):
    return {"topology": topology, "N": 100, "expert_reached": expert_reached,
            **{m: {"ratio": ratio, "reached": reached} for m in ("dagger", "bc", "ppo")}}

  # A line the expert never brings to consensus has no time to compare: it is left out, and said so.
  cells = [cell("complete", 1.0, 1.1, 1.0), cell("line", 0.0, float("nan"), 0.0)]
  verdict = target_verdict(cells)
  assert verdict.startswith("dagger: met, bc: met, ppo: met (judged on complete;")
  assert "never reaches consensus on line" in verdict
  # Too slow, or fast only on the few episodes it solves: not met.
  assert target_verdict([cell("disk", 1.0, 1.6, 1.0)]).startswith("dagger: not met")
  assert target_verdict([cell("disk", 1.0, 1.0, 0.5)]).startswith("dagger: not met")
  assert target_verdict([cell("line", 0.0, float("nan"), 0.0)]).startswith("not evaluated")


def test_mean_ci_is_the_student_t_interval_of_the_mean_over_seeds():
  from mjx_graphrl.studies.common import mean_ci

  # seeds 1, 2, 3 (and a NaN seed left out): mean 2, sd 1, t_{0.975, 2} = 4.302653 (tables)
  mean, low, high = mean_ci(np.array([[1.0, 2.0, 3.0, np.nan], [5.0, np.nan, np.nan, np.nan]]))
  half = 4.302653 / np.sqrt(3)
  np.testing.assert_allclose([mean[0], low[0], high[0]], [2.0, 2.0 - half, 2.0 + half], rtol=1e-6)
  assert mean[1] == 5.0 and np.isnan(low[1]) and np.isnan(high[1])  # one seed: no interval
  mean, low, high = mean_ci(np.array([0.0, 4.0]), level=0.9)  # sd 2.828, t_{0.95, 1} = 6.313752
  np.testing.assert_allclose([low, high], [2.0 - 6.313752 * 2.0, 2.0 + 6.313752 * 2.0], rtol=1e-6)


def test_format_ci_writes_returns_in_whole_units_and_small_values_to_three_figures():
  # session 41's legged6 recgcn at 10M steps: 3 significant figures gave '1e+03 [879, 1.12e+03]'
  assert common.format_ci(1000.45, 879.32, 1121.58) == "1,000 [879, 1,122]"
  assert common.format_ci(-1532.6, -1800.2, 99.96) == "-1,533 [-1,800, 100]"
  assert common.format_ci(0.0521, 0.04, 1.234) == "0.0521 [0.04, 1.23]"
  assert common.format_ci(1234.0, np.nan, np.nan) == "1,234"  # one seed: no interval
  assert common.format_ci(np.nan, 1.0, 2.0) == "-"
  assert common.format_number(45.94) == "45.9" and common.format_number(932.4) == "932"


def test_ratio_ci_is_fiellers_and_covers_its_level_at_a_few_seeds():
  from scipy import stats

  from mjx_graphrl.studies.common import ratio_ci

  zero, scratch = np.array([90.0, 100.0, 110.0]), np.array([190.0, 200.0, 210.0])
  low, high = ratio_ci(zero, scratch)
  assert low < 0.5 < high  # the ratio of means
  # Fieller's bounds: the r where mean(zero) - r mean(scratch) is exactly t standard errors from 0
  va, vb = zero.var(ddof=1) / 3, scratch.var(ddof=1) / 3
  df = (va + 0.25 * vb) ** 2 / (va ** 2 / 2 + (0.25 * vb) ** 2 / 2)  # Welch's, at r = 0.5
  t = stats.t.ppf(0.975, df)
  for r in (low, high):
    assert abs(100.0 - r * 200.0) == pytest.approx(t * np.sqrt(va + r * r * vb))
  assert np.isnan(ratio_ci(zero, -scratch)).all()  # no positive denominator
  assert np.isnan(ratio_ci(zero[:1], scratch)).all()  # one seed: no interval
  # transfer's gcn legged6 -> legged10 at CPU size: a from-scratch seed of -46 leaves the denominator
  # not significantly above 0, so the ratio is unbounded (a bootstrap once read [82%, 305%])
  assert np.isnan(ratio_ci([1101.0, 1206.0, 964.0], [1211.9, -46.3, 1251.7])).all()
  assert ratio_ci([2.0, 2.0], [4.0, 4.0]) == (0.5, 0.5)  # no spread: the point
  # Coverage of the true ratio 0.9 at 5 seeds (zero-shot ~ N(900, 150), scratch ~ N(1000, 150)): the
  # percentile bootstrap used before covered 88% of 1,000 such draws at "95%"
  rng = np.random.default_rng(0)
  hits = [lo <= 0.9 <= hi for lo, hi in (ratio_ci(rng.normal(900, 150, 5), rng.normal(1000, 150, 5))
                                         for _ in range(500))]
  assert 0.93 <= np.mean(hits) <= 0.99, np.mean(hits)


def test_consensus_ratio_is_a_mean_of_per_episode_ratios_where_both_reached():
  from mjx_graphrl.algos.evaluate import paired_time_ratio

  expert = np.array([1.0, 2.0, 4.0, -1.0])  # episode 3: the expert never reached consensus
  policy = np.array([[2.0, 2.0, -1.0, 3.0],   # seed 0: ratios 2, 1 (episode 2 unreached, 3 unjudged)
                     [-1.0, -1.0, -1.0, 1.0]])  # seed 1: no episode both reached
  r = paired_time_ratio(expert, policy)
  assert r[0] == pytest.approx(1.5) and np.isnan(r[1])  # a mean of ratios (a ratio of means: 4/3)
  assert paired_time_ratio(expert, policy[0]) == pytest.approx(1.5)  # one policy: [B] -> scalar


def test_generalization_bars_leave_out_cells_where_nothing_was_timed(tmp_path, monkeypatch):
  """A NaN ratio (no episode reached) used to be drawn as a zero-height bar, the best-looking ratio."""
  from mjx_graphrl.studies import consensus as study

  figs = []
  monkeypatch.setattr(common, "save", lambda fig, path: figs.append(fig))
  timed = {"ratio": 1.2, "ratio_low": 1.0, "ratio_high": 1.4, "reached": 1.0}
  untimed = {"ratio": None, "ratio_low": None, "ratio_high": None, "reached": 0.0}  # as results.json stores NaN
  cells = [{"topology": "complete", "N": 6, "expert_reached": 1.0, **{m: timed for m in study.METHODS}},
           {"topology": "line", "N": 100, "expert_reached": 1.0,
            **{m: (untimed if m == "ppo" else timed) for m in study.METHODS}},
           # where the expert never reached consensus, a method that did once read "none reached" too
           {"topology": "cycle", "N": 20, "expert_reached": 0.0,
            **{m: ({**untimed, "reached": 1.0} if m == "ppo" else untimed) for m in study.METHODS}}]
  study.plot_generalization({"cells": cells}, tmp_path / "g.png")
  ax = figs[0].axes[0]
  heights = sorted(round(c.get_height(), 6) for bars in ax.containers if hasattr(bars, "patches")
                   for c in bars.patches)
  assert heights == [1.2] * (2 * len(study.METHODS) - 1)
  assert ax.get_yscale() == "log" and ax.get_ylim()[0] == pytest.approx(0.01)  # ratios far apart stay readable
  assert [t.get_text() for t in ax.texts] == ["neither reached", "neither reached",  # dagger's, bc's
                                              "none reached", "expert never reached"]  # ppo's


def test_the_imitation_loss_band_stays_above_the_lowest_seed(tmp_path, monkeypatch):
  """A t-interval below 0 was drawn down to 1e-12 on the log axis, reading as a vanished loss."""
  from mjx_graphrl.studies import consensus as study

  figs = []
  monkeypatch.setattr(common, "save", lambda fig, path: figs.append(fig))
  loss = np.array([[1e-2, 2e-3, 5e-2], [1e-3, 1e-4, 4e-3]])  # [iterations, seeds]: wide, low < 0 at both
  assert (common.mean_ci(loss, axis=1)[1] < 0).all()
  study.plot_imitation_loss({"dagger": loss}, tmp_path / "l.png")
  band = figs[0].axes[0].collections[0].get_paths()[0].vertices  # (iteration, loss) around the band
  lowest = {i + 1: loss[i].min() for i in range(len(loss))}  # each iteration's lowest seed
  assert all(y >= lowest[round(x)] * (1 - 1e-9) for x, y in band), band


SWARM = {"num_robots": 4, "topology": "complete", "episode_length": 20, "dt": 0.05}


def test_a_study_run_that_stopped_part_way_is_resumed_and_a_finished_one_reused(tmp_path, capsys):
  import shutil

  from mjx_graphrl.algos.ppo import PPOConfig
  from mjx_graphrl.studies.common import train_ppo

  algo = PPOConfig(num_envs=8, unroll_length=5, num_unrolls=2, num_minibatches=4, update_epochs=2, eval_envs=4,
                   total_timesteps=4 * 80, num_evals=2, num_seeds=2)

  def train(runs_dir, **kw):
    return train_ppo(runs_dir, "consensus", SWARM, "gcn", {"hidden_size": 8}, algo, 0, **kw)

  full = train(tmp_path / "full").run_dir
  rows = list(csv.DictReader((full / "metrics.csv").open()))
  assert [int(r["update"]) for r in rows] == [1, 2, 3, 4]

  # Stopped after its first chunk (checkpoint 2): resumed, and it ends as the uninterrupted run did.
  shutil.copytree(tmp_path / "full", tmp_path / "part")
  part = tmp_path / "part" / full.name
  shutil.rmtree(part / "checkpoints" / "4")
  (part / "metrics.csv").write_text("".join((full / "metrics.csv").read_text().splitlines(keepends=True)[:3]))
  capsys.readouterr()
  train(tmp_path / "part")
  assert f"resuming {part} from update 2 of 4" in capsys.readouterr().out
  resumed = list(csv.DictReader((part / "metrics.csv").open()))
  assert [r["eval_return_seed1"] for r in resumed] == [r["eval_return_seed1"] for r in rows]
  assert (part / "checkpoints" / "4").is_dir()

  # Finished but copied without checkpoints: reused with its final policy/ (all transfer reads);
  # without that too, reused where only metrics are read, else trained again.
  shutil.rmtree(full / "checkpoints")
  assert [p.name for p in (full / "policy").iterdir()] == ["4"]
  train(tmp_path / "full")
  assert f"reusing {full} (complete)" in capsys.readouterr().out and not (full / "checkpoints").exists()
  shutil.rmtree(full / "policy")
  train(tmp_path / "full", need_policy=False)
  assert f"reusing {full} (complete)" in capsys.readouterr().out and not (full / "checkpoints").exists()
  before = (full / "metrics.csv").read_text()
  train(tmp_path / "full")  # trained again, and the old run kept aside (it was deleted without a word)
  aside = full.with_name(f"{full.name}.replaced-1")
  out = capsys.readouterr().out
  assert "reusing" not in out and (full / "checkpoints" / "4").is_dir()
  assert f"training {full} from scratch: it held a run with no saved policy, which this study reads, now kept " \
         f"as {aside}" in out
  assert (aside / "metrics.csv").read_text() == before

  # A config.yaml from before a PPOConfig field was added (here: without target_kl, at its default) is the
  # same config still: reused, not retrained (each new field once retrained every study's runs).
  import yaml
  saved = yaml.safe_load((full / "config.yaml").read_text())
  assert saved["algo"].pop("target_kl") == PPOConfig.target_kl
  (full / "config.yaml").write_text(yaml.safe_dump(saved, sort_keys=False))
  train(tmp_path / "full")
  assert f"reusing {full} (complete)" in capsys.readouterr().out
  saved["algo"]["unroll_bptt"] = not algo.unroll_bptt  # a replay switch changes how, not what: reused
  (full / "config.yaml").write_text(yaml.safe_dump(saved, sort_keys=False))
  train(tmp_path / "full")
  assert f"reusing {full} (complete)" in capsys.readouterr().out
  saved["algo"]["num_minibatches"] = 2  # another value of a field the run has: other settings
  (full / "config.yaml").write_text(yaml.safe_dump(saved, sort_keys=False))
  train(tmp_path / "full")
  assert "it held a run with other settings, now kept as" in capsys.readouterr().out
  (full / "config.yaml").write_text("")  # cut short by a kill: no config (it once raised AttributeError)
  train(tmp_path / "full")
  assert "it held a run with other settings, now kept as" in capsys.readouterr().out


@pytest.mark.parametrize("stop_requested", [True, False])
def test_a_ctrl_c_that_let_its_run_finish_still_stops_the_study(tmp_path, monkeypatch, stop_requested):
  """run_ppo reports a Ctrl-C that came during a run's last chunk as stop_requested, not interrupted
  (the run is whole, and reused next time): the study stops all the same, and goes on without one."""
  from mjx_graphrl.algos import ppo_run
  from mjx_graphrl.algos.ppo import PPOConfig
  from mjx_graphrl.studies.common import train_ppo

  algo = PPOConfig(num_envs=8, unroll_length=5, num_unrolls=2, num_minibatches=4, total_timesteps=80)
  monkeypatch.setattr(ppo_run, "run_ppo", lambda *a, **k: {"interrupted": False, "stop_requested": stop_requested})
  if stop_requested:
    with pytest.raises(KeyboardInterrupt):
      train_ppo(tmp_path, "consensus", SWARM, "gcn", {}, algo, 0)
  else:
    assert train_ppo(tmp_path, "consensus", SWARM, "gcn", {}, algo, 0).policy == "gcn"


def test_eval_curve_keeps_an_evaluation_where_one_seed_is_not_finite(tmp_path):
  """The mean over seeds is NaN there; the evaluation used to be dropped for every seed."""
  from mjx_graphrl.studies.common import eval_curve, mean_ci

  (tmp_path / "metrics.csv").write_text(
    "update,env_steps,loss,eval_return,eval_length,eval_return_seed0,eval_return_seed1\n"
    "1,100,0.5,,,,\n"  # a training row without an evaluation
    "2,200,0.4,3.0,10.0,2.0,4.0\n"
    "3,300,0.3,nan,12.0,nan,6.0\n")
  steps, returns = eval_curve(tmp_path)
  np.testing.assert_array_equal(steps, [200, 300])
  np.testing.assert_array_equal(returns[0], [2.0, 4.0])
  assert np.isnan(returns[1, 0]) and returns[1, 1] == 6.0
  assert mean_ci(returns, axis=1)[0][1] == 6.0


def test_step_and_seed_counts_are_read_as_train_py_reads_them(capsys):
  """--timesteps 1e7 is what `algo.total_timesteps=1e7` is to train.py (it was refused); a count that
  is not whole, or < 1, is a one-line error (exit 2) before anything is built."""
  import argparse

  from mjx_graphrl.errors import positive_int
  from mjx_graphrl.studies.__main__ import main

  assert positive_int("1e7") == positive_int("10_000_000") == positive_int("10000000") == 10_000_000
  for bad in ("1.5", "2.5e0", "nan", "inf", "ten", "0", "-3", "0e5"):
    with pytest.raises(argparse.ArgumentTypeError, match="expected a whole number >= 1"):
      positive_int(bad)
  for flag, value in (("--timesteps", "12.5"), ("--seeds", "0")):
    with pytest.raises(SystemExit) as e:
      main(["consensus", flag, value])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.startswith(f"error: argument {flag}: expected a whole number >= 1")
