"""`python -m mjx_graphrl.benchmarks ppo`: training throughput and reward, side by side on one card.

Parts (choose with --parts):
  brax     our PPO + MLP on Brax's ant (mjx) vs Brax's own PPO trainer, Brax's notebook settings
           (4096 envs, batch 2048, 32 minibatches, unroll 5, 4 updates per batch, discount 0.97,
           lr 3e-4, entropy 1e-2, reward scaling 10), --ant-steps env steps each, rounded up as Brax
           rounds them, to whole updates in each of --chunks epochs, so that the two train as many
           steps, both networks' matmuls at --ant-precision, the physics at JAX's default on both
           sides (rows: ours alone, "ppo_ant_ours", as soon as it is measured; then both,
           "ppo_vs_brax_ant"). Rows without a "precision" key ran ours in float32 and Brax's
           networks at JAX's default.
  policies legged18 with mlp, recgcn and gcn (--policies picks; one recgcn run per --recgcn-precisions):
           training env-steps/s and the ratio to raw stepping of the same env and batch; each run is
           seed 001's whole budget (10M steps), timed with compile (train wall: through the last
           chunk; wall: with the final evaluation too).
  seeds    1 vs 16 vmapped seeds: aggregate env-steps/s.
  breakdown where a legged18 update's time goes, per --policies run: the steady time of one update at
           the policies part's settings (E = 4 epochs) and at E = 1 gives the rollout (physics, policy
           forward, GAE) and the learner's time per epoch: T(E) = rollout + E * epoch.
--policy-set KEY=VALUE overrides the legged18 policies' settings (parts policies and breakdown; every
policy of --policies must have the option), e.g. `--policies recgcn --policy-set separate_critic=false`
to time recgcn with one tower (precision is --recgcn-precisions'); --ppo-set KEY=VALUE their PPO
settings, e.g. `--ppo-set num_minibatches=8` (4x larger minibatches: does the learner's time follow
its FLOPs, or the number of steps?).
Steady rates exclude the first `--warmup-chunks` chunks (GPUs here run the first tens of jitted calls
after compilation far slower); wall times include everything, compile too.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp

from mjx_graphrl.algos.ppo import PPOConfig, make_train
from mjx_graphrl.benchmarks.common import format_table, machine_info, time_steady, write_jsonl
from mjx_graphrl.config import build_config, parse_assignments
from mjx_graphrl.envs import make_env
from mjx_graphrl.errors import ArgumentParser, ConfigError, positive_int, writable_file
from mjx_graphrl.interrupt import compile_ahead
from mjx_graphrl.policies import PRECISIONS, make_policy

BRAX_SETTINGS = {"num_envs": 4096, "unroll_length": 5, "num_unrolls": 16, "num_minibatches": 32, "update_epochs": 4,
                 "gamma": 0.97, "learning_rate": 3e-4, "ent_coef": 1e-2, "reward_scaling": 10.0,
                 "gae_lambda": 0.95, "clip_eps": 0.3, "max_grad_norm": 1e9, "distribution": "tanh_normal"}


def train_timed(config: PPOConfig, env, policy, chunks: int, warmup_chunks: int, seed: int = 0) -> dict:
  """Run config.num_updates updates in `chunks` jitted chunks (vmapped over config.num_seeds).
  Returns the wall time with compile (`train_wall_s` through the last chunk, `wall_s` with the final
  evaluation too), each chunk's seconds, steady env-steps/s after the warm-up chunks (all seeds), and
  the final eval return (mean over seeds)."""
  t0 = time.perf_counter()
  fns = make_train(config, env, policy)
  keys = jnp.stack([jax.random.PRNGKey(seed + i) for i in range(config.num_seeds)])
  state = jax.jit(jax.vmap(fns.init))(keys)
  per_chunk = max(1, config.num_updates // chunks)
  chunk = jax.jit(lambda s: jax.lax.scan(lambda c, _: jax.vmap(fns.update)(c), s, None, length=per_chunk))
  times = []
  with ThreadPoolExecutor(2) as pool:  # as train.py: the evaluation compiles while training runs
    chunk_exe = compile_ahead(pool, chunk, state)
    eval_exe = compile_ahead(pool, jax.jit(jax.vmap(fns.evaluate)), state, keys)
    n = config.num_updates // per_chunk
    for i in range(n):
      t = time.perf_counter()
      state, metrics = chunk_exe.result()(state)
      jax.block_until_ready(metrics)
      times.append(time.perf_counter() - t)
      # a progress line per chunk, so a run cut off by a device time limit still shows its rate
      print(f"  chunk {i + 1}/{n}: {times[-1]:.2f} s (at {time.perf_counter() - t0:.1f} s)", file=sys.stderr,
            flush=True)
    train_wall = time.perf_counter() - t0
    print(f"  final evaluation ({config.eval_envs} episodes per seed)", file=sys.stderr, flush=True)
    ev = jax.device_get(eval_exe.result()(state, keys))
  wall = time.perf_counter() - t0
  steps = per_chunk * config.steps_per_update * config.num_seeds
  steady = times[warmup_chunks:]  # none left (main refuses such budgets): NaN, not the compile chunk's rate
  return {"wall_s": wall, "train_wall_s": train_wall, "compile_and_first_chunk_s": times[0], "chunk_s": times,
          "steady_steps_per_s": steps * len(steady) / sum(steady) if steady else float("nan"),
          "env_steps": len(times) * per_chunk * config.steps_per_update,
          "reward": float(ev["eval_return"].mean())}


def num_chunks(config: PPOConfig, chunks: int) -> int:
  """How many jitted chunks train_timed runs (config.num_updates // its updates per chunk)."""
  return config.num_updates // max(1, config.num_updates // chunks)


def raw_steps_per_s(env, num_envs: int, steps: int = 20) -> float:
  """Steady random-action stepping rate of the same env, with auto-reset as training steps it (the
  envs benchmark's stepper and warm-up)."""
  from mjx_graphrl.benchmarks.envs import make_stepper
  from mjx_graphrl.envs.wrappers import AutoReset

  init, call = make_stepper(AutoReset(env), num_envs, steps)
  timing = time_steady(call, init(jax.random.PRNGKey(0)), max_warmup_calls=150, timed_calls=20)
  return num_envs * steps / timing["per_call_s"]


def brax_steady_sps(progress: list[dict], warmup_epochs: int) -> float:
  """Mean of Brax's own `training/sps` (training only, evaluations excluded, as ours) over its training
  epochs after the first `warmup_epochs`, as `train_timed` leaves out its first chunks. `progress`:
  the metrics dicts Brax passed to progress_fn, in order; the first (the evaluation before any
  training) has no `training/sps`, and the first epoch's includes Brax's compile."""
  sps = [float(m["training/sps"]) for m in progress if "training/sps" in m][warmup_epochs:]
  return sum(sps) / len(sps) if sps else float("nan")


def brax_budget(num_timesteps: int, epochs: int, steps_per_update: int) -> int:
  """The env steps Brax's PPO trainer runs when asked for num_timesteps in `epochs` training epochs
  (num_evals - 1): each epoch gets ceil(num_timesteps / (epochs * steps_per_update)) updates. Ours,
  given this budget and `epochs` chunks, trains the same updates; given num_timesteps it would round
  down (to 90 updates of 327,680 for 30M in 10 chunks, against Brax's 100)."""
  return epochs * -(-num_timesteps // (epochs * steps_per_update)) * steps_per_update


def brax_batch_size(num_envs: int) -> int:
  """Brax's batch_size (sequences per minibatch) for ours' update at num_envs: num_envs x num_unrolls
  sequences of unroll_length steps in num_minibatches minibatches (2048 at 4096 envs)."""
  return num_envs * BRAX_SETTINGS["num_unrolls"] // BRAX_SETTINGS["num_minibatches"]


def brax_baseline(num_timesteps: int, num_evals: int, num_envs: int, warmup_epochs: int,
                  hidden: tuple[int, ...], precision: str = "float32") -> dict:
  """Brax's PPO trainer on its ant with the same settings and the same networks as ours (policy and
  value MLPs of `hidden`, swish, their matmuls at `precision`, a key of PRECISIONS, as ours'
  policy.precision), deterministic evaluation as ours. Steady rate: see `brax_steady_sps`;
  wall with compile. Brax trains num_evals - 1 epochs (an evaluation before the first)."""
  from brax import envs as brax_envs
  from brax.training.agents.ppo import networks as brax_networks
  from brax.training.agents.ppo import train as brax_ppo

  from mjx_graphrl.envs.legged import ensure_brax_compat
  ensure_brax_compat()
  b, stamps = BRAX_SETTINGS, []  # the settings ours trains with, so that the two cannot drift apart
  value = PRECISIONS[precision]

  def at_precision(net):  # Brax's networks set no precision: apply them at ours' (as with_precision applies ours)
    def apply(*a, **k):
      with jax.default_matmul_precision(value):
        return net.apply(*a, **k)
    return dataclasses.replace(net, apply=apply)

  def factory(*a, **k):  # only the networks: the physics keeps JAX's default on both sides
    nets = brax_networks.make_ppo_networks(*a, policy_hidden_layer_sizes=hidden, value_hidden_layer_sizes=hidden,
                                           activation=jax.nn.swish, **k)
    return nets.replace(policy_network=at_precision(nets.policy_network),
                        value_network=at_precision(nets.value_network))

  t0 = time.perf_counter()
  brax_ppo.train(
    environment=brax_envs.get_environment("ant", backend="mjx"), num_timesteps=num_timesteps,
    num_evals=num_evals, reward_scaling=b["reward_scaling"], episode_length=1000, normalize_observations=True,
    action_repeat=1, unroll_length=b["unroll_length"], num_minibatches=b["num_minibatches"],
    num_updates_per_batch=b["update_epochs"], discounting=b["gamma"], learning_rate=b["learning_rate"],
    entropy_cost=b["ent_coef"], num_envs=num_envs, batch_size=brax_batch_size(num_envs), seed=0,
    network_factory=factory,
    deterministic_eval=True,
    progress_fn=lambda step, m: stamps.append((step, time.perf_counter(), dict(m))))
  wall = time.perf_counter() - t0
  return {"wall_s": wall, "steady_steps_per_s": brax_steady_sps([m for _, _, m in stamps], warmup_epochs),
          "reward": float(stamps[-1][2]["eval/episode_reward"]), "env_steps": int(stamps[-1][0]),
          "first_eval_s": stamps[0][1] - t0,
          # all num_evals evaluations, one after another (the first's compile in it): Brax's own clock
          "eval_s": float(stamps[-1][2].get("eval/walltime", float("nan")))}


def legged_config(num_envs: int, total_timesteps: int, **overrides) -> PPOConfig:
  """The legged18 runs' PPO settings (the `algo=ppo` preset's shape), then `overrides` (--ppo-set)."""
  base = {"num_envs": num_envs, "total_timesteps": total_timesteps, "unroll_length": 5, "num_unrolls": 16,
          "num_minibatches": 32, "update_epochs": 4, "reward_scaling": 10.0}
  return build_config(PPOConfig, {**base, **overrides}, "--ppo-set ppo")


def update_breakdown(config: PPOConfig, env, policy, timed_calls: int = 3, **warmup) -> dict:
  """Steady seconds of one PPO update at config.update_epochs = E (>= 2) and at 1 epoch, and what they
  imply, since they differ only in the learner's epochs: epoch_s = (T(E) - T(1)) / (E - 1) and
  rollout_s = T(1) - epoch_s (physics, policy forward and GAE). `warmup`: time_steady's window,
  min_warmup_calls and max_warmup_calls, for updates far shorter than legged18's (the ant's)."""
  # Legged18 updates take seconds: by default warm up in windows of 2 calls (the slow start is over
  # within a few).
  warmup = {"window": 2, "min_warmup_calls": 2, "max_warmup_calls": 8, **warmup}
  epochs = config.update_epochs
  if epochs < 2:
    raise ValueError(f"update_breakdown: needs update_epochs >= 2 to tell the rollout from the learner, got {epochs}")
  per_update, converged = {}, True
  for e in (epochs, 1):
    fns = make_train(dataclasses.replace(config, update_epochs=e), env, policy)
    update = jax.jit(lambda s, fns=fns: fns.update(s)[0])
    t = time_steady(update, jax.jit(fns.init)(jax.random.PRNGKey(0)), timed_calls=timed_calls, **warmup)
    per_update[e], converged = t["per_call_s"], converged and t["warmup_converged"]
    print(f"  {policy.name} update at {e} epoch(s): {t['per_call_s']:.3f} s steady", file=sys.stderr, flush=True)
  epoch_s = (per_update[epochs] - per_update[1]) / (epochs - 1)
  return {"update_s": per_update[epochs], "update_one_epoch_s": per_update[1], "epochs": epochs,
          "rollout_s": per_update[1] - epoch_s, "epoch_s": epoch_s,
          "sgd_step_ms": 1e3 * epoch_s / config.num_minibatches, "learner_share": epochs * epoch_s / per_update[epochs],
          "steps_per_update": config.steps_per_update,
          "steady_steps_per_s": config.steps_per_update / per_update[epochs], "warmup_converged": converged}


def main(argv: list[str]) -> int:
  parser = ArgumentParser(prog="python -m mjx_graphrl.benchmarks ppo", description=__doc__)
  parser.add_argument("--parts", nargs="+", default=["brax", "policies", "seeds"],
                      choices=["brax", "policies", "seeds", "breakdown"])
  parser.add_argument("--ant-steps", type=positive_int, default=30_000_000,
                      help="part brax: env steps of each trainer, rounded up as Brax does (see above)")
  parser.add_argument("--ant-precision", default="float32", choices=list(PRECISIONS),
                      help="part brax: the matmul precision of both trainers' networks (default: %(default)s)")
  parser.add_argument("--legged-steps", type=positive_int, default=10_000_000,
                      help="env steps of each legged18 run of the policies part (default: %(default)s)")
  parser.add_argument("--num-envs", type=positive_int, default=4096,
                      help="envs of parts brax, policies and breakdown (default: %(default)s)")
  parser.add_argument("--chunks", type=positive_int, default=10, help="jitted chunks of each training run")
  parser.add_argument("--warmup-chunks", type=int, default=2, help="chunks left out of the steady rate (< --chunks)")
  parser.add_argument("--policies", nargs="+", default=["mlp", "recgcn", "gcn"], choices=["mlp", "recgcn", "gcn"],
                      help="parts policies and breakdown: which legged18 runs, in this order (vs mlp needs mlp first)")
  parser.add_argument("--recgcn-precisions", nargs="+", default=["float32"], choices=list(PRECISIONS),
                      help="parts policies and breakdown: one recgcn run per policy.precision")
  parser.add_argument("--policy-set", nargs="+", default=[], metavar="KEY=VALUE",
                      help="legged18 policy settings (parts policies and breakdown), e.g. with --policies recgcn: "
                           "separate_critic=false")
  parser.add_argument("--ppo-set", nargs="+", default=[], metavar="KEY=VALUE",
                      help="legged18 PPO settings (parts policies and breakdown), e.g. num_minibatches=8")
  parser.add_argument("--seed-counts", type=positive_int, nargs="+", default=[1, 16], help="default: 1 16")
  parser.add_argument("--seed-envs", type=positive_int, default=512, help="envs per seed in the seeds part")
  parser.add_argument("--seed-updates", type=positive_int, default=20,
                      help="PPO updates per run in the seeds part (in 4 jitted chunks, the first one warm-up)")
  parser.add_argument("--out", type=writable_file, default=None, help="append JSON lines here")
  args = parser.parse_args(argv)
  n_env = args.num_envs
  if {"brax", "policies"} & set(args.parts) and not 0 <= args.warmup_chunks < args.chunks:  # (seeds: 4 and 1)
    parser.error(f"--warmup-chunks must be in 0..--chunks - 1 ({args.chunks - 1}), got {args.warmup_chunks}")
  if "brax" in args.parts and (n_env * BRAX_SETTINGS["num_unrolls"]) % BRAX_SETTINGS["num_minibatches"]:
    parser.error(f"--parts brax: --num-envs x {BRAX_SETTINGS['num_unrolls']} sequences must split into "
                 f"{BRAX_SETTINGS['num_minibatches']} minibatches (Brax's batch_size), got --num-envs {n_env}")
  # The legged18 runs of parts policies and breakdown; the default order puts gcn last: on a short device
  # lease, the targets' pair (mlp, recgcn) comes first.
  runs = [(name, p) for name in args.policies for p in (args.recgcn_precisions if name == "recgcn" else ["float32"])]
  legged18 = make_env("legged18") if {"policies", "breakdown"} & set(args.parts) else None
  try:  # a bad --policy-set, --ppo-set or budget fails here, before anything compiles
    policy_set = parse_assignments(args.policy_set, "--policy-set")
    if "precision" in policy_set:  # the runs set it (recgcn's from --recgcn-precisions): not a TypeError later
      raise ConfigError("--policy-set: precision is set by --recgcn-precisions (recgcn; the others run in float32)")
    ppo_set = parse_assignments(args.ppo_set, "--ppo-set")
    for key, flag in (("num_envs", "--num-envs"), ("total_timesteps", "--legged-steps")):
      if key in ppo_set:
        raise ConfigError(f"--ppo-set: set {key} with {flag}")
    legged_policies = [make_policy(name, legged18, precision=p, **policy_set) for name, p in runs] if legged18 else []
    legged_cfg = legged_config(n_env, args.legged_steps, **ppo_set) if legged18 else None
    if "breakdown" in args.parts and legged_cfg.update_epochs < 2:
      raise ConfigError(f"--parts breakdown needs update_epochs >= 2 (it times E epochs against 1), got "
                        f"{legged_cfg.update_epochs}")
    seed_cfgs = [PPOConfig(num_envs=args.seed_envs, num_seeds=seeds, unroll_length=5, num_unrolls=16,
                           num_minibatches=8, update_epochs=4,
                           total_timesteps=args.seed_envs * 80 * args.seed_updates)
                 for seeds in sorted(args.seed_counts)] if "seeds" in args.parts else []  # 1 seed, the baseline, first
    # Each timed run needs a chunk after its warm-up ones, or its "steady" rate would be the compile's.
    budgets = [("--legged-steps", legged_cfg, args.chunks, args.warmup_chunks)] if "policies" in args.parts else []
    budgets += [("--seed-updates", c, 4, 1) for c in seed_cfgs[:1]]
    ant_cfg = None
    if "brax" in args.parts:  # Brax's rounded-up budget, for both trainers
      per_update = n_env * BRAX_SETTINGS["unroll_length"] * BRAX_SETTINGS["num_unrolls"]
      ant_cfg = PPOConfig(**{**BRAX_SETTINGS, "num_envs": n_env}, eval_envs=128,
                          total_timesteps=brax_budget(args.ant_steps, args.chunks, per_update))
    for flag, c, chunks, warmup in budgets:
      if num_chunks(c, chunks) <= warmup:
        raise ConfigError(f"{flag}: {c.num_updates} update(s) make {num_chunks(c, chunks)} chunk(s), none after the "
                          f"{warmup} warm-up one(s): give a larger budget")
    if not {"policies", "breakdown"} & set(args.parts) and (args.policy_set or args.ppo_set):
      raise ConfigError("--policy-set and --ppo-set set the legged18 runs of parts policies and breakdown; "
                        f"--parts {' '.join(args.parts)} has none")
  except ConfigError as e:
    parser.error(str(e))
  info, rows = machine_info(), []

  if "brax" in args.parts:
    ant = make_env("ant")
    hidden = (256, 256)
    ours_policy = make_policy("mlp", ant, hidden_sizes=hidden, activation="swish", precision=args.ant_precision)
    precision = ours_policy.precision  # float32 on a CPU, whatever was asked (as Brax's gets below)
    ours = train_timed(ant_cfg, ant, ours_policy, args.chunks, args.warmup_chunks)
    # Printed and written now, so that a run cut off during Brax's training (a device lease ending)
    # still keeps ours; the side-by-side row follows once Brax's is measured.
    print(f"ours on the ant: {ours['steady_steps_per_s']:.3e} env-steps/s steady, reward {ours['reward']:.4g}, "
          f"wall {ours['wall_s']:.0f} s; now Brax's trainer", file=sys.stderr, flush=True)
    write_jsonl([{"benchmark": "ppo_ant_ours", "num_envs": n_env, "precision": precision, **ours, **info}], args.out)
    brax = brax_baseline(ant_cfg.total_timesteps, args.chunks + 1, n_env, args.warmup_chunks,
                         hidden, precision)  # as many epochs as chunks
    rows.append({"benchmark": "ppo_vs_brax_ant", "num_envs": n_env, "precision": precision,
                 "ours_steps_per_s": ours["steady_steps_per_s"],
                 "brax_steps_per_s": brax["steady_steps_per_s"], "ours_reward": ours["reward"],
                 "brax_reward": brax["reward"], "ours_wall_s": ours["wall_s"], "brax_wall_s": brax["wall_s"],
                 "ours_env_steps": ours["env_steps"], "brax_env_steps": brax["env_steps"],
                 "throughput_ratio": ours["steady_steps_per_s"] / brax["steady_steps_per_s"],
                 # Brax evaluates num_evals times, ours once: the walls also without their evaluations
                 "ours_eval_s": ours["wall_s"] - ours["train_wall_s"], "brax_eval_s": brax["eval_s"],
                 "wall_ratio_without_evals": ours["train_wall_s"] / (brax["wall_s"] - brax["eval_s"]),
                 **info})
    write_jsonl(rows[-1:], args.out)

  if "policies" in args.parts:
    raw = raw_steps_per_s(legged18, n_env)
    print(f"legged18 raw stepping: {raw:.3e} env-steps/s", file=sys.stderr, flush=True)
    base = None
    for (name, _), policy in zip(runs, legged_policies):
      print(f"legged18 {name} ({policy.precision}):", file=sys.stderr, flush=True)
      r = train_timed(legged_cfg, legged18, policy, args.chunks, args.warmup_chunks)
      if name == "mlp" and base is None:
        base = r["steady_steps_per_s"]
      rows.append({"benchmark": "ppo_legged18", "policy": name, "precision": policy.precision, "num_envs": n_env,
                   "policy_set": policy_set, "ppo_set": ppo_set, **r,
                   "raw_steps_per_s": raw, "train_over_raw": r["steady_steps_per_s"] / raw,
                   "over_mlp": r["steady_steps_per_s"] / base if base else None, **info})
      write_jsonl(rows[-1:], args.out)

  if "breakdown" in args.parts:
    for (name, _), policy in zip(runs, legged_policies):
      print(f"legged18 {name} ({policy.precision}) update breakdown:", file=sys.stderr, flush=True)
      r = update_breakdown(legged_cfg, legged18, policy)
      rows.append({"benchmark": "ppo_breakdown", "policy": name, "precision": policy.precision, "num_envs": n_env,
                   "policy_set": policy_set, "ppo_set": ppo_set, "num_minibatches": legged_cfg.num_minibatches, **r,
                   **info})
      write_jsonl(rows[-1:], args.out)

  if "seeds" in args.parts:
    env = make_env("legged6")
    single = None
    for cfg in seed_cfgs:
      print(f"legged6 gcn, {cfg.num_seeds} seed(s) x {cfg.num_envs} envs:", file=sys.stderr, flush=True)
      r = train_timed(cfg, env, make_policy("gcn", env), 4, 1)
      if cfg.num_seeds == 1:
        single = r["steady_steps_per_s"]
      rows.append({"benchmark": "ppo_seeds", "num_seeds": cfg.num_seeds, "envs_per_seed": args.seed_envs,
                   "updates": cfg.num_updates, **r,
                   "aggregate_over_one_seed": r["steady_steps_per_s"] / single if single else None, **info})
      write_jsonl(rows[-1:], args.out)

  cols = [("benchmark", "benchmark"), ("policy", "policy"), ("precision", "precision"), ("num_seeds", "seeds"),
          ("steady_steps_per_s", "env-steps/s"), ("ours_steps_per_s", "ours steps/s"),
          ("brax_steps_per_s", "brax steps/s"), ("train_over_raw", "train/raw"), ("over_mlp", "vs mlp"),
          ("aggregate_over_one_seed", "vs 1 seed"), ("rollout_s", "rollout s"), ("epoch_s", "epoch s"),
          ("learner_share", "learner share"), ("reward", "reward"), ("ours_reward", "ours reward"),
          ("brax_reward", "brax reward"), ("train_wall_s", "train wall s"), ("wall_s", "wall s")]
  print(format_table(rows, cols))
  return 0
