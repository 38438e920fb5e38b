"""PPO whose whole training is one jitted function (PureJaxRL's shape, Brax's pieces).

`make_train(config, env, policy)` works out static sizes in Python and returns `PPOFunctions`:
  init(key) -> PPOState
  update(state) -> (state, metrics)         one rollout + `update_epochs` epochs of minibatches
  train(key) -> (state, metrics [U])        init + every update in one `lax.scan`; `jax.vmap` it over seeds
  evaluate(state, key) -> metrics           deterministic episodes, no auto-reset
Recurrent policies: the hidden state rides in the rollout carry and is reset where an episode ends;
the rollout is cut into sequences of `unroll_length` steps whose initial hidden states are stored,
and the loss replays each sequence from its stored state (truncated BPTT). Minibatches are sets of
whole sequences, so they split over envs, never through time.
An update whose loss or gradients are not finite is skipped (params and optimizer unchanged) and counted.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjx_graphrl.algos import losses
from mjx_graphrl.algos import normalization as norm
from mjx_graphrl.config import check
from mjx_graphrl.envs.base import Env, State
from mjx_graphrl.envs.wrappers import AutoReset, select
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.policies.base import Policy, reset_hidden

DISTRIBUTIONS = ("tanh_normal", "normal")
# PPOConfig fields that change how the loss replays a recurrent policy's sequences, not what it computes
# (the same gradients up to float rounding, tested): a run may resume, or a study reuse it, with them changed.
REPLAY_SWITCHES = ("remat", "unroll_bptt")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """Settings of `algo=ppo` (massively parallel, Brax-style) and `algo=ppo_thesis` (seed 001)."""

  total_timesteps: int = 30_000_000
  """Env steps to train for (per seed); rounded down to whole updates."""
  num_envs: int = 4096
  """Envs stepped in parallel (split over devices)."""
  unroll_length: int = 5
  """Steps per sequence: the truncated-BPTT length of recurrent policies."""
  num_unrolls: int = 16
  """Sequences per env per update; a rollout is unroll_length * num_unrolls steps."""
  num_minibatches: int = 32
  """Minibatches per epoch (each a set of whole sequences)."""
  update_epochs: int = 4
  """Passes over each rollout."""
  learning_rate: float = 3e-4
  """Adam step size (start value when annealed)."""
  anneal_lr: bool = False
  """Decay the learning rate linearly to 0 over training."""
  gamma: float = 0.97
  """Discount."""
  gae_lambda: float = 0.95
  """GAE lambda."""
  clip_eps: float = 0.3
  """Surrogate (and value, when clip_value) clip range."""
  clip_value: bool = False
  """Clip the value loss around the rollout's values."""
  vf_coef: float = 0.5
  """Weight of the value loss."""
  ent_coef: float = 1e-2
  """Weight of the entropy bonus."""
  max_grad_norm: float = 1.0
  """Global gradient-norm clip."""
  normalize_observations: bool = True
  """Running mean/std normalization of obs["state"] and obs["nodes"]."""
  reward_scaling: float = 1.0
  """Rewards are multiplied by this for learning (logged returns are unscaled)."""
  normalize_advantages: bool = True
  """Standardize advantages per minibatch."""
  target_kl: float = 0.0
  """Once a minibatch's approx. KL exceeds 1.5x this, that minibatch and every later one of the update (the
  rest of its epoch and the epochs after) are not applied; 0 = never."""
  distribution: str = "tanh_normal"
  """tanh_normal (actions squashed into [-1, 1], as Brax) or normal (unbounded)."""
  num_seeds: int = 1
  """Seeds trained at once by vmap."""
  num_evals: int = 10
  """Evaluations (and checkpoints) during training; the outer loop runs jitted chunks in between."""
  eval_envs: int = 128
  """Episodes per evaluation."""
  remat: bool = False
  """Recurrent policies: recompute each BPTT step's activations in the backward pass (jax.checkpoint)
  instead of storing them for the whole sequence; costs one more forward pass, saves memory (legged18
  recgcn on an H200: 43% less XLA temporary memory, 1.11x faster update than neither switch)."""
  unroll_bptt: bool = True
  """Recurrent policies: unroll the loss's replay of each sequence in the compiled program (lax.scan's
  unroll) instead of looping over its steps: no loop-carried buffers of stored activations (which XLA
  zero-filled and copied before every minibatch on the GPU), a longer compile (legged18 recgcn on an
  H200: 1.45x faster update, 18% less memory; docs/benchmarks.md, session 34)."""

  def __post_init__(self):
    ints = ("total_timesteps", "num_envs", "unroll_length", "num_unrolls", "num_minibatches", "update_epochs",
            "num_seeds", "num_evals", "eval_envs")
    for name in ints:
      value = getattr(self, name)
      check(isinstance(value, int) and not isinstance(value, bool) and value >= 1,
            f"ppo: {name} must be an integer >= 1, got {value}")
    check(self.distribution in DISTRIBUTIONS,
          f"ppo: unknown distribution '{self.distribution}'; valid choices: {', '.join(DISTRIBUTIONS)}")
    for name in ("learning_rate", "max_grad_norm", "clip_eps", "reward_scaling"):
      check(getattr(self, name) > 0, f"ppo: {name} must be > 0, got {getattr(self, name)}")
    for name in ("vf_coef", "ent_coef", "target_kl"):
      check(getattr(self, name) >= 0, f"ppo: {name} must be >= 0, got {getattr(self, name)}")
    check(0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1,
          f"ppo: need 0 < gamma <= 1 and 0 <= gae_lambda <= 1, got gamma={self.gamma}, "
          f"gae_lambda={self.gae_lambda}")
    sequences = self.num_envs * self.num_unrolls
    check(sequences % self.num_minibatches == 0,
          f"ppo: num_envs * num_unrolls = {sequences} sequences do not split into num_minibatches = "
          f"{self.num_minibatches} equal minibatches")
    check(self.total_timesteps >= self.steps_per_update,
          f"ppo: total_timesteps = {self.total_timesteps} is less than one update "
          f"(num_envs * unroll_length * num_unrolls = {self.steps_per_update} steps)")

  @property
  def steps_per_update(self) -> int:
    return self.num_envs * self.unroll_length * self.num_unrolls

  @property
  def num_updates(self) -> int:
    return self.total_timesteps // self.steps_per_update


class Transition(NamedTuple):
  """One rollout step of every env (leaves [B, ...]): obs as observed (unnormalized)."""

  obs: Any
  raw_action: jax.Array   # [B, A] pre-squash sample
  log_prob: jax.Array     # [B]
  value: jax.Array        # [B]
  reward: jax.Array       # [B] scaled
  done: jax.Array         # [B]
  truncation: jax.Array   # [B]


@struct.dataclass
class PPOState:
  params: Any
  opt_state: Any
  obs_stats: Any
  env_state: State         # [B]
  hidden: Any              # [B, ...] recurrent state; () for stateless policies
  episode_return: jax.Array  # [B] running (unscaled) return of each env's current episode
  key: jax.Array
  update: jax.Array        # int32 updates done
  skipped: jax.Array       # int32 minibatch updates skipped for non-finite loss or gradients


class PPOFunctions(NamedTuple):
  init: Any
  update: Any
  train: Any
  evaluate: Any


def make_train(config: PPOConfig, env: Env, policy: Policy, shard=None) -> PPOFunctions:
  """Build the jittable PPO functions. `shard(tree)` optionally constrains env-batched leaves to a
  device sharding along their leading axis (see `device_sharding`); None keeps one device."""
  if env.action_size < 1:
    raise ConfigError("ppo: the env has no actions")
  shard = shard or (lambda tree: tree)
  cfg, squash = config, config.distribution == "tanh_normal"
  train_env = AutoReset(env)
  num_envs, length, unrolls = cfg.num_envs, cfg.unroll_length, cfg.num_unrolls
  num_sequences = num_envs * unrolls
  minibatch = num_sequences // cfg.num_minibatches
  total_grad_steps = cfg.num_updates * cfg.update_epochs * cfg.num_minibatches
  # Annealing counts every scheduled gradient step, applied or not: optax's own schedule counts only
  # the steps applied, so skipped and KL-stopped ones would leave the rate too high at the end.
  lr_at = optax.linear_schedule(cfg.learning_rate, 0.0, total_grad_steps) if cfg.anneal_lr else None
  optimizer = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(1.0 if lr_at else cfg.learning_rate))
  batched_apply = jax.vmap(policy.apply, in_axes=(None, 0, 0))

  def normalized(stats, obs):
    return norm.normalize(stats, obs) if cfg.normalize_observations else obs

  def batched_hidden(n):
    return jax.tree_util.tree_map(lambda h: jnp.broadcast_to(h, (n, *jnp.shape(h))), policy.initial_hidden())

  def init(key: jax.Array) -> PPOState:
    key, k_env, k_params = jax.random.split(key, 3)
    env_state = shard(jax.vmap(train_env.reset)(jax.random.split(k_env, num_envs)))
    one_obs = jax.tree_util.tree_map(lambda x: x[0], env_state.obs)
    params = policy.init(k_params, one_obs)
    zero = jnp.zeros((), jnp.int32)
    # Empty statistics: the first rollout sees raw inputs (normalize is the identity at count 0), as
    # Brax's. Seeding them with the reset observations gave features constant at reset a variance of 0,
    # so every later value of those was clipped to +-10 in the first update; and the first rollout's
    # statistics then counted the reset observations twice.
    stats = norm.init_stats(one_obs)
    return PPOState(params, optimizer.init(params), stats, env_state,
                    shard(batched_hidden(num_envs)), shard(jnp.zeros((num_envs,))), key, zero, zero)

  # -- rollout ---------------------------------------------------------------------------------------
  def env_step(params, stats, carry, key):
    env_state, hidden, ep_return = carry
    new_hidden, out = batched_apply(params, normalized(stats, env_state.obs), hidden)
    raw = out.mean + jnp.exp(out.log_std) * jax.random.normal(key, out.mean.shape)
    nxt = jax.vmap(train_env.step)(env_state, losses.postprocess(raw, squash))
    trunc = nxt.info.get("truncation", jnp.zeros_like(nxt.done))
    transition = Transition(env_state.obs, raw, losses.log_prob(raw, out.mean, out.log_std, squash), out.value,
                            nxt.reward * cfg.reward_scaling, nxt.done, trunc)
    ep_return = ep_return + nxt.reward
    finished = (jnp.sum(jnp.where(nxt.done > 0, ep_return, 0.0)), jnp.sum(nxt.done))
    ep_return = jnp.where(nxt.done > 0, 0.0, ep_return)
    carry = (nxt, reset_hidden(policy, new_hidden, nxt.done), ep_return)
    return carry, (transition, finished)

  def rollout(params, stats, env_state, hidden, ep_return, key):
    """unrolls x unroll_length steps. Returns the carry, transitions [U, L, B, ...], the hidden state
    at the start of each sequence [U, B, ...] and (sum of finished returns, count)."""
    def sequence(carry, k):
      h0 = carry[1]
      carry, (tr, fin) = jax.lax.scan(lambda c, kk: env_step(params, stats, c, kk), carry,
                                      jax.random.split(k, length))
      return carry, (tr, h0, jax.tree_util.tree_map(jnp.sum, fin))
    carry, (tr, h0, fin) = jax.lax.scan(sequence, (env_state, hidden, ep_return), jax.random.split(key, unrolls))
    return carry, tr, h0, jax.tree_util.tree_map(jnp.sum, fin)

  # -- loss ------------------------------------------------------------------------------------------
  def sequence_outputs(params, stats, obs, h0, done):
    """Replay sequences from their initial hidden state. obs leaves [M, L, ...], h0 [M, ...], done
    [M, L] -> (mean [M, L, A], log_std [M, L, A], value [M, L])."""
    if not policy.recurrent:  # nothing to carry between steps: one batched apply over all M * L steps
      m, steps = done.shape
      flat = jax.tree_util.tree_map(lambda x: x.reshape(m * steps, *x.shape[2:]), obs)
      _, out = batched_apply(params, normalized(stats, flat), batched_hidden(m * steps))
      return jax.tree_util.tree_map(lambda x: x.reshape(m, steps, *x.shape[1:]), out)

    def step(h, xs):
      o, d = xs
      new_h, out = batched_apply(params, normalized(stats, o), h)
      return reset_hidden(policy, new_h, d), out
    time_major = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), (obs, done))
    # Inside a rolled scan CSE cannot undo the recomputation, so prevent_cse=False (jax.checkpoint's docs)
    # saves its cost; unrolled, it can (remat with unroll_bptt once compiled to unroll_bptt alone, H200).
    remat_step = jax.checkpoint(step, prevent_cse=cfg.unroll_bptt)
    _, out = jax.lax.scan(remat_step if cfg.remat else step, h0, time_major,
                          unroll=cfg.unroll_bptt)  # True: all unroll_length steps
    return jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), out)

  def loss_fn(params, stats, batch):
    tr, h0, adv, targets = batch
    out = sequence_outputs(params, stats, tr.obs, h0, tr.done)
    new_logp = losses.log_prob(tr.raw_action, out.mean, out.log_std, squash)
    ent = losses.entropy(out.mean, out.log_std, tr.raw_action, squash)
    return losses.ppo_objective(new_logp, tr.log_prob, adv, out.value, tr.value, targets, ent,
                                clip_eps=cfg.clip_eps, clip_value=cfg.clip_value, vf_coef=cfg.vf_coef,
                                ent_coef=cfg.ent_coef, normalize_advantages=cfg.normalize_advantages)

  def sgd_step(stats, carry, batch, step):
    params, opt_state, stop, skipped = carry
    masked = stop  # by an earlier minibatch's KL: not applied whatever it holds, so not counted as skipped
    (loss, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, stats, batch)
    updates, new_opt = optimizer.update(grads, opt_state, params)
    if lr_at:  # adam(1.0) scaled by the rate of this step (adam is linear in its rate)
      updates = jax.tree_util.tree_map(lambda u: lr_at(step) * u, updates)
    finite = losses.update_is_finite(loss, grads)
    # Logged: every finite minibatch before the stop, the one whose KL tripped it included (leaving it
    # out would keep the logged approx_kl below the threshold whenever the stop fires).
    logged = finite & ~stop
    if cfg.target_kl > 0:  # early stop, kept jittable: every later step of this update is masked
      stop = stop | (metrics["approx_kl"] > 1.5 * cfg.target_kl)
    apply = finite & ~stop
    params, opt_state = select(apply, optax.apply_updates(params, updates), params), select(apply, new_opt, opt_state)
    metrics = {**metrics, "loss": loss, "applied": apply.astype(jnp.float32), "logged": logged.astype(jnp.float32)}
    return (params, opt_state, stop, skipped + (~finite & ~masked).astype(jnp.int32)), metrics

  def update(state: PPOState):
    key, k_roll, k_perm = jax.random.split(state.key, 3)
    (env_state, hidden, ep_return), tr, h0, (ret_sum, ret_count) = rollout(
      state.params, state.obs_stats, state.env_state, state.hidden, state.episode_return, k_roll)
    _, last = batched_apply(state.params, normalized(state.obs_stats, env_state.obs), hidden)
    flat = lambda x: x.reshape(unrolls * length, *x.shape[2:])  # noqa: E731  [U, L, B] -> [T, B]
    adv, targets = losses.compute_gae(flat(tr.reward), flat(tr.value), flat(tr.done * (1 - tr.truncation)),
                                      flat(tr.truncation), last.value, cfg.gamma, cfg.gae_lambda)
    unflat = lambda x: x.reshape(unrolls, length, *x.shape[1:])  # noqa: E731
    # Sequences: [U, L, B, ...] -> [U * B, L, ...]; initial hidden [U, B, ...] -> [U * B, ...].
    to_seq = lambda x: jnp.swapaxes(x, 1, 2).reshape(num_sequences, length, *x.shape[3:])  # noqa: E731
    data = (jax.tree_util.tree_map(to_seq, tr), jax.tree_util.tree_map(
      lambda x: x.reshape(num_sequences, *x.shape[2:]), h0), to_seq(unflat(adv)), to_seq(unflat(targets)))

    first_step = state.update * (cfg.update_epochs * cfg.num_minibatches)  # gradient steps scheduled so far

    def epoch(carry, xs):
      k, e = xs
      perm = jax.random.permutation(k, num_sequences)
      batches = jax.tree_util.tree_map(
        lambda x: x[perm].reshape(cfg.num_minibatches, minibatch, *x.shape[1:]), data)
      steps = first_step + e * cfg.num_minibatches + jnp.arange(cfg.num_minibatches)
      return jax.lax.scan(lambda c, b: sgd_step(state.obs_stats, c, *b), carry, (batches, steps))

    carry = (state.params, state.opt_state, jnp.array(False), jnp.zeros((), jnp.int32))
    (params, opt_state, _, skipped), m = jax.lax.scan(
      epoch, carry, (jax.random.split(k_perm, cfg.update_epochs), jnp.arange(cfg.update_epochs)))
    stats = norm.update_stats(state.obs_stats, tr.obs) if cfg.normalize_observations else state.obs_stats
    new = PPOState(params, opt_state, stats, shard(env_state), shard(hidden), shard(ep_return), key,
                   state.update + 1, state.skipped + skipped)
    applied, logged = m.pop("applied"), m.pop("logged")
    # where(), not a product: a skipped minibatch's NaN loss would make NaN * 0 = NaN of every average.
    # An update whose minibatches were all skipped logs NaN losses (as imitation does), not a calm-looking 0.
    num_logged = jnp.sum(logged)
    metrics = {k: jnp.where(num_logged > 0, jnp.sum(jnp.where(logged > 0, v, 0.0)) / jnp.maximum(num_logged, 1.0),
                            jnp.nan) for k, v in m.items()}
    metrics.update({
      "update": new.update,
      "episode_return": jnp.where(ret_count > 0, ret_sum / jnp.maximum(ret_count, 1.0), jnp.nan),
      "episodes": ret_count, "reward": jnp.mean(tr.reward) / cfg.reward_scaling,
      "epochs_run": jnp.sum(applied) / cfg.num_minibatches, "skipped_updates": new.skipped,
      "learning_rate": lr_at(first_step) if lr_at else jnp.asarray(cfg.learning_rate, jnp.float32),
    })
    return new, metrics

  def train(key: jax.Array):
    return jax.lax.scan(lambda s, _: update(s), init(key), None, length=cfg.num_updates)

  def evaluate(state: PPOState, key: jax.Array) -> dict[str, jax.Array]:
    """Deterministic (mean-action) episodes of `env.episode_length` steps from fresh resets:
    mean return and length of the first episode of each of `eval_envs` envs."""
    steps = int(getattr(env, "episode_length", 1000))
    env_state = jax.vmap(env.reset)(jax.random.split(key, cfg.eval_envs))

    def step(carry, _):
      s, h, alive, ret, ep_len = carry
      new_h, out = batched_apply(state.params, normalized(state.obs_stats, s.obs), h)
      s = jax.vmap(env.step)(s, losses.postprocess(out.mean, squash))
      ret = ret + alive * jnp.nan_to_num(s.reward)
      ep_len = ep_len + alive
      return (s, new_h, alive * (1.0 - s.done), ret, ep_len), None

    init_carry = (env_state, batched_hidden(cfg.eval_envs), jnp.ones((cfg.eval_envs,)),
                  jnp.zeros((cfg.eval_envs,)), jnp.zeros((cfg.eval_envs,)))
    (_, _, _, ret, ep_len), _ = jax.lax.scan(step, init_carry, None, length=steps)
    return {"eval_return": jnp.mean(ret), "eval_return_std": jnp.std(ret), "eval_length": jnp.mean(ep_len)}

  return PPOFunctions(init, update, train, evaluate)


def device_sharding(num_envs: int, devices=None):
  """`shard(tree)` placing the leading (env) axis of each leaf over all devices (of every process in
  a multi-host run), for make_train; None on one device. GSPMD then averages gradients over devices
  as part of the batch mean."""
  devices = devices or jax.devices()
  if len(devices) == 1:
    return None
  if num_envs % len(devices):
    raise ConfigError(f"ppo: num_envs = {num_envs} does not split over {len(devices)} devices")
  mesh = jax.sharding.Mesh(devices, ("envs",))
  spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("envs"))

  def shard(tree):
    return jax.tree_util.tree_map(lambda x: jax.lax.with_sharding_constraint(x, spec) if x.ndim else x, tree)

  return shard
