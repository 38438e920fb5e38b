"""PPO as users run it: the CLI on a creature, resume equality, Ctrl-C, and 2 devices vs 1."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from conftest import FAST_COMPILE, ROOT, sigint_at_first_wait

from mjx_graphrl.algos.ppo import PPOConfig
from mjx_graphrl.algos.ppo_run import run_ppo, start_notes

SWARM = {"num_robots": 4, "topology": "complete", "episode_length": 20, "dt": 0.05}
SMALL = {"num_envs": 8, "unroll_length": 5, "num_unrolls": 2, "num_minibatches": 4, "update_epochs": 2,
         "eval_envs": 4, "distribution": "normal", "reward_scaling": 1.0}
TIMING = ("env_steps_per_s", "chunk_s", "eval_s", "wall_s")


def read_rows(path):
  return list(csv.DictReader(path.open()))


def test_cli_trains_a_recurrent_graph_policy_on_a_creature(tmp_path):
  args = ["env=legged6", "policy=recgcn", "policy.k=2", "policy.hidden_size=16", "algo.total_timesteps=320",
          "algo.num_envs=4", "algo.eval_envs=2", "env.episode_length=20"]
  result = subprocess.run([sys.executable, str(ROOT / "train.py"), *args], capture_output=True, text=True,
                          timeout=600, cwd=tmp_path, check=False)
  assert result.returncode == 0, result.stderr[-3000:]
  (run_dir,) = (tmp_path / "runs").iterdir()  # the dated default, naming the algo preset the env chose
  assert run_dir.name.startswith("legged6-recgcn-ppo-2"), run_dir.name
  rows = read_rows(run_dir / "metrics.csv")
  assert [int(r["update"]) for r in rows] == [1] and np.isfinite(float(rows[-1]["eval_return"]))
  assert (run_dir / "checkpoints" / "1").is_dir() and (run_dir / "policy" / "1").is_dir()
  assert any((run_dir / "tb").iterdir())
  assert (run_dir / "returns.png").stat().st_size > 0
  assert "done: legged6 recgcn, 320 env steps" in result.stdout
  assert "name: recgcn" in (run_dir / "config.yaml").read_text()


@pytest.mark.parametrize("logged,cut", [(2, False), (4, False), (2, True)])
def test_resume_continues_exactly_like_an_uninterrupted_run(tmp_path, logged, cut):
  config = PPOConfig(**SMALL, total_timesteps=4 * 80, num_evals=2)
  full = tmp_path / "full"
  run_ppo(full, 0, "consensus", SWARM, "gcn", {"hidden_size": 8}, config, tensorboard=False)
  # A run that stopped after its first chunk: checkpoint at update 2, and two rows of metrics, or four
  # where it was killed after logging its second chunk but before checkpointing it, or two and part of
  # a third where the kill came while it wrote.
  part = tmp_path / "part"
  shutil.copytree(full, part)
  shutil.rmtree(part / "checkpoints" / "4")
  rows = read_rows(full / "metrics.csv")
  with (part / "metrics.csv").open("w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows[:logged])
    if cut:
      f.write(",".join(list(rows[logged].values())[:3]))
  run_ppo(part, 0, "consensus", SWARM, "gcn", {"hidden_size": 8}, config, resume=str(part), tensorboard=False)
  resumed = read_rows(part / "metrics.csv")
  assert [int(r["update"]) for r in resumed] == [1, 2, 3, 4]
  for a, b in zip(rows, resumed):
    for k in a:
      if k not in TIMING:
        assert a[k] == b[k], (k, a[k], b[k])


def test_the_logged_rate_is_training_alone_not_the_evaluation_after_it(tmp_path, monkeypatch):
  """env_steps_per_s once divided by the chunk's whole wall, evaluation (and the wait for XLA) included:
  a rate too low by as much as the evaluation took, where Brax's and our benchmarks' are training's."""
  from mjx_graphrl.algos import ppo_run

  compile_ahead = ppo_run.compile_ahead

  class SlowEvaluation:  # the evaluation's executable, taking 0.5 s more each call
    def __init__(self, future):
      self.future = future

    def done(self):
      return self.future.done()

    def result(self):  # its first result waits 1 s more, as for a compile still running: not evaluation time
      exe = self.future.result()
      if not hasattr(self, "waited"):
        self.waited = time.sleep(1.0)
      return lambda *args: (time.sleep(0.5), exe(*args))[1]

  def slow_eval(pool, jitted, *args):
    future = compile_ahead(pool, jitted, *args)
    return future if isinstance(args[-1], int) else SlowEvaluation(future)  # chunks take (state, updates)

  monkeypatch.setattr(ppo_run, "compile_ahead", slow_eval)
  config = PPOConfig(**SMALL, total_timesteps=4 * 80, num_evals=2)
  run_ppo(tmp_path, 0, "consensus", SWARM, "gcn", {"hidden_size": 8}, config, tensorboard=False)
  ends = [r for r in read_rows(tmp_path / "metrics.csv") if r["eval_length"]]
  assert len(ends) == 2
  for r in ends:
    chunk_s, eval_s, rate = float(r["chunk_s"]), float(r["eval_s"]), float(r["env_steps_per_s"])
    assert 1.0 > eval_s >= 0.5 > chunk_s, r
    assert rate == pytest.approx(2 * 80 / chunk_s, rel=1e-9)  # 2 updates of 80 env steps, 1 seed
  assert float(ends[-1]["wall_s"]) >= sum(float(r["chunk_s"]) + float(r["eval_s"]) for r in ends)


@pytest.mark.parametrize("updates,evals", [(10, 6), (20, 15), (100, 40), (30, 20), (4, 2), (7, 7), (2, 5), (9, 1)])
def test_a_run_evaluates_num_evals_times_in_chunks_of_two_sizes_at_most(updates, evals):
  """As the README says: chunks from one evaluation to the next, algo.num_evals of them (as many as
  there are updates at most); one size once made 10 updates with num_evals=6 evaluate 5 times."""
  from mjx_graphrl.algos.ppo_run import _eval_boundaries

  bounds = _eval_boundaries(updates, evals)
  sizes = np.diff([0, *bounds])
  assert len(bounds) == min(updates, evals) and bounds[-1] == updates and (sizes >= 1).all()
  assert sizes.max() - sizes.min() <= 1  # two compiled chunk lengths at most


def test_the_notes_before_training_name_settings_as_the_command_that_started_the_run():
  """train.py's notes spell Hydra overrides; a study's spell its own flags (a study run is not started
  with algo.* overrides, so naming them would send the user to options the study has not got)."""
  config = PPOConfig(total_timesteps=3_000_000, num_envs=1024, num_seeds=5, num_evals=100)  # 36 updates
  train = start_notes(config, "legged6", resumed=False, backend="cpu")
  study = start_notes(config, "legged6", resumed=False, backend="cpu", cli="study")
  assert len(train) == len(study) == 3
  assert "algo.num_evals=100" in train[0] and "algo.total_timesteps=3,000,000 is 36 whole updates" in train[1]
  assert "a CPU-sized try: algo.num_envs=16" in train[2] and "14,745,600 env steps" in train[2]
  assert "--ppo-set num_evals=100" in study[0] and "--timesteps 3,000,000 is 36 whole updates" in study[1]
  assert study[2].endswith("a CPU-sized try: --scale small") and not any("algo." in n for n in study)
  # resumed runs do not repeat the rounding; GPUs and the swarm need no CPU warning
  assert not any("whole updates" in n for n in start_notes(config, "legged6", resumed=True, backend="cpu"))
  assert not any("hours" in n for n in start_notes(config, "legged6", resumed=False, backend="gpu"))
  assert not any("hours" in n for n in start_notes(config, "consensus", resumed=False, backend="cpu"))


def test_resuming_a_finished_run_says_there_is_nothing_to_train(tmp_path, capsys):
  config = PPOConfig(**SMALL, total_timesteps=2 * 80, num_evals=5)
  run = tmp_path / "run"
  run_ppo(run, 0, "consensus", SWARM, "gcn", {"hidden_size": 8}, config, tensorboard=False)
  # More evaluations than updates: said, and one after each update.
  assert "algo.num_evals=5 is more than the run's 2 updates" in capsys.readouterr().out
  before = (run / "metrics.csv").read_text()
  assert [r["eval_return"] != "" for r in read_rows(run / "metrics.csv")] == [True, True]
  result = run_ppo(run, 0, "consensus", SWARM, "gcn", {"hidden_size": 8}, config, resume=str(run), tensorboard=False)
  out = capsys.readouterr().out
  assert "nothing to train" in out and "already ran 2 of the 2 updates" in out and "larger algo.total_timesteps" in out
  assert "eval return nan" not in out and result["updates"] == 2
  assert (run / "metrics.csv").read_text() == before


def test_ctrl_c_saves_a_checkpoint_and_exits_130(tmp_path):
  run_dir = tmp_path / "run"
  args = ["algo=ppo", "policy=gcn", "policy.hidden_size=8", "algo.total_timesteps=800000", "algo.num_envs=8",
          "algo.num_unrolls=2", "algo.num_minibatches=4", "algo.num_evals=5000", "algo.eval_envs=2",
          "env.episode_length=20", "env.num_robots=4", f"run_dir={run_dir}"]
  proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, cwd=ROOT)
  deadline = time.time() + 240
  while time.time() < deadline and not (run_dir / "checkpoints").is_dir():
    time.sleep(0.5)
  time.sleep(2.0)
  proc.send_signal(signal.SIGINT)
  out, err = proc.communicate(timeout=120)
  assert proc.returncode == 130, err[-3000:]  # stopped early (saved): not 0, which would read as finished
  assert "interrupted: saved a checkpoint at update" in out and "Traceback" not in err
  saved = sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir())
  assert saved and saved[-1] < 800000 // 80
  # The checkpoint is whole: a resumed run starts from it.
  rows = read_rows(run_dir / "metrics.csv")
  assert int(rows[-1]["update"]) == saved[-1]


@pytest.mark.parametrize("num_evals,interrupted", [(2, True), (1, False)])
def test_ctrl_c_during_the_last_chunk_leaves_a_finished_run(tmp_path, capsys, monkeypatch, num_evals, interrupted):
  """SIGINT while the first chunk computes: with two chunks the run stops short (interrupted); where that
  chunk is the run's last, the run is whole and says "done", and stop_requested still tells the caller
  (train.py, the studies) to stop. It used to call a finished run interrupted."""
  from mjx_graphrl.algos import ppo_run

  calls = sigint_at_first_wait(monkeypatch, ppo_run)
  config = PPOConfig(**SMALL, total_timesteps=2 * 80, num_evals=num_evals)
  result = run_ppo(tmp_path, 0, "consensus", SWARM, "gcn", {"hidden_size": 8}, config, tensorboard=False)
  out = capsys.readouterr().out
  assert calls and result["stop_requested"] and result["interrupted"] == interrupted
  last = 1 if interrupted else 2  # the chunk's update and the run's last logged row
  assert int(read_rows(tmp_path / "metrics.csv")[-1]["update"]) == last
  assert sorted(int(p.name) for p in (tmp_path / "checkpoints").iterdir()) == [last]
  assert ("interrupted: saved a checkpoint at update 1" in out) == interrupted
  assert ("Ctrl-C came during the last chunk: the run finished all 2 updates" in out) != interrupted
  assert out.strip().splitlines()[-1].startswith("interrupted: " if interrupted else "done: ")


def test_ctrl_c_is_answered_while_a_jitted_chunk_computes_and_a_second_one_aborts():
  """The training loop waits with interrupt.wait_ready: SIGINT's handler runs while the chunk still
  computes, and a second SIGINT raises KeyboardInterrupt at once. A blocking device_get of a result
  that depends on the chunk (the evaluation's, as the loop reads it) held both off until the chunk
  ended (jax 0.10.2, CPU)."""
  import threading

  import jax
  import jax.numpy as jnp

  from mjx_graphrl.interrupt import StopRequest, wait_ready

  chunk = jax.jit(lambda x: jax.lax.fori_loop(0, 3000, lambda i, v: jnp.sin(v @ v.T), x))  # ~1.5 s here
  evaluate = jax.jit(lambda x: {"eval_return": x.sum()})
  x = jnp.full((300, 300), 0.01)
  chunk_exe, eval_exe = chunk.lower(x).compile(), evaluate.lower(x).compile()  # compiled ahead, as the loop's
  ready_when_handled = []

  class Recording(StopRequest):
    def _handle(self, signum, frame):
      ready_when_handled.append(state.is_ready())
      super()._handle(signum, frame)

  with Recording() as stop:
    state = chunk_exe(x)  # dispatched; computes for a while
    ev = eval_exe(state)
    for delay in (0.2, 0.4):
      threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT)).start()
    with pytest.raises(KeyboardInterrupt):
      wait_ready(ev)
  assert stop.requested and ready_when_handled == [False, False], ready_when_handled
  assert bool(jnp.isfinite(wait_ready(ev)["eval_return"]))  # and it still finishes, once waited for


def test_ctrl_c_while_a_chunk_compiles_stops_without_waiting_for_it(tmp_path, monkeypatch):
  """Ctrl-C used to wait for XLA to finish compiling and then for a whole chunk (on a CPU, at the default
  sizes, minutes and hours), and a second one for the compile's thread to end."""
  import threading

  from mjx_graphrl.algos import ppo_run

  signalled, release = [], threading.Event()

  def slow_compile(pool, jitted, *args):  # the first (chunk) compile takes 6 s; SIGINT comes 0.3 s into it
    if signalled:
      return pool.submit(lambda: jitted.lower(*args).compile())
    signalled.append(time.perf_counter() + 0.3)
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
    # (released once the test is done, then not compiled: no thread left compiling into later tests)
    return pool.submit(lambda: None if release.wait(6) else jitted.lower(*args).compile())

  monkeypatch.setattr(ppo_run, "compile_ahead", slow_compile)
  config = PPOConfig(**SMALL, total_timesteps=4 * 80, num_evals=2)
  result = run_ppo(tmp_path, 0, "consensus", SWARM, "gcn", {"hidden_size": 8}, config, tensorboard=False)
  assert result["interrupted"]
  assert time.perf_counter() - signalled[0] < 3.0  # neither the 6 s compile nor a chunk after it
  release.set()
  assert not (tmp_path / "metrics.csv").exists() and not (tmp_path / "checkpoints").exists()


TWO_DEVICE_SCRIPT = textwrap.dedent("""
  import json, jax
  from mjx_graphrl.envs import make_env
  from mjx_graphrl.policies import make_policy
  from mjx_graphrl.algos.ppo import PPOConfig, make_train, device_sharding
  cfg = PPOConfig(**{config}, total_timesteps=3 * 80)
  env = make_env("consensus", **{swarm})
  fns = make_train(cfg, env, make_policy("gcn", env, hidden_size=8), device_sharding(cfg.num_envs))
  state, metrics = jax.jit(fns.train)(jax.random.PRNGKey(0))
  sharding = state.env_state.obs["nodes"].sharding
  print(json.dumps({{"devices": jax.device_count(), "spread": len(sharding.device_set),
                     "loss": metrics["loss"].tolist(), "reward": metrics["reward"].tolist()}}))
""")


def run_script(devices):
  env = {**os.environ, "XLA_FLAGS": f"{FAST_COMPILE} --xla_force_host_platform_device_count={devices}",
         "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
  code = TWO_DEVICE_SCRIPT.format(config=repr(SMALL), swarm=repr(SWARM))
  result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env,
                          check=False)
  assert result.returncode == 0, result.stderr[-3000:]
  return json.loads(result.stdout.strip().splitlines()[-1])


def test_two_devices_match_one():
  one, two = run_script(1), run_script(2)
  assert one["devices"] == 1 and two["devices"] == 2 and two["spread"] == 2
  np.testing.assert_allclose(two["reward"], one["reward"], rtol=1e-4, atol=1e-6)
  np.testing.assert_allclose(two["loss"], one["loss"], rtol=1e-3, atol=1e-5)


def test_bad_sharding_and_names_are_rejected():
  import jax

  from mjx_graphrl import ConfigError
  from mjx_graphrl.algos.ppo import device_sharding
  with pytest.raises(ConfigError, match="does not split over 2 devices"):
    device_sharding(7, devices=[jax.devices()[0]] * 2)


MULTI_ARGS = ["algo=ppo", "policy=gcn", "policy.hidden_size=8", "algo.num_envs=8", "algo.num_unrolls=2",
              "algo.num_minibatches=4", "algo.update_epochs=2", "algo.eval_envs=4", "algo.distribution=normal",
              "algo.reward_scaling=1.0", "env.num_robots=4", "env.episode_length=20",
              "env.dt=0.05", "env.topology=complete"]


def free_port():
  import socket
  with socket.socket() as s:
    s.bind(("localhost", 0))
    return s.getsockname()[1]


def train_processes(run_dir, timesteps, processes, *extra):
  """train.py as `processes` jax.distributed processes of one CPU device each (or, for 1, one
  process with 2 forced CPU devices); returns each process's stdout."""
  args = [*MULTI_ARGS, f"algo.total_timesteps={timesteps}", f"run_dir={run_dir}", *extra]
  env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
  if processes == 1:
    cmds = [(args, {**env, "XLA_FLAGS": f"{FAST_COMPILE} --xla_force_host_platform_device_count=2"})]
  else:
    port = free_port()
    cmds = [([*args, "distributed.enabled=true", f"distributed.coordinator_address=localhost:{port}",
              f"distributed.num_processes={processes}", f"distributed.process_id={i}"], env)
            for i in range(processes)]
  procs = [subprocess.Popen([sys.executable, str(ROOT / "train.py"), *a], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=e) for a, e in cmds]
  outs = [p.communicate(timeout=300) for p in procs]
  for p, (_, err) in zip(procs, outs):
    assert p.returncode == 0, err[-3000:]
  return [out for out, _ in outs]


def test_two_processes_train_and_resume_like_one_process_with_two_devices(tmp_path):
  """Multi-host through jax.distributed (2 CPU processes on localhost, one device each): the same
  global computation as one process with 2 devices, including a stop and a resume."""
  train_processes(tmp_path / "one", 4 * 80, 1, "algo.num_evals=4")  # evaluations after updates 1-4
  multi = tmp_path / "multi"
  outs = train_processes(multi, 1 * 80, 2, "algo.num_evals=1")  # stops after update 1
  assert "done: consensus gcn, 80 env steps" in outs[0] and "done:" not in outs[1]  # process 0 reports
  assert [p.name for p in (multi / "checkpoints").iterdir()] == ["1"]
  # Three chunks after the resume, one compiled program: the restored state must come back laid out as
  # the chunk returns it (replicated, it ran the first chunk and was refused by the second).
  train_processes(multi, 4 * 80, 2, "algo.num_evals=4", f"resume={multi}")
  one, two = read_rows(tmp_path / "one" / "metrics.csv"), read_rows(multi / "metrics.csv")
  assert [int(r["update"]) for r in two] == [1, 2, 3, 4]  # one writer: no row twice
  for a, b in zip(one, two):
    for k in a:
      if k not in TIMING and a[k]:
        np.testing.assert_allclose(float(b[k]), float(a[k]), rtol=1e-4, atol=1e-5, err_msg=k)


def test_the_learning_curve_plots_the_finite_returns_of_metrics_csv(tmp_path):
  from mjx_graphrl.plots import plot_learning_curve

  header = "update,env_steps,episode_return,eval_return,eval_length,eval_return_seed0,eval_return_seed1\n"
  (tmp_path / "metrics.csv").write_text(header + "1,100,nan,nan,,,\n2,200,5.0,7.0,20,6.0,8.0\n"
                                        "3,300,6.0,nan,,,\n4,400,nan,9.0,20,8.5,9.5\n")
  fig = plot_learning_curve(tmp_path / "metrics.csv", tmp_path / "returns.png", "t")
  assert (tmp_path / "returns.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  lines = {line.get_label(): (list(line.get_xdata()), list(line.get_ydata())) for line in fig.axes[0].lines}
  assert lines["training episodes (mean)"] == ([200.0, 300.0], [5.0, 6.0])
  assert lines["evaluation (mean of 2 seeds)"] == ([200.0, 400.0], [7.0, 9.0])
  assert len(lines) == 4  # and one thin line per seed
  # Drawing leaves the caller's backend alone (a notebook's inline one, say): plots.py once selected Agg.
  script = ("import matplotlib; matplotlib.use('svg'); import mjx_graphrl.studies.common; "
            "from mjx_graphrl import plots; "
            f"plots.plot_learning_curve({str(tmp_path / 'metrics.csv')!r}, {str(tmp_path / 'again.png')!r}); "
            "print(matplotlib.get_backend())")
  result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
  assert result.stdout.strip() == "svg", result.stderr[-2000:]
  (tmp_path / "empty.csv").write_text(header + "1,100,nan,nan,,,\n")
  assert plot_learning_curve(tmp_path / "empty.csv", tmp_path / "none.png") is None
  assert not (tmp_path / "none.png").exists()
