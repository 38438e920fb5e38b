"""PPO's pure pieces: action distribution, GAE and the clipped-surrogate loss (and the finite-update
guard imitation shares).

Shapes: T time, B envs, A action size. Every function is pure and jittable.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_LOG_2PI_E = math.log(2 * math.pi * math.e)


# -- the action distribution: a diagonal Normal over raw actions u, optionally squashed a = tanh(u) ----

def tanh_log_det(raw: jax.Array) -> jax.Array:
  """sum_a log(1 - tanh(u_a)^2), computed stably. raw [..., A] -> [...]."""
  return jnp.sum(2.0 * (math.log(2.0) - raw - jax.nn.softplus(-2.0 * raw)), axis=-1)


def log_prob(raw: jax.Array, mean: jax.Array, log_std: jax.Array, squash: bool) -> jax.Array:
  """log-density of the executed action given its raw (pre-tanh) value u. [..., A] -> [...]."""
  z = (raw - mean) * jnp.exp(-log_std)
  logp = jnp.sum(-0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi), axis=-1)
  return logp - tanh_log_det(raw) if squash else logp


def entropy(mean: jax.Array, log_std: jax.Array, raw: jax.Array, squash: bool) -> jax.Array:
  """Entropy of the Normal; for tanh-squashed actions plus the log-det of the squash at the sampled
  raw action, a one-sample estimate as Brax uses. [..., A] -> [...].

  The sample is reparameterized, u = mean + std * eps with eps = (raw - mean) / std held constant, so
  its value is the log-det at `raw` while its gradient reaches the mean and std (as Brax's fresh
  reparameterized sample does): the bonus then pulls actions out of tanh's flat tails and keeps the
  std from growing where squashing makes it useless."""
  ent = jnp.sum(log_std + 0.5 * _LOG_2PI_E, axis=-1)
  if not squash:
    return ent
  std = jnp.exp(log_std)
  eps = jax.lax.stop_gradient((raw - mean) / std)
  return ent + tanh_log_det(mean + std * eps)


def postprocess(raw: jax.Array, squash: bool) -> jax.Array:
  """The action the env receives."""
  return jnp.tanh(raw) if squash else raw


# -- advantages ---------------------------------------------------------------------------------------

def compute_gae(rewards: jax.Array, values: jax.Array, terminations: jax.Array, truncations: jax.Array,
                last_value: jax.Array, gamma: float, gae_lambda: float) -> tuple[jax.Array, jax.Array]:
  """Generalized advantage estimation over a rollout.

  rewards, values, terminations, truncations: [T, B] (values[t] = V(s_t); a step is terminal when the
  episode failed, truncated when it hit its time limit); last_value [B] = V(s_T).
  After an episode boundary the next value belongs to a new episode: terminal steps bootstrap 0,
  truncated steps (whose final observation was replaced by the reset) carry no advantage, as in Brax.
  Returns (advantages [T, B], value targets [T, B]).
  """
  next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
  keep = 1.0 - truncations
  # where, not products: 0 * NaN is NaN, and one non-finite reward or value would then leak back
  # across the episode boundary into every earlier step of that env (and skip all their minibatches).
  bootstrap = jnp.where(terminations > 0, 0.0, gamma * next_values)
  deltas = jnp.where(keep > 0, rewards + bootstrap - values, 0.0)
  continues = gamma * gae_lambda * (1.0 - terminations) * keep

  def backward(acc, xs):
    delta, cont = xs
    acc = delta + jnp.where(cont > 0, cont * acc, 0.0)
    return acc, acc

  _, advantages = jax.lax.scan(backward, jnp.zeros_like(last_value), (deltas, continues), reverse=True)
  return advantages, advantages + values


# -- the PPO objective --------------------------------------------------------------------------------

def ppo_objective(new_logp, old_logp, advantages, values, old_values, targets, ent, *, clip_eps: float,
                  clip_value: bool, vf_coef: float, ent_coef: float, normalize_advantages: bool):
  """Clipped surrogate + value loss - entropy bonus over a minibatch (any shape, all the same).

  Returns (loss, metrics) with metrics policy_loss, value_loss, entropy, approx_kl, clip_fraction.
  """
  if normalize_advantages:
    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
  log_ratio = new_logp - old_logp
  ratio = jnp.exp(log_ratio)
  surrogate = jnp.minimum(ratio * advantages, jnp.clip(ratio, 1 - clip_eps, 1 + clip_eps) * advantages)
  policy_loss = -jnp.mean(surrogate)
  value_err = (values - targets) ** 2
  if clip_value:
    clipped = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
    value_err = jnp.maximum(value_err, (clipped - targets) ** 2)
  value_loss = 0.5 * jnp.mean(value_err)
  mean_entropy = jnp.mean(ent)
  loss = policy_loss + vf_coef * value_loss - ent_coef * mean_entropy
  metrics = {
    "policy_loss": policy_loss, "value_loss": value_loss, "entropy": mean_entropy,
    # the low-variance k3 estimator of KL(old || new)
    "approx_kl": jnp.mean((ratio - 1.0) - log_ratio),
    "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32)),
  }
  return loss, metrics


def update_is_finite(loss: jax.Array, grads) -> jax.Array:
  """True (a bool scalar) when the loss and every gradient leaf are finite: both learners skip an
  SGD step otherwise, so params never become NaN."""
  leaves = jax.tree_util.tree_leaves(grads)
  return jnp.isfinite(loss) & jnp.all(jnp.stack([jnp.all(jnp.isfinite(g)) for g in leaves] or [jnp.array(True)]))
