"""train.py as a user runs it: a tiny default run end to end, and one-line errors for bad input."""

import csv
import os
import re
import subprocess
import sys

import pytest
from conftest import ROOT

TINY = ["algo.num_iterations=4", "algo.iterations_per_chunk=2", "algo.num_envs=8", "algo.rollout_length=10",
        "algo.buffer_size=400", "algo.sgd_steps=2", "algo.batch_size=16", "algo.eval_sizes=[6,20]",
        "algo.eval_topologies=[complete,weak]", "algo.eval_envs=2", "algo.eval_steps=20"]


# jax caches only compiles of >= 1 s by default, and this tiny run's may all be quicker on an idle machine
CACHE_EVERY_COMPILE = {"JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}


def train(*args, timeout=300, cwd=ROOT, env=None):
  return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], capture_output=True, text=True,
                        timeout=timeout, cwd=cwd, check=False, env=env)


def test_default_run_writes_the_run_directory(tmp_path):
  cache = tmp_path / "xla-cache"
  env = {**os.environ, **CACHE_EVERY_COMPILE}
  result = train(*TINY, f"compile_cache={cache}", cwd=tmp_path, env=env)  # no run_dir: the dated default under ./runs
  assert result.returncode == 0, result.stderr[-3000:]
  (run_dir,) = (tmp_path / "runs").iterdir()
  assert re.fullmatch(r"consensus-consensus-dagger-\d{8}-\d{6}", run_dir.name), run_dir.name  # mode, not "imitation"
  assert any(p.name.startswith("jit_") for p in cache.iterdir())  # the persistent compilation cache
  for name in ("config.yaml", "metrics.csv", "eval.md", "eval.csv", "consensus.png", "loss.png"):
    assert (run_dir / name).is_file(), name
  rows = list(csv.DictReader((run_dir / "metrics.csv").open()))
  assert [int(r["iteration"]) for r in rows] == [1, 2, 3, 4]
  assert (run_dir / "checkpoints" / "4").is_dir()
  assert (run_dir / "consensus.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  assert "name: consensus" in (run_dir / "config.yaml").read_text()
  eval_rows = list(csv.DictReader((run_dir / "eval.csv").open()))
  assert {(r["topology"], r["N"]) for r in eval_rows} == {(t, n) for t in ("complete", "weak") for n in ("6", "20")}
  assert "| complete | 20 |" in result.stdout and "done: 4 iterations" in result.stdout
  assert "(trained on N=6) on 2 topologies x N in [6, 20]" in result.stdout  # which N it learned on


def test_compile_cache_null_is_off_also_under_the_environment_variable(tmp_path):
  """jax reads $JAX_COMPILATION_CACHE_DIR at import: compile_cache=null must still turn the cache off."""
  cache = tmp_path / "env-cache"
  env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache), **CACHE_EVERY_COMPILE}  # so a cache left on shows
  result = train(*TINY, f"run_dir={tmp_path / 'run'}", "compile_cache=null", env=env)
  assert result.returncode == 0, result.stderr[-3000:]
  assert not cache.exists() or not any(cache.iterdir())


def test_a_compile_cache_that_cannot_be_written_is_one_note_and_the_run_goes_on(tmp_path):
  """A cache is only a faster start: one that cannot be made (here under a file) is said once, and the
  run trains without one (jax warned at every compile, 'Error reading persistent compilation cache')."""
  a_file = tmp_path / "a_file"
  a_file.write_text("")
  result = train(*TINY, f"run_dir={tmp_path / 'run'}", f"compile_cache={a_file / 'cache'}",
                 env={**os.environ, **CACHE_EVERY_COMPILE})
  assert result.returncode == 0, result.stderr[-3000:]
  assert (f"note: compile_cache: cannot write {a_file / 'cache'}: {a_file} is a file, not a directory; "
          "compiling without a persistent cache") in result.stdout
  assert "compilation cache" not in result.stderr and "done: 4 iterations" in result.stdout


@pytest.mark.parametrize("arg,expected", [
  ("env=swarm", "error: unknown env 'swarm'; valid choices: ant, consensus, legged10, legged18, legged6"),
  ("policy=transformer", "error: unknown policy 'transformer'; valid choices: "),
  ("algo=sac", "error: unknown algo 'sac'; valid choices: "),
  # Hydra keeps the last of two choices without a word (this trained legged18 for hours)
  ("env=legged6 env=legged18", "error: env is chosen twice (env=legged6 and env=legged18); give it once"),
  ("env=legged6,legged10", "error: env=legged6,legged10 names several; give one, or add -m to sweep over them"),
  ("-m env=legged6,legged01", "error: unknown env 'legged01'; valid choices: "),  # a sweep's names, each
])
def test_unknown_group_names_exit_2_with_one_line(arg, expected):
  result = train(*arg.split(" "), timeout=60)
  assert result.returncode == 2
  assert result.stderr.strip().count("\n") == 0 and result.stderr.startswith(expected), result.stderr


@pytest.mark.parametrize("arg,expected", [
  ("env.num_robots=1", "error: consensus: num_robots must be an integer >= 2, got 1"),
  ("env=ant policy=recgcn", "error: policy=recgcn needs a graph observation, and env 'ant' has a flat one only"),
  ("env.topology=star", "error: consensus: unknown topology 'star'; valid choices: complete, cycle"),
  # The final evaluation's settings too, not after training.
  # ... naming the setting that made the bad env (eval_sizes, not the env's num_robots).
  ("algo.eval_topologies=[cycle,star]", "error: the evaluation (algo.eval_sizes, algo.eval_topologies, "
   "algo.eval_steps) at N=6, topology star: consensus: unknown topology 'star'; valid choices: complete,"),
  ("algo.eval_sizes=[]", "error: imitation: eval_sizes must name at least one, got []"),
  ("algo.eval_topologies=[]", "error: imitation: eval_topologies must name at least one, got []"),
  ("algo.eval_sizes=[6,1]", "error: the evaluation (algo.eval_sizes, algo.eval_topologies, algo.eval_steps) at "
   "N=1, topology complete: consensus: num_robots must be an integer >= 2, got 1"),
  ("algo=ppo distributed.enabled=true", "error: distributed: give run_dir=<path all processes share>"),
  ("algo=ppo run_dir=x distributed.enabled=true distributed.num_processes=2",
   "error: distributed: give coordinator_address, num_processes and process_id together"),
  # Hydra's own report of a key it cannot override is seven lines and exit 1; train.py checks first.
  ("algo.num_iteration=300", "error: unknown config key 'algo.num_iteration'; did you mean algo.num_iterations? "
   "(keys of algo: mode, num_envs,"),
  ("env=legged6 env.num_leg=8", "error: unknown config key 'env.num_leg'; did you mean env.num_legs?"),
  ("seeed=3", "error: unknown config key 'seeed'; did you mean seed?"),
  ("algoo.lr=1", "error: unknown config key 'algoo.lr'; did you mean algo? (keys of the top level: "),
  ("algo.num_iterations=[1", "error: cannot parse the override 'algo.num_iterations=[1': "),
  ("seed=abc", "error: seed must be an integer, got 'abc'"),
  # A value of the wrong kind is named, not a ValueError's traceback (nor, for a switch, accepted).
  ("env.num_robots=abc", "error: consensus env: num_robots must be an integer, got 'abc'"),
  ("env.weighted=maybe", "error: consensus env: weighted must be true or false, got 'maybe'"),
  # A key added that nothing reads would be ignored without a word.
  ("+foo=1", "error: unknown config key(s) of the top level: foo; valid: env, policy, algo, seed,"),
  ("+distributed.port=1", "error: unknown config key(s) of distributed: port; valid: enabled,"),
  # An interpolation that cannot resolve (an unset variable, a missing key) was OmegaConf's traceback.
  ("seed=${oc.env:MJX_GRAPHRL_UNSET_VARIABLE}", "error: cannot resolve the config: "),
  ("algo.num_iterations=${algo.nope}", "error: cannot resolve the config: "),
])
def test_bad_values_exit_2_with_one_line_before_compiling(arg, expected):
  result = train(*arg.split(), timeout=120)
  assert result.returncode == 2
  assert result.stderr.strip() == result.stderr.strip().splitlines()[0]
  assert result.stderr.startswith(expected), result.stderr
  assert "Traceback" not in result.stderr + result.stdout


def test_a_warning_is_one_line_like_an_error():
  result = train("env=legged6", "policy=gcn", "policy.precision=tf32", "algo.num_minibatches=3", timeout=120)
  assert result.returncode == 2
  assert result.stderr.splitlines() == [
    "warning: policy precision 'tf32' applies on GPUs only; on this CPU the policy runs in float32",
    "error: ppo: num_envs * num_unrolls = 65536 sequences do not split into num_minibatches = 3 equal "
    "minibatches"], result.stderr


def test_the_other_commands_print_warnings_as_one_line_too():
  """render, benchmarks and studies run through interrupt.run_command (render's precision warning was
  Python's two lines: file:line and the source line)."""
  script = ("import warnings; from mjx_graphrl.interrupt import run_command; "
            "run_command(lambda: warnings.warn('policy precision applies on GPUs only') or 0)")
  result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=False)
  assert result.returncode == 0 and result.stderr == "warning: policy precision applies on GPUs only\n", result.stderr


def test_a_run_dir_that_holds_a_run_is_refused_without_resume(tmp_path):
  """A new run there pruned the old run's checkpoints with its own, and render/resume then failed in orbax."""
  run = tmp_path / "run"
  (run / "checkpoints" / "32").mkdir(parents=True)
  (run / "metrics.csv").write_text("update\n32\n")
  result = train("algo=ppo", f"run_dir={run}", timeout=120)
  assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
  assert result.stderr.strip() == (f"error: run_dir {run} already holds a run (checkpoints, metrics.csv): add "
                                   f"resume={run} to continue it, delete it, or choose another run_dir")
  assert not (run / "config.yaml").exists() and (run / "metrics.csv").read_text() == "update\n32\n"
  other = tmp_path / "other"  # resume=<a run> run_dir=<another run>: this run's checkpoints would mix with that's
  (other / "checkpoints" / "8").mkdir(parents=True)
  result = train("algo=ppo", f"resume={run}", f"run_dir={other}", timeout=120)
  assert result.returncode == 2 and result.stderr.strip() == (
    f"error: run_dir {other} already holds a run (checkpoints): add resume={other} to continue it, delete it, "
    "or choose another run_dir"), result.stderr
  result = train(f"run_dir={run}", timeout=120)  # imitation has no resume
  assert result.stderr.strip().endswith("already holds a run (checkpoints, metrics.csv): delete it, or choose "
                                        "another run_dir"), result.stderr
  # Killed while writing its first checkpoint (a second Ctrl-C): resume= would find none, so not offered.
  half = tmp_path / "half"
  (half / "checkpoints" / "50.orbax-checkpoint-tmp").mkdir(parents=True)
  (half / "metrics.csv").write_text("update\n50\n")
  result = train("algo=ppo", f"run_dir={half}", timeout=120)
  assert result.returncode == 2 and result.stderr.strip() == (
    f"error: run_dir {half} holds a run stopped before its first checkpoint (checkpoints, metrics.csv), nothing "
    "to resume: delete it, or choose another run_dir"), result.stderr
  copied = tmp_path / "copied"  # a run copied without checkpoints/ (for render): nothing to resume either
  (copied / "policy" / "8").mkdir(parents=True)
  result = train("algo=ppo", f"run_dir={copied}", timeout=120)
  assert result.returncode == 2 and result.stderr.strip() == (
    f"error: run_dir {copied} already holds a run (policy): delete it, or choose another run_dir"), result.stderr
  blocker = tmp_path / "file"
  blocker.write_text("")
  result = train(f"run_dir={blocker / 'run'}", timeout=120)
  assert result.returncode == 2 and "Traceback" not in result.stderr
  assert result.stderr.strip() == f"error: run_dir: cannot write {blocker / 'run'}: {blocker} is a file, not a " \
                                  "directory"


def test_resume_with_other_settings_is_one_line_and_leaves_the_run_alone(tmp_path):
  """Resuming a run with settings it was not trained with would fail deep inside orbax (or train
  something else); it is refused before anything is written, naming what differs."""
  run = tmp_path / "run"
  run.mkdir()
  job = train("env=legged6", "policy=mlp", "--cfg", "job", timeout=60)  # the config such a run saved
  assert job.returncode == 0, job.stderr
  (run / "config.yaml").write_text(job.stdout)
  result = train("env=legged6", "policy=recgcn", f"resume={run}", timeout=120)
  assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
  assert result.stderr.startswith(f"error: resume: {run} was trained with other settings (policy.name: 'mlp' "
                                  "there, 'recgcn' here)"), result.stderr
  assert (run / "config.yaml").read_text() == job.stdout
  # The same settings pass this check (algo.total_timesteps may grow, a replay switch may change, and a
  # run saved before an option existed lacks its key); the missing checkpoint is next.
  assert "  jacobian: auto\n" in job.stdout and "  unroll_bptt: true\n" in job.stdout
  (run / "config.yaml").write_text(job.stdout.replace("  jacobian: auto\n", ""))
  result = train("env=legged6", "policy=mlp", "algo.total_timesteps=20000000", "algo.unroll_bptt=false",
                 f"resume={run}", timeout=120)
  assert result.returncode == 2 and result.stderr.strip() == f"error: resume: {run} has no checkpoints/ directory"
  # A number saved as 4096.0 (algo.num_envs=4096.0 trains as 4096) is the 4096 given now.
  assert "  num_envs: 4096\n" in job.stdout
  (run / "config.yaml").write_text(job.stdout.replace("  num_envs: 4096\n", "  num_envs: 4096.0\n"))
  result = train("env=legged6", "policy=mlp", "algo.num_envs=4096", f"resume={run}", timeout=120)
  assert result.returncode == 2 and result.stderr.strip() == f"error: resume: {run} has no checkpoints/ directory"


def test_a_resume_with_nothing_left_to_train_leaves_config_yaml_alone(tmp_path, monkeypatch):
  """In process, the trainer replaced: resuming a run whose last checkpoint is at or past the updates
  asked for trains nothing (run_ppo says so), and config.yaml must still be the run's (render, resume
  and the studies read it), not the smaller total_timesteps given; with updates left it is rewritten."""
  from hydra import compose, initialize_config_dir
  from omegaconf import OmegaConf

  from mjx_graphrl.algos import ppo_run

  train_py = load_train_py()
  monkeypatch.setattr(ppo_run, "run_ppo", lambda *args, **kwargs: {})
  run = tmp_path / "run"
  overrides = ["algo=ppo", "policy=gcn", "algo.num_envs=8", "algo.num_unrolls=2", "algo.num_minibatches=4"]
  with initialize_config_dir(config_dir=str(train_py.CONFIG_DIR), version_base=None):
    trained = compose("config", overrides=[*overrides, "algo.total_timesteps=800", f"run_dir={run}"])
    shorter = compose("config", overrides=[*overrides, "algo.total_timesteps=400", f"resume={run}"])
    longer = compose("config", overrides=[*overrides, "algo.total_timesteps=8000", f"resume={run}"])
  saved = OmegaConf.to_yaml(trained)
  run.mkdir()
  (run / "config.yaml").write_text(saved)
  (run / "checkpoints" / "10").mkdir(parents=True)  # 800 steps: 10 updates of 80 (8 envs x 5 steps x 2)
  train_py.launch(OmegaConf.to_container(shorter, resolve=True), OmegaConf.to_yaml(shorter), "ppo")
  assert (run / "config.yaml").read_text() == saved
  train_py.launch(OmegaConf.to_container(longer, resolve=True), OmegaConf.to_yaml(longer), "ppo")
  assert "total_timesteps: 8000" in (run / "config.yaml").read_text()


def test_the_replay_switches_are_free_to_change_on_resume():
  """train.py names them itself (it imports no jax before its checks): they must stay ppo.REPLAY_SWITCHES."""
  from mjx_graphrl.algos.ppo import REPLAY_SWITCHES
  assert {f"algo.{k}" for k in REPLAY_SWITCHES} <= set(load_train_py().RESUME_FREE)


def test_resuming_an_annealed_run_with_another_length_says_the_rate_changes(tmp_path, capsys):
  train_py = load_train_py()
  run = tmp_path / "run"
  run.mkdir()
  raw = {"algo": {"name": "ppo", "anneal_lr": True, "total_timesteps": 1000}, "seed": 0}
  (run / "config.yaml").write_text("algo:\n  name: ppo\n  anneal_lr: true\n  total_timesteps: 1000\nseed: 0\n")
  train_py.check_resume(run, raw)
  assert capsys.readouterr().out == ""  # the same length: nothing to say
  train_py.check_resume(run, {**raw, "algo": {**raw["algo"], "total_timesteps": 3000}})
  assert "note: algo.anneal_lr: the learning rate now decays to 0 over algo.total_timesteps=3000, not the 1000" in (
    capsys.readouterr().out)
  from mjx_graphrl import ConfigError
  with pytest.raises(ConfigError, match="algo.anneal_lr: True there, False here"):
    train_py.check_resume(run, {**raw, "algo": {**raw["algo"], "anneal_lr": False}})


def test_seed_from_an_environment_variable_is_an_integer(tmp_path):
  """${oc.env:...} always resolves to a string: a string of digits is a seed (job arrays set seeds so)."""
  import os

  def run(value, run_dir):
    return subprocess.run([sys.executable, str(ROOT / "train.py"), "algo=ppo", "seed=${oc.env:TASK_ID}",
                           f"resume={run_dir}"], capture_output=True, text=True, timeout=60, cwd=ROOT,
                          check=False, env={**os.environ, "TASK_ID": value})

  bad, good = run("abc", tmp_path / "none"), run("3", tmp_path / "none")
  assert bad.returncode == 2 and bad.stderr.strip() == "error: seed must be an integer, got 'abc'"
  # 3 is a seed: the check after it (the run dir to resume) is the one that stops this command.
  assert good.returncode == 2 and "is not a run directory" in good.stderr, good.stderr
  # Resuming such a run: its config.yaml holds the resolved seed as text, '3', which is the seed 3.
  run_dir = tmp_path / "run"
  (run_dir / "checkpoints").mkdir(parents=True)
  job = train("algo=ppo", "--cfg", "job", timeout=60)
  assert job.returncode == 0 and "\nseed: 0\n" in job.stdout, job.stderr
  (run_dir / "config.yaml").write_text(job.stdout.replace("\nseed: 0\n", "\nseed: '3'\n"))
  resumed = run("3", run_dir)
  assert resumed.returncode == 2 and resumed.stderr.startswith("error: resume: no checkpoint under"), resumed.stderr


def test_the_override_check_leaves_sweeps_and_hydra_flags_to_hydra():
  """check_overrides composes in Hydra's RUN mode; a sweep (hydra.mode=MULTIRUN or --multirun) would
  fail there, so it must not be judged."""
  import importlib.util

  spec = importlib.util.spec_from_file_location("train_cli", ROOT / "train.py")
  train_py = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(train_py)
  for argv in (["hydra.mode=MULTIRUN", "seed=1,2"], ["--multirun", "seed=1,2"], ["seed=3", "algo.num_iterations=5"]):
    assert train_py.check_overrides(argv) is None
  with pytest.raises(SystemExit) as e:
    train_py.check_overrides(["seed=1,2"])  # without a sweep mode this is Hydra's error, as one line
  assert e.value.code == 2


def test_a_sweep_writes_only_its_multirun_yaml_under_runs(tmp_path):
  """`-m` once made ./multirun/<date>/<time>/ wherever it ran (a checkout, say); Hydra's record of the
  sweep now goes beside the runs, and nothing else (each job's run_dir is its own)."""
  result = train("-m", "env=consensus", "algo.num_iterations=0", f"run_dir={tmp_path / 'run'}", cwd=tmp_path,
                 timeout=120)
  assert result.returncode != 0 and "num_iterations must be an integer >= 1" in result.stderr, result.stderr
  written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
  assert len(written) == 1 and re.fullmatch(r"runs/multirun-\d{8}-\d{6}/multirun\.yaml", written[0]), written


def test_default_run_dirs_tell_the_ppo_presets_and_imitation_modes_apart(tmp_path, monkeypatch):
  """`algo=ppo_thesis` and `algo.mode=bc` runs get their own default names (not `ppo` / `imitation`);
  in process, with the trainers replaced: the name is all this checks (the CLI tests train for real)."""
  from pathlib import Path

  from hydra import compose, initialize_config_dir
  from omegaconf import OmegaConf

  from mjx_graphrl.algos import imitation_run, ppo_run

  train_py = load_train_py()
  names = []
  monkeypatch.setattr(ppo_run, "run_ppo", lambda run_dir, *a, **k: names.append(Path(run_dir).name) or {})
  monkeypatch.setattr(imitation_run, "run_imitation", lambda run_dir, *a, **k: names.append(Path(run_dir).name) or {})
  monkeypatch.chdir(tmp_path)
  for overrides, preset in ((["algo=ppo_thesis", "policy=gcn"], "ppo_thesis"), (["algo.mode=bc"], "imitation")):
    with initialize_config_dir(config_dir=str(train_py.CONFIG_DIR), version_base=None):
      cfg = compose("config", overrides=overrides)
    train_py.launch(OmegaConf.to_container(cfg, resolve=True), OmegaConf.to_yaml(cfg), preset)
  assert [re.sub(r"-\d{8}-\d{6}$", "", n) for n in names] == ["consensus-gcn-ppo_thesis", "consensus-consensus-bc"]


def load_train_py():
  import importlib.util

  spec = importlib.util.spec_from_file_location("train_cli", ROOT / "train.py")
  train_py = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(train_py)
  return train_py


def test_ctrl_c_in_the_final_evaluation_is_one_line_and_exit_130(tmp_path):
  """SIGINT after training, while the evaluation table is computed (outside the loop's own Ctrl-C
  handling): no traceback, exit 130, and the line names the checkpoint that stays."""
  import signal
  import time

  from conftest import cpu_subprocess_env

  run_dir = tmp_path / "run"
  evaluation = [a for a in TINY if not a.startswith("algo.eval_")]  # the default, long evaluation
  proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *evaluation, f"run_dir={run_dir}"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                          env=cpu_subprocess_env())
  deadline = time.monotonic() + 240
  while not (run_dir / "loss.png").is_file() and proc.poll() is None and time.monotonic() < deadline:
    time.sleep(0.2)  # loss.png is drawn after the last checkpoint, just before the evaluation starts
  time.sleep(0.5)
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=120)
  assert proc.returncode == 130, err[-2000:]
  assert "Traceback" not in err
  assert err.strip().splitlines()[-1] == f"interrupted: the last checkpoint, {run_dir}/checkpoints/4, is kept"
  assert not (run_dir / "eval.md").exists()


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_while_train_py_still_imports_is_one_line_and_exit_130(tmp_path, presses):
  """SIGINT while Python imports Hydra, JAX and orbax (seconds, before main's own Ctrl-C handling): one
  line and exit 130, not a KeyboardInterrupt traceback from inside an import, nor (session 41, 13 of 20
  tries at 0.5 s) a silent SIGSEGV or an ImportError from inside jaxlib's initialization. Three points
  in the imports each; a second press leaves at once, with the same line."""
  import signal
  import time

  from conftest import cpu_subprocess_env

  for i, delay in enumerate((0.3, 0.6, 1.2)):
    proc = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *TINY, f"run_dir={tmp_path / f'run{i}'}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=cpu_subprocess_env())
    time.sleep(delay)
    for _ in range(presses):
      proc.send_signal(signal.SIGINT)
      time.sleep(0.05)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, (delay, proc.returncode, err[-2000:])
    assert err.strip().splitlines()[-1] == "interrupted before training started: nothing was trained"
    assert not (tmp_path / f"run{i}").exists()  # nothing was written


def test_ctrl_c_before_the_first_checkpoint_says_nothing_is_saved(tmp_path, monkeypatch, capsys):
  """In process, with the trainer replaced by a Ctrl-C at its start: the PPO line without a checkpoint,
  and with one (then it says how to resume)."""
  from hydra import compose, initialize_config_dir
  from omegaconf import OmegaConf

  from mjx_graphrl import interrupt
  from mjx_graphrl.algos import ppo_run

  train_py = load_train_py()

  saved = None

  def ctrl_c(run_dir, *args, **kwargs):  # after writing checkpoint `saved`, if any, as a trainer would
    if saved:
      (run_dir / "checkpoints" / str(saved)).mkdir(parents=True)
    raise KeyboardInterrupt

  def exit_code(code):
    raise SystemExit(code)

  monkeypatch.setattr(ppo_run, "run_ppo", ctrl_c)
  monkeypatch.setattr(interrupt, "exit_skipping_teardown", exit_code)
  run_dir = tmp_path / "run"
  with initialize_config_dir(config_dir=str(train_py.CONFIG_DIR), version_base=None):
    cfg = compose("config", overrides=["algo=ppo", "policy=gcn", f"run_dir={run_dir}"])
  for saved in (None, 3):  # noqa: B007 (ctrl_c reads it)
    with pytest.raises(SystemExit) as stop:
      train_py.launch(OmegaConf.to_container(cfg, resolve=True), OmegaConf.to_yaml(cfg), "ppo")
    assert stop.value.code == 130
  lines = capsys.readouterr().err.strip().splitlines()
  assert lines == [f"interrupted before the first checkpoint: nothing to resume in {run_dir}",
                   f"interrupted: the last checkpoint, {run_dir}/checkpoints/3, is kept; add resume={run_dir} "
                   "to the same overrides to continue from it"]
  # imitation does not resume: it says nothing was saved, not that there is nothing to resume
  assert train_py.interrupted_line(tmp_path / "bc", "imitation") == (
    f"interrupted before the first checkpoint: nothing saved in {tmp_path / 'bc'}")


def test_creatures_on_as_many_forced_cpu_devices_as_cores_are_refused_before_they_hang(tmp_path):
  """jaxlib's batched LAPACK can deadlock there (ppo_run.sharding_for), even at 16 creatures per device:
  one line, exit 2."""
  import os

  from conftest import cpu_subprocess_env

  cores = len(os.sched_getaffinity(0))
  env = cpu_subprocess_env()
  env["XLA_FLAGS"] = f"{env['XLA_FLAGS']} --xla_force_host_platform_device_count={max(2, cores)}"
  result = subprocess.run([sys.executable, str(ROOT / "train.py"), "env=legged6", "policy=mlp",
                           f"algo.num_envs={8 * max(2, cores)}", "algo.eval_envs=8", f"run_dir={tmp_path / 'run'}"],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=env, check=False)
  assert result.returncode == 2, result.stderr[-2000:]
  assert result.stderr.strip() == (
    f"error: ppo: {max(2, cores)} CPU devices on {cores} cores can hang in jaxlib's batched LAPACK (MJX's solver); "
    "force fewer devices than cores (--xla_force_host_platform_device_count in XLA_FLAGS), or use GPUs")
