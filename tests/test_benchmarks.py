"""The benchmarks' own bookkeeping (their timings are not tests: see docs/benchmarks.md)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import pytest
from conftest import ROOT, cpu_subprocess_env, dot_precisions

from mjx_graphrl.benchmarks.ppo import brax_steady_sps


def test_brax_steady_rate_leaves_out_its_warm_up_epochs_not_its_first_evaluation():
  # What Brax's PPO passes to progress_fn: the evaluation before training (no training/sps), then one
  # dict per epoch; the first epoch's rate includes Brax's compile.
  progress = [{"eval/episode_reward": 0.0}, {"training/sps": 10.0}, {"training/sps": 50.0},
              {"training/sps": 100.0}, {"training/sps": 200.0}]
  assert brax_steady_sps(progress, 0) == 90.0
  assert brax_steady_sps(progress, 1) == 350.0 / 3
  assert brax_steady_sps(progress, 2) == 150.0
  assert math.isnan(brax_steady_sps(progress, 4))


def test_time_steady_says_whether_its_warm_up_converged(capsys):
  """A rate taken when max_warmup_calls ran out, before two windows agreed, once looked like any other."""
  import time

  from mjx_graphrl.benchmarks.common import time_steady

  steady = time_steady(lambda c: (time.sleep(5e-3), c + 1)[1], 0, window=2, min_warmup_calls=2, max_warmup_calls=80,
                       timed_calls=2)  # 5 ms calls: two windows agree within 5% long before the 40th
  assert steady["warmup_converged"] and "warning" not in capsys.readouterr().err

  def slower_each_call(c):  # never steady: each call sleeps twice as long as the one before
    # from 5 ms, not 0.1 ms: on a loaded CI runner a sleep's overshoot once made 0.1 and 0.2 ms agree
    time.sleep(5e-3 * 2 ** c)
    return c + 1

  t = time_steady(slower_each_call, 0, window=1, min_warmup_calls=1, max_warmup_calls=6, timed_calls=1)
  assert not t["warmup_converged"] and t["warmup_calls"] == 6
  assert "warning: no two windows of 1 calls agreed within 5% in 6 warm-up calls" in capsys.readouterr().err


def test_train_timed_counts_every_step_and_orders_its_walls():
  from probe_envs import CueProbe

  from mjx_graphrl.algos.ppo import PPOConfig
  from mjx_graphrl.benchmarks.ppo import train_timed
  from mjx_graphrl.policies import make_policy

  env = CueProbe()
  cfg = PPOConfig(num_envs=16, unroll_length=4, num_unrolls=1, num_minibatches=2, update_epochs=1,
                  total_timesteps=6 * 16 * 4, eval_envs=8)
  r = train_timed(cfg, env, make_policy("mlp", env), chunks=3, warmup_chunks=1)
  assert r["env_steps"] == 6 * cfg.steps_per_update  # 3 chunks of 2 updates, none dropped
  assert 0 < r["compile_and_first_chunk_s"] <= r["train_wall_s"] <= r["wall_s"]
  assert r["steady_steps_per_s"] > 0 and math.isfinite(r["reward"])
  # The steady rate counts every seed's steps, over the chunks after the warm-up one.
  two = train_timed(dataclasses.replace(cfg, num_seeds=2), env, make_policy("mlp", env), chunks=3, warmup_chunks=1)
  assert len(two["chunk_s"]) == 3
  expected = 2 * 2 * cfg.steps_per_update * 2 / sum(two["chunk_s"][1:])  # 2 chunks x 2 updates x 2 seeds
  assert two["steady_steps_per_s"] == pytest.approx(expected, rel=1e-12)


def test_update_breakdown_splits_an_update_into_rollout_and_epochs():
  from probe_envs import CueProbe

  from mjx_graphrl.algos.ppo import PPOConfig
  from mjx_graphrl.benchmarks.ppo import update_breakdown
  from mjx_graphrl.policies import make_policy

  env = CueProbe()
  # A wide MLP and 8 minibatches per epoch: the learner dominates, so 4 epochs must take longer than 1.
  cfg = PPOConfig(num_envs=64, unroll_length=4, num_unrolls=2, num_minibatches=8, update_epochs=4,
                  total_timesteps=64 * 8)
  r = update_breakdown(cfg, env, make_policy("mlp", env, hidden_sizes=(512, 512)), timed_calls=2)
  assert r["epochs"] == 4 and r["steps_per_update"] == 64 * 8
  assert r["update_s"] > r["update_one_epoch_s"] > 0 and r["epoch_s"] > 0
  assert r["rollout_s"] + 4 * r["epoch_s"] == pytest.approx(r["update_s"])
  assert r["sgd_step_ms"] == pytest.approx(1e3 * r["epoch_s"] / 8)
  with pytest.raises(ValueError, match="update_epochs >= 2"):
    update_breakdown(dataclasses.replace(cfg, update_epochs=1), env, make_policy("mlp", env))


def test_ppo_benchmark_rejects_a_bad_policy_setting_before_anything_compiles(capsys):
  from mjx_graphrl.benchmarks.ppo import main

  with pytest.raises(SystemExit) as e:
    main(["--parts", "breakdown", "--policies", "recgcn", "--policy-set", "k=0"])
  assert e.value.code == 2 and "recgcn policy: k (the Chebyshev filter size K) must be an integer >= 1" in (
    capsys.readouterr().err)
  with pytest.raises(SystemExit) as e:  # precision is the runs' own (it was make_policy's TypeError)
    main(["--parts", "policies", "--policies", "recgcn", "--policy-set", "precision=tf32"])
  assert e.value.code == 2 and "precision is set by --recgcn-precisions" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:  # a budget below one update, too
    main(["--parts", "policies", "--policies", "mlp", "--legged-steps", "100"])
  assert e.value.code == 2 and "is less than one update" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:  # and PPO settings: an unknown name, or minibatches that do not divide
    main(["--parts", "breakdown", "--policies", "mlp", "--ppo-set", "minibatches=8"])
  assert e.value.code == 2 and "unknown --ppo-set ppo option(s) minibatches" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:
    main(["--parts", "breakdown", "--policies", "mlp", "--ppo-set", "num_minibatches=3"])
  assert e.value.code == 2 and "do not split into num_minibatches = 3" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:  # the benchmark's own flags set these
    main(["--parts", "breakdown", "--policies", "mlp", "--ppo-set", "num_envs=8"])
  assert e.value.code == 2 and "--ppo-set: set num_envs with --num-envs" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:  # the seeds part's runs are checked up front too (it runs last)
    main(["--parts", "policies", "seeds", "--policies", "mlp", "--seed-counts", "1", "0"])
  assert e.value.code == 2 and "argument --seed-counts: expected a whole number >= 1, got 0" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:
    main(["--parts", "seeds", "--seed-updates", "0"])
  assert e.value.code == 2 and "argument --seed-updates: expected a whole number >= 1, got 0" in capsys.readouterr().err


def test_table_rounds_floats_and_dashes_missing_values():
  from mjx_graphrl.benchmarks.common import format_table

  rows = [{"policy": "recgcn", "rate": 123456.0, "over_mlp": None}, {"policy": "mlp", "rate": 0.51234}]
  table = format_table(rows, [("policy", "policy"), ("rate", "steps/s"), ("over_mlp", "vs mlp")])
  assert table.splitlines()[2:] == ["| recgcn | 1.235e+05 | - |", "| mlp | 0.512 | - |"]


def test_envs_benchmark_takes_space_or_comma_separated_lists():
  from mjx_graphrl.benchmarks.envs import main, split_list

  assert split_list(["ant,legged6", "legged18", ""]) == ["ant", "legged6", "legged18"]
  with pytest.raises(SystemExit) as e:  # a bad size is argparse's usage error, before any env is built
    main(["--envs", "ant", "--batch-sizes", "4096", "lots"])
  assert e.value.code == 2


SCALING_SET = ["policy.hidden_size=8", "algo.num_unrolls=2", "algo.num_minibatches=4", "algo.update_epochs=2",
               "algo.eval_envs=4", "algo.distribution=normal", "algo.reward_scaling=1.0", "env.num_robots=4",
               "env.episode_length=20", "env.dt=0.05", "env.topology=complete"]


def test_scaling_runs_train_py_on_1_and_2_forced_devices_with_twice_the_envs(tmp_path, capsys):
  """The multi-GPU benchmark's dry run: 2 forced CPU devices stand in for 2 GPUs."""
  import json

  from mjx_graphrl.benchmarks.scaling import main, read_chunks

  out, plot = tmp_path / "scaling.jsonl", tmp_path / "curves.png"
  assert main(["--cpu", "--devices", "1", "2", "--env", "consensus", "--policy", "gcn", "--envs-per-device", "8",
               "--timesteps", "640", "--evals", "4", "--run-root", str(tmp_path), "--out", str(out),
               "--plot", str(plot), "--set", *SCALING_SET]) == 0
  one, two = (json.loads(line) for line in out.read_text().splitlines())
  assert (one["devices_seen"], two["devices_seen"]) == (1, 2)  # train.py saw the forced devices
  assert (one["num_envs"], two["num_envs"]) == (8, 16) and one["env_steps"] == two["env_steps"] == 640
  # 640 steps are 8 updates of 8 envs x 10 steps on one device, 4 updates of 16 envs on two; the
  # 2-device run evaluates half as often, so both runs' chunks hold two updates each.
  chunks = [read_chunks(tmp_path / f"devices{d}" / "metrics.csv") for d in (1, 2)]
  assert [[c["updates"] for c in run] for run in chunks] == [[2, 2, 2, 2], [2, 2]]
  printed = capsys.readouterr().out
  assert "algo.num_envs=16" in printed and "on 2 device(s)" in printed  # train.py's own lines are echoed
  assert two["speedup"] == pytest.approx(two["steady_steps_per_s"] / one["steady_steps_per_s"])
  assert two["update_time_ratio"] == pytest.approx(two["update_s"] / one["update_s"]) and two["speedup_target"] == 1.8
  assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scaling_writes_each_run_row_when_it_finishes(tmp_path, monkeypatch):
  """A 2-device run that dies (or a time limit) must not lose the finished 1-device row."""
  from mjx_graphrl.benchmarks import scaling

  def fake_run_one(devices, args, run_dir):
    if devices == 2:
      raise SystemExit("error: train.py on 2 device(s) failed")
    return {"benchmark": "scaling", "devices": 1, "num_envs": 8, "steady_steps_per_s": 100.0, "update_s": 0.5}, []

  monkeypatch.setattr(scaling, "run_one", fake_run_one)
  out = tmp_path / "scaling.jsonl"
  with pytest.raises(SystemExit, match="2 device"):
    scaling.main(["--cpu", "--devices", "1", "2", "--env", "consensus", "--evals", "4", "--run-root", str(tmp_path),
                  "--out", str(out)])
  (row,) = (json.loads(line) for line in out.read_text().splitlines())
  assert row["devices"] == 1 and row["speedup"] == 1.0 and row["device"] == "cpu"


def test_scaling_summary_leaves_out_the_first_chunk_and_warns_when_there_is_no_other(capsys):
  from mjx_graphrl.benchmarks.scaling import summarize

  chunk = lambda rate, s: {"updates": 2, "env_steps": 10, "eval_return": 1.0, "env_steps_per_s": rate, "chunk_s": s}
  two = summarize([chunk(10.0, 40.0), chunk(500.0, 1.0)])
  assert (two["steady_steps_per_s"], two["update_s"]) == (500.0, 0.5) and "warning" not in capsys.readouterr().err
  one = summarize([chunk(10.0, 40.0)])
  assert one["steady_steps_per_s"] == 10.0 and "warning: a run of one chunk" in capsys.readouterr().err


def test_scaling_rejects_bad_input_before_training(tmp_path):
  import shutil

  from mjx_graphrl.benchmarks.scaling import main

  # (--evals 2 on 2 devices: one chunk, which waits on the compile, so no steady rate.)
  for bad in (["--devices", "1", "2", "--evals", "3"], ["--devices", "0"], ["--set", "algo.num_envs=64"],
              ["--devices", "1", "2", "--evals", "2"]):
    with pytest.raises(SystemExit) as e:
      main(["--cpu", "--run-root", str(tmp_path / "r"), *bad])
    assert e.value.code == 2
  if not shutil.which("nvidia-smi"):  # without --cpu, GPUs are needed: none here
    with pytest.raises(SystemExit) as e:
      main(["--devices", "1", "--run-root", str(tmp_path / "r")])
    assert e.value.code == 2
  assert not (tmp_path / "r").exists()  # nothing ran


def test_scaling_refuses_creatures_on_as_many_forced_devices_as_cores_before_the_first_run(tmp_path, capsys):
  """train.py would refuse the last run only (ppo_run.sharding_for), after the 1-device run's whole budget."""
  from mjx_graphrl.benchmarks.scaling import main

  n = max(2, len(os.sched_getaffinity(0)))
  with pytest.raises(SystemExit) as e:
    main(["--cpu", "--devices", "1", str(n), "--evals", str(2 * n), "--run-root", str(tmp_path / "r")])
  assert e.value.code == 2 and f"--cpu: {n} forced devices on" in capsys.readouterr().err
  assert not (tmp_path / "r").exists()


def test_ctrl_c_keeps_the_finished_rows_and_exits_130_with_one_line(tmp_path):
  """SIGINT after the first row, while the next is timed: that row stays in --out, the exit is 130
  with one line and no traceback (exiting with a jitted call in flight once crashed with SIGSEGV)."""
  out = tmp_path / "rows.jsonl"
  env = cpu_subprocess_env()
  proc = subprocess.Popen(
    [sys.executable, "-m", "mjx_graphrl.benchmarks", "consensus", "--sizes", "6", "--batch-sizes", "4", "4096",
     "--topologies", "complete", "--steps-per-call", "50", "--timed-calls", "20", "--out", str(out)],
    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
  first = ""
  while not first.startswith("{") and proc.poll() is None:
    first = proc.stdout.readline()  # the first row's JSON line; the second row then compiles and runs
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=120)
  assert proc.returncode == 130, err[-2000:]
  assert "Traceback" not in err
  assert err.strip().splitlines()[-1].startswith("interrupted: the JSON rows printed above are kept"), err[-2000:]
  rows = [json.loads(line) for line in out.read_text().splitlines()]
  assert [r["num_envs"] for r in rows] == [4] and json.loads(first) == rows[0]


def test_scaling_ctrl_c_lets_the_run_in_flight_save_its_checkpoint_and_stops(tmp_path):
  """Ctrl-C at a terminal (SIGINT to the process group) once train.py has a checkpoint: train.py saves
  after its chunk and is waited for, its lines echoed; the 2-device run never starts."""
  import re

  root = tmp_path / "runs"
  proc = subprocess.Popen(
    [sys.executable, "-m", "mjx_graphrl.benchmarks", "scaling", "--cpu", "--devices", "1", "2", "--env", "consensus",
     "--policy", "gcn", "--envs-per-device", "8", "--timesteps", str(80 * 20000), "--evals", "100",
     "--run-root", str(root), "--set", *SCALING_SET],
    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=cpu_subprocess_env(),
    start_new_session=True)  # a process group of its own, as a terminal gives a command
  ckpts = root / "devices1" / "checkpoints"
  deadline = time.monotonic() + 240
  while proc.poll() is None and time.monotonic() < deadline and not (
      ckpts.is_dir() and any(c.name.isdigit() for c in ckpts.iterdir())):
    time.sleep(0.2)
  os.killpg(proc.pid, signal.SIGINT)
  out, err = proc.communicate(timeout=120)
  assert proc.returncode == 130, err[-2000:]
  assert "Traceback" not in err
  assert err.strip().splitlines()[-1].startswith("interrupted: the JSON rows printed above are kept")
  saved = re.search(r"interrupted: saved a checkpoint at update (\d+)", out)  # train.py's line, echoed
  assert saved and "interrupted: consensus gcn" in out, out[-2000:]
  assert saved.group(1) in {c.name for c in ckpts.iterdir()}
  assert not (root / "devices2").exists()


def test_help_names_each_options_default(capsys, monkeypatch):
  from mjx_graphrl.benchmarks.envs import main

  monkeypatch.setenv("COLUMNS", "300")  # one line per option
  with pytest.raises(SystemExit):
    main(["--help"])
  text = capsys.readouterr().out
  assert "numbers of envs (default: 4096 16384 65536)" in text  # a list as it is typed
  assert "env steps per jitted call (default: 100)" in text
  assert "(default: None)" not in text and "(default: )" not in text  # nothing shown for unset options


def test_scaling_refuses_a_run_root_that_holds_earlier_runs(tmp_path, capsys):
  """train.py would refuse the second run's dir only after the first run had trained."""
  from mjx_graphrl.benchmarks.scaling import main

  (tmp_path / "devices2").mkdir()
  (tmp_path / "devices2" / "metrics.csv").write_text("update\n1\n")
  with pytest.raises(SystemExit) as exit_info:
    main(["--cpu", "--env", "consensus", "--devices", "1", "2", "--run-root", str(tmp_path)])
  assert exit_info.value.code == 2
  assert capsys.readouterr().err.startswith(f"error: --run-root {tmp_path} holds runs of an earlier benchmark "
                                            "(devices2); choose another")
  assert not (tmp_path / "devices1").exists()


def test_help_lists_every_benchmark_with_what_it_measures(capsys):
  import importlib

  from mjx_graphrl.benchmarks.__main__ import BENCHMARKS, main

  assert main(["--help"]) == 0 and main([]) == 2  # no name: the list, and a failing exit
  text = capsys.readouterr().out
  for name, (module, what) in BENCHMARKS.items():
    assert f"  {name}" in text and what in text
    assert callable(importlib.import_module(module).main)


@pytest.mark.parametrize("bench,args,message", [
  ("consensus", ["--steps-per-call", "0"], "argument --steps-per-call: expected a whole number >= 1, got 0"),
  ("consensus", ["--batch-sizes", "-4"], "argument --batch-sizes: expected a whole number >= 1, got -4"),
  # Every swarm is built before the first is timed: 'complete' is not measured before 'bogus' fails.
  ("consensus", ["--sizes", "6", "--batch-sizes", "2", "--topologies", "complete", "bogus"],
   "error: consensus: unknown topology 'bogus'"),
  ("consensus", ["--batch-sizes", "2", "--out", "<file>/rows.jsonl"], "is a file, not a directory"),
  ("envs", ["--window", "0"], "argument --window: expected a whole number >= 1, got 0"),
  ("envs", ["--batch-sizes", "-2"], "--batch-sizes takes whole numbers of envs >= 1, got -2"),
  ("envs", ["--envs", ","], "error: --envs names nothing"),  # once measured nothing and exited 0
  ("envs", ["--batch-sizes", ",", ","], "error: --batch-sizes names nothing"),
  ("policies", ["--legs", "5"], "error: centipede: need an even num_legs >= 4"),
  ("policies", ["--env", "consensus"], "error: policies: --env consensus has no static creature graph"),
  ("policies", ["--env", "legged6", "--legs", "30"], "--env takes its graph and F from the env"),
  ("policies", ["--policies", "gcn", "recgcn", "--k", "0", "--batch-sizes", "2"], "error: recgcn policy: k"),
  ("ppo", ["--chunks", "0"], "argument --chunks: expected a whole number >= 1, got 0"),
  ("ppo", ["--chunks", "4", "--warmup-chunks", "4"], "--warmup-chunks must be in 0..--chunks - 1 (3), got 4"),
  ("ppo", ["--parts", "breakdown", "--policies", "mlp", "--ppo-set", "update_epochs=1"],
   "error: --parts breakdown needs update_epochs >= 2"),
  ("ppo", ["--parts", "seeds", "--ppo-set", "update_epochs=1"], "--parts seeds has none"),  # would be ignored
  ("scaling", ["--cpu", "--plot", "curves.txt"], "curves.txt: matplotlib writes no '.txt' figures; give one of "),
  ("scaling", ["--cpu", "--plot", "<file>/curves.png"], "is a file, not a directory"),
  ("scaling", ["--cpu", "--run-root", "<file>"], "is a file, not a directory"),
  ("scaling", ["--cpu", "--env", "legged08"], "unknown env 'legged08'; valid choices: ant, consensus, "),
  ("scaling", ["--cpu", "--policy", "gnn"], "unknown policy 'gnn'; valid choices: consensus, gcn, "),
])
def test_benchmarks_refuse_bad_input_before_measuring_anything(bench, args, message, tmp_path, capsys):
  """A bad number, name or output path is one error (exit 2) before anything is timed: not a
  traceback after the measurements, nor a row of nonsense rates."""
  from mjx_graphrl.benchmarks.__main__ import main

  a_file = tmp_path / "a_file"
  a_file.write_text("")
  try:
    code = main([bench, *(a.replace("<file>", str(a_file)) for a in args)])
  except SystemExit as e:  # argparse's parser.error
    code = e.code
  out = capsys.readouterr()
  assert code == 2 and message in out.err, out.err
  assert out.err.startswith("error: ") and out.err.count("\n") == 1, out.err  # one line, no usage block
  assert "{" not in out.out and "Traceback" not in out.err  # no JSON row: nothing was measured


def test_seeds_part_divides_by_the_one_seed_run_whatever_the_order(monkeypatch, capsys):
  """--seed-counts 16 1 used to take the 16-seed run (run first) as the "vs 1 seed" baseline."""
  from mjx_graphrl.benchmarks import ppo

  monkeypatch.setattr(ppo, "train_timed", lambda cfg, *a, **k: {"steady_steps_per_s": 100.0 * cfg.num_seeds ** 0.5})
  monkeypatch.setattr(ppo, "write_jsonl", lambda rows, out: None)
  seen = []
  monkeypatch.setattr(ppo, "format_table", lambda rows, cols: seen.extend(rows) or "")
  assert ppo.main(["--parts", "seeds", "--seed-counts", "16", "1", "--seed-envs", "2", "--seed-updates", "4"]) == 0
  ratio = {r["num_seeds"]: r["aggregate_over_one_seed"] for r in seen}
  assert ratio == {1: 1.0, 16: 4.0}
  assert ppo.main(["--parts", "seeds", "--seed-counts", "4", "--seed-envs", "2", "--seed-updates", "4"]) == 0
  assert seen[-1]["aggregate_over_one_seed"] is None  # no 1-seed run: no ratio to it


@pytest.mark.parametrize("args,message", [
  (["--parts", "seeds", "--seed-updates", "1"],
   "--seed-updates: 1 update(s) make 1 chunk(s), none after the 1 warm-up"),
  (["--parts", "brax", "--num-envs", "3"], "--parts brax: --num-envs x 16 sequences must split into 32 minibatches"),
])
def test_ppo_benchmark_refuses_budgets_without_a_steady_chunk(args, message, capsys):
  """Such a run's "steady" rate was the compile chunk's; Brax's batch_size must split into its minibatches."""
  from mjx_graphrl.benchmarks import ppo

  with pytest.raises(SystemExit) as exit_info:
    ppo.main(args)
  assert exit_info.value.code == 2 and capsys.readouterr().err.startswith(f"error: {message}")


def test_scaling_reads_a_chunk_whose_evaluation_is_nan_as_its_own(tmp_path):
  from mjx_graphrl.benchmarks.scaling import read_chunks

  (tmp_path / "metrics.csv").write_text(
    "update,env_steps,eval_return,eval_length,env_steps_per_s,chunk_s\n"
    "1,10,,,,\n2,20,5.0,10,4.0,5.0\n3,30,,,,\n4,40,nan,10,4.0,5.0\n5,50,,,,\n6,60,7.0,10,4.0,5.0\n")
  assert [c["updates"] for c in read_chunks(tmp_path / "metrics.csv")] == [2, 2, 2]  # not [2, 4]


@pytest.mark.parametrize("ant_steps,chunks,updates", [(30_000_000, 10, 100), (400_000, 4, 4), (327_680 * 20, 10, 20)])
def test_ppo_brax_part_trains_ours_and_brax_for_the_same_steps(ant_steps, chunks, updates, monkeypatch):
  """Brax rounds its budget up to whole updates per epoch, ours rounded down: at 30M steps ours trained
  29.49M against Brax's 32.77M, so its reward was compared after 10% fewer steps."""
  from mjx_graphrl.benchmarks import ppo

  seen = {}

  def ours(config, env, policy, n_chunks, warmup):
    seen["ours_updates"] = config.num_updates
    seen["ours_chunks"] = ppo.num_chunks(config, n_chunks)
    return {"steady_steps_per_s": 1.0, "reward": 1.0, "wall_s": 1.0, "train_wall_s": 0.9,
            "env_steps": config.total_timesteps}

  def brax(num_timesteps, num_evals, *args):
    seen["brax_steps"], seen["brax_epochs"] = num_timesteps, num_evals - 1
    return {"steady_steps_per_s": 1.0, "reward": 1.0, "wall_s": 1.0, "eval_s": 0.1, "env_steps": num_timesteps}

  monkeypatch.setattr(ppo, "train_timed", ours)
  monkeypatch.setattr(ppo, "brax_baseline", brax)
  assert ppo.main(["--parts", "brax", "--ant-steps", str(ant_steps), "--chunks", str(chunks),
                   "--warmup-chunks", "1"]) == 0
  per_update = 4096 * 5 * 16
  assert seen["ours_updates"] == updates and seen["ours_chunks"] == chunks
  assert seen["brax_steps"] == updates * per_update >= ant_steps and seen["brax_epochs"] == chunks
  # Brax's own rounding (its ppo/train.py) of what it is given: the same updates, not more
  assert seen["brax_epochs"] * math.ceil(seen["brax_steps"] / (seen["brax_epochs"] * per_update)) == updates


def test_ppo_brax_row_also_compares_the_walls_without_their_evaluations(tmp_path, monkeypatch):
  """Brax's trainer evaluates num_evals times one after another, ours once at the end: session 37's
  wall ratio 0.57x counted ten more evaluations on Brax's side."""
  from mjx_graphrl.benchmarks import ppo

  ours = {"steady_steps_per_s": 10.0, "reward": 4.0, "wall_s": 78.0, "train_wall_s": 76.4, "env_steps": 7}
  brax = {"steady_steps_per_s": 8.0, "reward": 5.0, "wall_s": 137.4, "eval_s": 16.4, "env_steps": 7}
  monkeypatch.setattr(ppo, "train_timed", lambda *a, **k: ours)
  monkeypatch.setattr(ppo, "brax_baseline", lambda *a, **k: brax)
  out = tmp_path / "ppo.jsonl"
  assert ppo.main(["--parts", "brax", "--out", str(out)]) == 0
  row = [json.loads(line) for line in out.read_text().splitlines()][-1]
  assert row["benchmark"] == "ppo_vs_brax_ant" and row["throughput_ratio"] == 1.25
  assert row["ours_eval_s"] == pytest.approx(1.6) and row["brax_eval_s"] == 16.4
  assert row["wall_ratio_without_evals"] == pytest.approx(76.4 / 121.0)


def test_ppo_brax_part_keeps_our_ant_row_when_brax_is_cut_off(tmp_path, monkeypatch):
  """A device lease that ends during Brax's trainer used to lose our measured ant run with it."""
  from mjx_graphrl.benchmarks import ppo

  ours = {"steady_steps_per_s": 123.0, "reward": 4.5, "wall_s": 6.0, "env_steps": 7}
  monkeypatch.setattr(ppo, "train_timed", lambda *a, **k: ours)

  def cut_off(*args, **kwargs):
    raise KeyboardInterrupt  # as if the run were stopped during Brax's training

  monkeypatch.setattr(ppo, "brax_baseline", cut_off)
  out = tmp_path / "ppo.jsonl"
  with pytest.raises(KeyboardInterrupt):
    ppo.main(["--parts", "brax", "--out", str(out)])
  rows = [json.loads(line) for line in out.read_text().splitlines()]
  assert [r["benchmark"] for r in rows] == ["ppo_ant_ours"]
  assert rows[0]["steady_steps_per_s"] == 123.0 and rows[0]["reward"] == 4.5 and rows[0]["num_envs"] == 4096
  assert "device" in rows[0] and "versions" in rows[0]


def test_brax_baseline_applies_its_networks_at_the_asked_precision_and_leaves_the_rest(monkeypatch):
  """Brax's networks set no precision, so on a GPU JAX's default rounded their float32 matmuls to TF32
  while ours ran in float32: the throughput ratio compared two different computations."""
  from brax.training.agents.ppo import train as brax_ppo

  from mjx_graphrl.benchmarks import ppo

  seen = {}

  def fake_train(network_factory, progress_fn, **kwargs):
    nets = network_factory(3, 2)
    for name in ("policy_network", "value_network"):
      net = getattr(nets, name)
      params = net.init(jax.random.PRNGKey(0))
      seen[name] = set(dot_precisions(lambda p, x, net=net: net.apply(None, p, x), params, jnp.ones((4, 3))))
    # what the trainer traces outside its networks (the physics, in the real one) keeps JAX's default
    square, x = (lambda a: a @ a), jnp.ones((2, 2))
    seen["outside"] = ("dot_general" in str(jax.make_jaxpr(square)(x)), set(dot_precisions(square, x)))
    progress_fn(0, {"eval/episode_reward": 1.0, "eval/walltime": 0.5})

  monkeypatch.setattr(brax_ppo, "train", fake_train)
  for precision, expect in (("float32", "HIGHEST"), ("bf16", "BF16_BF16_F32")):
    ppo.brax_baseline(1, 2, 4, 0, (5,), precision)
    for name in ("policy_network", "value_network"):
      assert seen[name] and all(expect in p for p in seen[name]), (precision, name, seen[name])
    assert seen["outside"] == (True, set())  # a matmul, and no precision named (a jaxpr prints none then)


def test_ppo_brax_part_gives_both_trainers_one_precision_and_records_it(tmp_path, monkeypatch):
  """--ant-precision sets ours' policy and Brax's networks alike; on this CPU both fall back to
  float32, and the row says so rather than what was asked."""
  from mjx_graphrl.benchmarks import ppo
  from mjx_graphrl.policies import base

  seen = {}

  def ours(config, env, policy, *args):
    seen["ours"] = policy.precision
    return {"steady_steps_per_s": 1.0, "reward": 1.0, "wall_s": 1.0, "train_wall_s": 0.9, "env_steps": 1}

  def brax(*args):
    seen["brax"] = args[5]
    return {"steady_steps_per_s": 1.0, "reward": 1.0, "wall_s": 1.0, "eval_s": 0.1, "env_steps": 1}

  monkeypatch.setattr(ppo, "train_timed", ours)
  monkeypatch.setattr(ppo, "brax_baseline", brax)
  monkeypatch.setattr(base, "_WARNED", set())  # it warns once per process
  out = tmp_path / "ppo.jsonl"
  with pytest.warns(UserWarning, match="applies on GPUs only"):
    assert ppo.main(["--parts", "brax", "--ant-precision", "bf16_3x", "--out", str(out)]) == 0
  rows = [json.loads(line) for line in out.read_text().splitlines()]
  assert seen == {"ours": "float32", "brax": "float32"}
  assert [(r["benchmark"], r["precision"]) for r in rows] == [("ppo_ant_ours", "float32"),
                                                              ("ppo_vs_brax_ant", "float32")]
  monkeypatch.setattr(jax, "default_backend", lambda: "gpu")  # what a GPU keeps
  assert ppo.main(["--parts", "brax", "--ant-precision", "bf16_3x", "--out", str(out)]) == 0
  assert seen == {"ours": "bf16_3x", "brax": "bf16_3x"}
  assert json.loads(out.read_text().splitlines()[-1])["precision"] == "bf16_3x"
