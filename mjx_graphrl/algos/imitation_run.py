"""The impure outer loop of imitation: jitted chunks of iterations, progress bar, metrics.csv, a
checkpoint, Ctrl-C, and the final expert-vs-policy evaluation table and figures."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
from tqdm.auto import tqdm

from mjx_graphrl import checkpoint, plots
from mjx_graphrl.algos.evaluate import consensus_evaluation, format_consensus_table
from mjx_graphrl.algos.imitation import ImitationConfig, make_imitation
from mjx_graphrl.envs import make_env
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.interrupt import StopRequest, compile_ahead, wait_compiled, wait_ready
from mjx_graphrl.logger import CsvLogger, unstack
from mjx_graphrl.policies import SIZE_TIED_POLICIES, make_policy


def check_evaluation(env_name: str, env_overrides: dict, config: ImitationConfig) -> dict:
  """Build each env of the final evaluation (N in eval_sizes x eval_topologies; nothing is traced), so
  that a bad eval_topologies or eval_sizes is a ConfigError before training, not after. Returns the env
  overrides the evaluation keeps (all but num_robots, topology and episode_length)."""
  base_env = {k: v for k, v in env_overrides.items() if k not in ("num_robots", "topology", "episode_length")}
  for n in config.eval_sizes:
    for topology in config.eval_topologies:
      try:
        make_env(env_name, **{**base_env, "num_robots": n, "topology": topology, "episode_length": config.eval_steps})
      except ConfigError as e:  # say which setting made this env: not the env's own num_robots
        raise ConfigError(f"the evaluation (algo.eval_sizes, algo.eval_topologies, algo.eval_steps) at N={n}, "
                          f"topology {topology}: {e}") from None
  return base_env


def run_imitation(run_dir, seed: int, env_name: str, env_overrides: dict, policy_name: str,
                  policy_overrides: dict, config: ImitationConfig) -> dict:
  """Train by imitation, evaluate expert vs policy on every topology and size, write the run dir.

  Writes metrics.csv, checkpoints/<iteration>/, eval.md, eval.csv, consensus.png and loss.png under
  run_dir and returns {"rows": evaluation rows, "metrics": last iteration's metrics, "interrupted":
  stopped short of the last iteration, "stop_requested": Ctrl-C came}. Ctrl-C stops
  after the chunk in flight (or at once while XLA compiles one), saves a checkpoint and still
  evaluates what was learned; before the first chunk there is nothing to save or evaluate (a second
  Ctrl-C aborts).
  """
  run_dir = Path(run_dir)
  run_dir.mkdir(parents=True, exist_ok=True)
  env = make_env(env_name, **env_overrides)
  policy = make_policy(policy_name, env, **policy_overrides)
  init, update, _ = make_imitation(config, env, policy)
  eval_sizes = list(config.eval_sizes)
  if policy_name in SIZE_TIED_POLICIES and eval_sizes != [env.num_robots]:  # its input layer is sized for this N
    print(f"note: mlp reads the flat state of N={env.num_robots} robots, so it is evaluated at N={env.num_robots} "
          f"only, not at N in {eval_sizes} (a graph policy runs on any N)", flush=True)
    eval_sizes = [env.num_robots]
  base_env = check_evaluation(env_name, env_overrides, config)

  def chunk(state, length: int):
    return jax.lax.scan(lambda s, _: update(s), state, None, length=length)

  chunk = jax.jit(chunk, static_argnums=1)
  state = jax.jit(init)(jax.random.PRNGKey(seed))
  logger = CsvLogger(run_dir / "metrics.csv")
  steps_per_iteration = config.num_envs * config.rollout_length
  history, last, t0 = [], {}, time.perf_counter()
  bar = tqdm(total=config.num_iterations, desc=f"imitation ({config.mode}) {policy_name}", unit="it")
  per_chunk = config.iterations_per_chunk
  lengths = {min(per_chunk, config.num_iterations), config.num_iterations % per_chunk} - {0}
  # Compiled on worker threads, so that Ctrl-C is answered while XLA compiles (as in ppo_run).
  pool = ThreadPoolExecutor(max_workers=len(lengths))
  with StopRequest() as stop:
    compiled = {n: compile_ahead(pool, chunk, state, n) for n in lengths}
    try:
      while int(state.iteration) < config.num_iterations and not stop.requested:
        length = min(per_chunk, config.num_iterations - int(state.iteration))
        exe = wait_compiled(compiled[length], stop)
        if exe is None:
          break  # (said below, or by the summary)
        state, metrics = wait_ready(exe(state))  # Ctrl-C answered meanwhile
        rows = unstack(jax.device_get(metrics))
        elapsed = time.perf_counter() - t0
        for row in rows:
          row["env_steps"] = row["iteration"] * steps_per_iteration
          row["wall_s"] = elapsed
        logger.write(rows)
        history += rows
        last = rows[-1]
        bar.update(length)
        bar.set_postfix(loss=f"{last['loss']:.2e}", beta=f"{last['beta']:.2f}",
                        steps_s=f"{last['env_steps'] / elapsed:.3g}")
    finally:
      bar.close()
      pool.shutdown(wait=False, cancel_futures=True)
      if int(state.iteration):
        checkpoint.save(run_dir / "checkpoints", int(state.iteration), state)
  interrupted = stop.requested and int(state.iteration) < config.num_iterations  # short of the last one
  if interrupted and not history:  # stopped before the first chunk: nothing learned, so nothing to evaluate
    print(f"interrupted before the first chunk: nothing trained, nothing evaluated; run dir {run_dir}")
    return {"rows": [], "metrics": {}, "interrupted": interrupted, "stop_requested": True}

  if history:
    plots.plot_metric([r["iteration"] for r in history], [r["loss"] for r in history],
                      run_dir / "loss.png", "imitation loss (MSE to expert)", log=True)
  print(f"evaluating expert vs {policy_name} (trained on N={env.num_robots}) on {len(config.eval_topologies)} "
        f"topologies x N in {eval_sizes} ...", flush=True)
  rows, curves = consensus_evaluation(base_env, policy_name, policy_overrides, state.params,
                                      config.eval_topologies, eval_sizes, config.eval_envs,
                                      config.eval_steps, jax.random.PRNGKey(seed + 1))
  table = format_consensus_table(rows)
  (run_dir / "eval.md").write_text(table + "\n")
  CsvLogger(run_dir / "eval.csv").write(rows)
  plots.plot_consensus_curves(curves, run_dir / "consensus.png",
                              f"{policy_name} ({config.mode}) trained on N={env.num_robots}")
  print(table)
  status = "interrupted" if interrupted else "done"
  print(f"{status}: {int(state.iteration)} iterations, {int(state.iteration) * steps_per_iteration} env steps, "
        f"final loss {last.get('loss', float('nan')):.3e}, skipped updates {int(state.skipped)}, "
        f"{time.perf_counter() - t0:.0f} s; run dir {run_dir}")
  return {"rows": rows, "metrics": last, "interrupted": interrupted, "stop_requested": stop.requested}
