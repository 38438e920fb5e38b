"""Behavioural cloning and DAgger from an env's expert (seed 000), as one jittable function.

`make_imitation(config, env, policy)` returns `init(key)`, `update(state)` (one iteration) and
`train(key)` (all iterations in one `lax.scan`; `jax.vmap(train)` trains several seeds at once).
One iteration:
  1. roll out `num_envs` envs for `rollout_length` steps, executing the expert's action with
     probability beta (BC: beta = 1 always; DAgger: beta = beta_start * beta_decay^i) and the
     learner's otherwise, and label every visited state with the expert's action;
  2. write those transitions into a fixed-size on-device ring buffer (the DAgger aggregate);
  3. take `sgd_steps` Adam steps on the mean squared error to the expert on buffer minibatches.
An update whose loss or gradients are not finite is skipped and counted.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjx_graphrl.algos.losses import update_is_finite
from mjx_graphrl.config import check
from mjx_graphrl.envs.base import Env, State
from mjx_graphrl.envs.wrappers import AutoReset, select
from mjx_graphrl.errors import ConfigError
from mjx_graphrl.policies.base import Policy

MODES = ("dagger", "bc")


@dataclasses.dataclass(frozen=True)
class ImitationConfig:
  """Settings of `algo=imitation`."""

  mode: str = "dagger"
  """dagger (roll out a beta-mixture of expert and learner) or bc (expert only)."""
  num_envs: int = 64
  """Envs stepped in parallel while collecting."""
  rollout_length: int = 50
  """Env steps per env per iteration."""
  num_iterations: int = 100
  """Collect-then-fit iterations."""
  sgd_steps: int = 20
  """Gradient steps per iteration."""
  batch_size: int = 256
  """Transitions per gradient step."""
  buffer_size: int = 50_000
  """Transitions kept on device; the oldest are overwritten."""
  learning_rate: float = 1e-3
  """Adam step size."""
  max_grad_norm: float = 1.0
  """Global gradient-norm clip."""
  beta_start: float = 1.0
  """DAgger: probability of executing the expert's action at iteration 0."""
  beta_decay: float = 0.9
  """DAgger: beta is multiplied by this every iteration."""
  beta_min: float = 0.0
  """DAgger: beta never drops below this."""
  iterations_per_chunk: int = 10
  """Iterations per jitted call of the outer loop (between progress updates and checkpoints)."""
  eval_topologies: tuple[str, ...] = ("complete", "cycle", "line", "random", "weak", "disk")
  """Topologies of the final evaluation table."""
  eval_sizes: tuple[int, ...] = (6, 20, 100)
  """Swarm sizes of the final evaluation table."""
  eval_envs: int = 16
  """Episodes per (topology, size) in the final evaluation."""
  eval_steps: int = 1000
  """Steps per evaluation episode."""

  def __post_init__(self):
    check(self.mode in MODES, f"imitation: unknown mode '{self.mode}'; valid choices: {', '.join(MODES)}")
    for name in ("num_envs", "rollout_length", "num_iterations", "sgd_steps", "batch_size", "buffer_size",
                 "iterations_per_chunk", "eval_envs", "eval_steps"):
      value = getattr(self, name)
      check(isinstance(value, int) and value >= 1, f"imitation: {name} must be an integer >= 1, got {value}")
    check(self.learning_rate > 0, f"imitation: learning_rate must be > 0, got {self.learning_rate}")
    check(self.max_grad_norm > 0, f"imitation: max_grad_norm must be > 0, got {self.max_grad_norm}")
    check(0 <= self.beta_min <= self.beta_start <= 1, "imitation: need 0 <= beta_min <= beta_start <= 1")
    check(0 < self.beta_decay <= 1, f"imitation: beta_decay must be in (0, 1], got {self.beta_decay}")
    for name in ("eval_topologies", "eval_sizes"):  # (an empty table crashed its figure after all the training)
      check(len(getattr(self, name)) > 0, f"imitation: {name} must name at least one, got []")
    check(self.buffer_size >= self.num_envs * self.rollout_length,
          "imitation: buffer_size must hold at least one iteration's transitions (num_envs * rollout_length)")


class Transition(NamedTuple):
  """One env step as stored: obs (the env's obs pytree) and the expert's flat action [A]."""

  obs: Any
  expert: jax.Array


@struct.dataclass
class Buffer:
  """Ring buffer of transitions: every leaf of `data` is [C, ...]; `size` and `pointer` are int32."""

  data: Transition
  size: jax.Array
  pointer: jax.Array


@struct.dataclass
class ImitationState:
  params: Any
  opt_state: Any
  env_state: State       # batched [num_envs]
  buffer: Buffer
  key: jax.Array
  iteration: jax.Array   # int32
  skipped: jax.Array     # int32: updates skipped for non-finite loss or gradients


def beta_schedule(config: ImitationConfig, iteration: jax.Array) -> jax.Array:
  """Probability of executing the expert's action at `iteration`."""
  if config.mode == "bc":
    return jnp.ones(())
  beta = config.beta_start * config.beta_decay ** iteration.astype(jnp.float32)
  return jnp.maximum(beta, config.beta_min)


def finite_rows(batch: Transition) -> jax.Array:
  """[M] bool: whether row m's observation and expert label are all finite."""
  leaves = jax.tree_util.tree_leaves(batch)
  return jnp.all(jnp.stack([jnp.isfinite(x.reshape(x.shape[0], -1)).all(axis=1) for x in leaves]), axis=0)


def imitation_loss(policy: Policy, params, batch: Transition) -> jax.Array:
  """Mean squared error between the policy's action means and the expert's, over the finite rows of a
  batch [M]: a non-finite label or observation (a NaN expert action, say) would otherwise stay in the
  DAgger buffer and spoil every minibatch that draws it. NaN when no row is finite (the step is skipped)."""
  valid = finite_rows(batch)
  # Zero the bad rows before the forward pass: masking only the loss leaves 0 * NaN in the gradient.
  clean = select(valid, batch, jax.tree_util.tree_map(jnp.zeros_like, batch))
  _, out = jax.vmap(policy.apply, in_axes=(None, 0, None))(params, clean.obs, ())
  per_row = jnp.mean((out.mean - clean.expert).reshape(valid.shape[0], -1) ** 2, axis=1)
  return jnp.sum(jnp.where(valid, per_row, 0.0)) / jnp.sum(valid)


def make_imitation(config: ImitationConfig, env: Env, policy: Policy):
  """Returns (init, update, train): init(key) -> state, update(state) -> (state, metrics),
  train(key) -> (state, metrics stacked over iterations [num_iterations])."""
  if not getattr(env, "has_expert", False):
    raise ConfigError("algo=imitation needs an env with an expert controller (env=consensus); use algo=ppo")
  if policy.recurrent:
    raise ConfigError(f"algo=imitation trains stateless policies; policy={policy.name} is recurrent (use algo=ppo)")
  env = AutoReset(env)
  batched_reset, batched_step = jax.vmap(env.reset), jax.vmap(env.step)
  batched_expert = jax.vmap(env.expert_action)
  optimizer = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(config.learning_rate))
  num_new = config.num_envs * config.rollout_length

  def init(key: jax.Array) -> ImitationState:
    key, k_env, k_params = jax.random.split(key, 3)
    env_state = batched_reset(jax.random.split(k_env, config.num_envs))
    one_obs = jax.tree_util.tree_map(lambda x: x[0], env_state.obs)
    params = policy.init(k_params, one_obs)
    example = Transition(one_obs, jnp.zeros((env.action_size,)))
    data = jax.tree_util.tree_map(lambda x: jnp.zeros((config.buffer_size, *x.shape), x.dtype), example)
    buffer = Buffer(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))
    zero = jnp.zeros((), jnp.int32)
    return ImitationState(params, optimizer.init(params), env_state, buffer, key, zero, zero)

  def collect(params, env_state: State, beta, key):
    """Roll out the beta-mixture; returns (env_state, transitions [T, B], disagreement [T, B])."""
    def step(carry, k):
      s = carry
      expert = batched_expert(s).reshape(config.num_envs, -1)
      _, out = jax.vmap(policy.apply, in_axes=(None, 0, None))(params, s.obs, ())
      use_expert = jax.random.bernoulli(k, beta, (config.num_envs, 1))
      action = jnp.where(use_expert, expert, out.mean)
      nxt = batched_step(s, action)
      return nxt, (Transition(s.obs, expert), nxt.metrics["disagreement"])
    return jax.lax.scan(step, env_state, jax.random.split(key, config.rollout_length))

  def insert(buffer: Buffer, flat: Transition) -> Buffer:
    """Writes flat transitions [num_new, ...] at the pointer, over the oldest once the buffer is full."""
    idx = (buffer.pointer + jnp.arange(num_new)) % config.buffer_size
    data = jax.tree_util.tree_map(lambda d, x: d.at[idx].set(x), buffer.data, flat)
    return Buffer(data, jnp.minimum(buffer.size + num_new, config.buffer_size),
                  (buffer.pointer + num_new) % config.buffer_size)

  def fit(params, opt_state, buffer: Buffer, key):
    def sgd_step(carry, k):
      params, opt_state, skipped = carry
      idx = jax.random.randint(k, (config.batch_size,), 0, buffer.size)
      batch = jax.tree_util.tree_map(lambda d: d[idx], buffer.data)
      loss, grads = jax.value_and_grad(lambda p: imitation_loss(policy, p, batch))(params)
      updates, new_opt = optimizer.update(grads, opt_state, params)
      new_params = optax.apply_updates(params, updates)
      finite = update_is_finite(loss, grads)
      params, opt_state = select(finite, new_params, params), select(finite, new_opt, opt_state)
      return (params, opt_state, skipped + (~finite)), (loss, finite)
    (params, opt_state, skipped), losses = jax.lax.scan(
      sgd_step, (params, opt_state, jnp.zeros((), jnp.int32)), jax.random.split(key, config.sgd_steps))
    return params, opt_state, skipped, losses

  def update(state: ImitationState):
    key, k_collect, k_fit = jax.random.split(state.key, 3)
    beta = beta_schedule(config, state.iteration)
    env_state, (transitions, dis) = collect(state.params, state.env_state, beta, k_collect)
    flat = jax.tree_util.tree_map(lambda x: x.reshape(num_new, *x.shape[2:]), transitions)  # [T, B] -> [T * B]
    buffer = insert(state.buffer, flat)
    params, opt_state, skipped, (losses, applied) = fit(state.params, state.opt_state, buffer, k_fit)
    new = ImitationState(params, opt_state, env_state, buffer, key, state.iteration + 1,
                         state.skipped + skipped)
    # The mean over the SGD steps applied (a skipped step's NaN would make it NaN; NaN if all were skipped).
    mean_loss = jnp.sum(jnp.where(applied, losses, 0.0)) / jnp.sum(applied)
    metrics = {"iteration": new.iteration, "loss": mean_loss, "final_loss": losses[-1],
               "beta": beta, "rollout_disagreement": jnp.mean(dis), "buffer_size": buffer.size,
               "skipped_updates": new.skipped,
               "nonfinite_transitions": jnp.sum(~finite_rows(flat))}
    return new, metrics

  def train(key: jax.Array):
    state = init(key)
    return jax.lax.scan(lambda s, _: update(s), state, None, length=config.num_iterations)

  return init, update, train

