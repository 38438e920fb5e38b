"""The impure outer loop of PPO: jitted chunks of updates between evaluations, progress bar,
metrics.csv and TensorBoard, orbax checkpoints, resume, Ctrl-C (stop after the chunk in flight,
checkpoint, exit cleanly). Multi-host (after `multihost.initialize`): every process runs this loop;
process 0 alone writes metrics, TensorBoard and the progress bar."""

from __future__ import annotations

import itertools
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from mjx_graphrl import checkpoint, multihost
from mjx_graphrl.algos.ppo import PPOConfig, device_sharding, make_train
from mjx_graphrl.envs import env_label, make_env
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.interrupt import StopRequest, compile_ahead, wait_compiled, wait_ready
from mjx_graphrl.logger import CsvLogger, drop_rows_after
from mjx_graphrl.policies import make_policy


def seed_keys(seed: int, num_seeds: int) -> jax.Array:
  """PRNG keys [num_seeds] of seeds seed, seed + 1, ...: a run's init keys, and at seed + 10_000 its
  evaluation keys (the transfer study evaluates with those too)."""
  return jnp.stack([jax.random.PRNGKey(seed + i) for i in range(num_seeds)])


def _eval_boundaries(num_updates: int, num_evals: int) -> list[int]:
  """Update counts after which to evaluate: min(num_evals, num_updates) of them, the chunks between
  of two sizes at most (the longer ones first), so that the jitted chunk compiles at most twice (a run
  resumed from a checkpoint between two bounds adds the length up to the next)."""
  evals = min(num_evals, num_updates)
  size, longer = divmod(num_updates, evals)
  return list(itertools.accumulate([size + 1] * longer + [size] * (evals - longer)))


# jaxlib 0.10.2's batched LAPACK kernels (MJX's solver factors each env's matrix with one) split a
# batch over XLA's CPU thread pool, one thread per core, and wait for the parts: when every thread
# already runs a device's program (forced CPU devices >= cores), nobody may be left to run the parts,
# and the run hangs. Seen on 2 devices and 2 cores with 32 and with 16 creatures per device.
def forced_cpu_devices_can_hang(devices: int) -> tuple[bool, int]:
  """(whether `devices` CPU devices on this host can hang a MuJoCo env, the host's core count)."""
  cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()  # (macOS: no affinity)
  return 1 < devices and cores <= devices, cores


def sharding_for(config: PPOConfig, env=None):
  """The env sharding over all devices for this config (None on one device); ConfigError where the
  batch does not split over the devices, several seeds meet several devices, or `env` (a MuJoCo
  creature) could hang on forced CPU devices (above)."""
  if config.num_seeds > 1 and jax.device_count() > 1:
    raise ConfigError("ppo: num_seeds > 1 runs on one device; use num_seeds=1 to shard envs over devices")
  devices = jax.local_device_count()
  can_hang, cores = forced_cpu_devices_can_hang(devices)
  if can_hang and jax.default_backend() == "cpu" and _runs_mujoco(env):
    raise ConfigError(
      f"ppo: {devices} CPU devices on {cores} cores can hang in jaxlib's batched LAPACK (MJX's solver); force "
      "fewer devices than cores (--xla_force_host_platform_device_count in XLA_FLAGS), or use GPUs")
  return device_sharding(config.num_envs) if config.num_seeds == 1 else None


def _runs_mujoco(env) -> bool:
  from mjx_graphrl.envs.brax_adapter import BraxEnv

  return hasattr(env, "mj_model") or isinstance(env, BraxEnv)


# How a run's settings are spelled where it was started: train.py's Hydra overrides, or the studies' flags.
SPELLINGS = {
  "train": {"total_timesteps": "algo.total_timesteps={:,}", "num_evals": "algo.num_evals={}",
            "cpu_try": "algo.num_envs=16 algo.num_minibatches=4 algo.total_timesteps=2560"},
  "study": {"total_timesteps": "--timesteps {:,}", "num_evals": "--ppo-set num_evals={}",
            "cpu_try": "--scale small"},
}


def start_notes(config: PPOConfig, env_name: str, resumed: bool, backend: str, cli: str = "train") -> list[str]:
  """The notes a run prints before training: more evaluations asked for than updates, its step budget
  rounded to whole updates, a long MJX run on a CPU. Each setting is spelled as the command `cli` takes
  it ("train": train.py's Hydra overrides, "study": the studies' flags)."""
  say, notes = SPELLINGS[cli], []
  total = config.num_updates * config.steps_per_update
  if config.num_evals > config.num_updates:
    notes.append(f"note: {say['num_evals'].format(config.num_evals)} is more than the run's {config.num_updates} "
                 "updates: evaluating after each update")
  if total != config.total_timesteps and not resumed:
    notes.append(f"note: {say['total_timesteps'].format(config.total_timesteps)} is {config.num_updates} whole "
                 f"updates of {config.steps_per_update:,} env steps (num_envs x unroll_length x num_unrolls): "
                 f"{total:,}")
  if backend == "cpu" and env_name != "consensus" and total * config.num_seeds >= 1_000_000:
    notes.append(f"note: {total * config.num_seeds:,} env steps of MJX on a CPU will take hours (MJX alone steps "
                 "legged18 at ~2.4K env-steps/s on a 2-core CPU, docs/benchmarks.md); a CPU-sized try: "
                 f"{say['cpu_try']}")
  return notes


def run_ppo(run_dir, seed: int, env_name: str, env_overrides: dict, policy_name: str, policy_overrides: dict,
            config: PPOConfig, resume: str | None = None, tensorboard: bool = True, cli: str = "train") -> dict:
  """Train with PPO; writes metrics.csv, returns.png (its learning curve), tb/, checkpoints/<update>/
  (the whole training state, two kept), policy/<update>/ (params and observation statistics alone, the
  newest kept: what rendering and zero-shot transfer read) and returns the last metrics.

  Metrics are the mean over seeds (per-seed returns are in metrics.csv as eval_return_seed<i>), with
  "interrupted" (Ctrl-C stopped the run short of its last update) and "stop_requested" (Ctrl-C came,
  also where it came during the last chunk and the run is whole) beside them.
  resume: a run dir whose latest checkpoint to continue from (its metrics.csv is appended to).
  cli: "train" or "study", how the notes printed before training name the run's settings.
  """
  run_dir = Path(run_dir)
  run_dir.mkdir(parents=True, exist_ok=True)
  env = make_env(env_name, **env_overrides)
  label = env_label(env_name, env_overrides)  # legged6-num_legs=12 where an override changed the creature
  policy = make_policy(policy_name, env, **policy_overrides)
  fns = make_train(config, env, policy, sharding_for(config, env))
  init = jax.jit(jax.vmap(fns.init))
  chunk = jax.jit(lambda s, n: jax.lax.scan(lambda c, _: jax.vmap(fns.update)(c), s, None, length=n),
                  static_argnums=1)
  evaluate = jax.jit(jax.vmap(fns.evaluate))
  state = init(multihost.to_global(seed_keys(seed, config.num_seeds)))
  main = multihost.is_main()

  ckpt_dir = run_dir / "checkpoints"
  if resume:
    path = checkpoint.latest(Path(resume) / "checkpoints")
    if path is None:
      raise ConfigError(f"resume: no checkpoint under {Path(resume) / 'checkpoints'}")
    state = multihost.to_global_like(checkpoint.restore(path, state), state)
  done_updates = int(multihost.to_host(state.update)[0])
  if resume and main:  # rows a killed run logged after its last checkpoint are trained again: drop them
    drop_rows_after(run_dir / "metrics.csv", "update", done_updates)
  csv = CsvLogger(run_dir / "metrics.csv", append=resume is not None) if main else None
  if resume and done_updates >= config.num_updates:  # nothing left: say so, not a summary of no training
    if main:
      print(f"nothing to train: {resume} already ran {done_updates} of the {config.num_updates} updates "
            f"({config.num_updates * config.steps_per_update:,} env steps) that algo.total_timesteps="
            f"{config.total_timesteps} asks for; give a larger algo.total_timesteps to continue it", flush=True)
    return {"interrupted": False, "stop_requested": False, "wall_s": 0.0, "updates": done_updates}
  writer = None
  if tensorboard and main:
    from tensorboardX import SummaryWriter
    writer = SummaryWriter(str(run_dir / "tb"))

  steps_per_update = config.steps_per_update
  eval_keys = multihost.to_global(seed_keys(seed + 10_000, config.num_seeds))
  if resume and main:
    print(f"resumed from {path} (update {done_updates})", flush=True)
  total = config.num_updates * steps_per_update
  if main:
    for note in start_notes(config, env_name, resume is not None, jax.default_backend(), cli):
      print(note, flush=True)
  bounds = [b for b in _eval_boundaries(config.num_updates, config.num_evals) if b > done_updates]
  bar = tqdm(total=total, initial=done_updates * steps_per_update,
             unit="step", unit_scale=True, desc=f"ppo {label} {policy_name}", disable=not main)
  t0, last, rate = time.perf_counter(), {}, float("nan")
  sizes = sorted({b - a for a, b in zip([done_updates, *bounds[:-1]], bounds)})
  # Not `with pool`: its exit would wait for compiles still running when Ctrl-C stops the loop.
  pool = ThreadPoolExecutor(max_workers=1 + len(sizes))
  with StopRequest() as stop:
    chunk_exe = {n: compile_ahead(pool, chunk, state, n) for n in sizes}
    eval_exe = compile_ahead(pool, evaluate, state, eval_keys)
    try:
      for bound in bounds:
        future = chunk_exe[bound - done_updates]
        compiling = not future.done()
        if compiling:
          bar.set_postfix_str("XLA compiling", refresh=True)  # the first compile may take minutes: say so
        # One process alone may stop before a chunk; processes of a multi-host run stop together, after one.
        exe = wait_compiled(future, stop if jax.process_count() == 1 else None)
        if exe is None:
          tqdm.write(f"interrupted while XLA compiled the chunk after update {done_updates}: nothing of it ran"
                     + (f"; the last checkpoint is update {done_updates}" if done_updates else ""))
          break
        if compiling or not last:
          bar.set_postfix_str("training", refresh=True)
        # The rate is training's alone (as Brax's): neither the wait for XLA nor the evaluation after it.
        t_train = time.perf_counter()
        state, metrics = wait_ready(exe(state))  # Ctrl-C answered meanwhile
        chunk_s = time.perf_counter() - t_train
        evaluate_exe = eval_exe.result()  # (after the first chunk its compile may still run: not timed)
        t_eval = time.perf_counter()
        ev = multihost.to_host(wait_ready(evaluate_exe(state, eval_keys)))
        eval_s = time.perf_counter() - t_eval
        metrics = multihost.to_host(metrics)
        rate = (bound - done_updates) * steps_per_update * config.num_seeds / chunk_s
        done_updates = bound
        last = _log_chunk(csv, writer, metrics, ev, done_updates, steps_per_update,
                          {"env_steps_per_s": rate, "chunk_s": chunk_s, "eval_s": eval_s,
                           "wall_s": time.perf_counter() - t0})
        checkpoint.save(ckpt_dir, done_updates, state, keep=2)
        save_policy(run_dir, done_updates, state)
        bar.update(int(metrics["update"].shape[0]) * steps_per_update)
        bar.set_postfix(steps_s=f"{rate:.3g}", eval_return=f"{last['eval_return']:.4g}")
        if multihost.any_process(stop.requested):
          stop.requested = True
          if main and done_updates < config.num_updates:
            tqdm.write(f"interrupted: saved a checkpoint at update {done_updates}")  # above the bar, not on it
          elif main:  # the chunk Ctrl-C waited for was the last: the run is whole, not cut short
            tqdm.write(f"Ctrl-C came during the last chunk: the run finished all {done_updates} updates")
          break
    finally:
      bar.close()
      pool.shutdown(wait=False, cancel_futures=True)
      if writer:
        writer.close()
  # `interrupted`: the run stopped short of its last update; `stop_requested`: Ctrl-C came (also during
  # the last chunk, after which the run is whole), so that the caller stops too.
  interrupted = stop.requested and done_updates < config.num_updates
  flags = {"interrupted": interrupted, "stop_requested": stop.requested}
  if not main:  # the other processes of a multi-host run: process 0 reports
    return {**last, **flags}
  wall = time.perf_counter() - t0
  if (run_dir / "metrics.csv").is_file():  # this run dir's rows: the whole run where it was resumed in place
    from mjx_graphrl import plots

    try:
      plots.plot_learning_curve(run_dir / "metrics.csv", run_dir / "returns.png", f"{label} {policy_name} (PPO)")
    except Exception as e:  # all else is written by now: a figure not drawn must not fail the run
      print(f"note: returns.png not written: {type(e).__name__}: {e}", flush=True)
  status = "interrupted" if interrupted else "done"
  ret = last.get("eval_return", float("nan"))
  print(f"{status}: {label} {policy_name}, {done_updates * steps_per_update:,} env steps x {config.num_seeds} "
        f"seed(s) on {jax.device_count()} device(s), eval return {ret:.4g},"
        f" last chunk {rate:,.0f} env-steps/s, wall {wall:.0f} s; run dir {run_dir}")
  return {**last, **flags, "wall_s": wall}


def save_policy(run_dir: str | Path, update: int, state) -> Path:
  """A PPO state's params and obs_stats (every seed) into run_dir/policy/<update>/, the newest kept.
  It is a few MiB where the whole state, env batch and optimizer included, may be a hundred or more,
  so it can be copied where the checkpoints cannot (the GPU job brings back 16 MiB a file)."""
  return checkpoint.save(Path(run_dir) / "policy", update, {"params": state.params, "obs_stats": state.obs_stats},
                         keep=1)


def latest_policy(run_dir: str | Path) -> Path | None:
  """The newest saved policy of a PPO run: run_dir/policy/<update>, or run_dir/checkpoints/<update>
  where that is newer (runs from before policy/ was written have only checkpoints). None if neither."""
  found = [p for p in (checkpoint.latest(Path(run_dir) / "policy"), checkpoint.latest(Path(run_dir) / "checkpoints"))
           if p is not None]
  return max(found, key=lambda p: (int(p.name), p.parent.name == "policy")) if found else None


def load_policy(path: str | Path, config: PPOConfig, env, policy):
  """(params, obs_stats) of every seed [S, ...] from a path `latest_policy` gave, read into the
  structure of make_train(config, env, policy)'s vmapped state (built from shapes only, eval_shape)."""
  path = Path(path)
  init = make_train(config, env, policy).init
  like = jax.eval_shape(jax.vmap(init), seed_keys(0, config.num_seeds))
  if path.parent.name == "policy":
    saved = checkpoint.restore(path, {"params": like.params, "obs_stats": like.obs_stats})
    return saved["params"], saved["obs_stats"]
  state = checkpoint.restore(path, like)
  return state.params, state.obs_stats


def _log_chunk(csv, writer, metrics, ev, done_updates, steps_per_update, timing: dict) -> dict:
  """metrics [U, S] per update of this chunk (seeds S) and eval [S]: one CSV row per update (seed
  means) with the evaluation and `timing` (env_steps_per_s and chunk_s of the jitted chunk alone, eval_s
  of its evaluation, wall_s since the loop began) on the chunk's last row. Returns that last row."""
  num = metrics["update"].shape[0]
  rows = []
  for i in range(num):
    row = {"update": int(metrics["update"][i, 0]), "env_steps": int(metrics["update"][i, 0]) * steps_per_update}
    for k, v in metrics.items():
      if k != "update":
        row[k] = float(np.nanmean(v[i])) if np.isfinite(v[i]).any() else float("nan")
    row.update({"eval_return": float("nan"), **{k: float("nan") for k in timing}})
    rows.append(row)
  rows[-1].update({"eval_return": float(np.mean(ev["eval_return"])), "eval_length": float(np.mean(ev["eval_length"])),
                   **timing})
  for s, r in enumerate(np.atleast_1d(ev["eval_return"])):
    rows[-1][f"eval_return_seed{s}"] = float(r)
  if csv:  # process 0 only
    csv.write(rows)
  if writer:
    for row in rows:
      for k, v in row.items():
        if k not in ("update", "env_steps") and np.isfinite(v):
          writer.add_scalar(k, v, row["env_steps"])
  return rows[-1]
