"""PPO: GAE and the loss against plain computations, probe environments it must solve, determinism,
seeds, skipped non-finite updates, KL early stop and config errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.stats import norm as jnorm
from probe_envs import CueProbe

from mjx_graphrl import ConfigError
from mjx_graphrl.algos import losses
from mjx_graphrl.algos.ppo import PPOConfig, make_train
from mjx_graphrl.policies import make_policy

PROBE = {"num_envs": 64, "unroll_length": 4, "num_unrolls": 1, "num_minibatches": 4, "update_epochs": 4,
         "learning_rate": 3e-3, "gamma": 0.9, "ent_coef": 0.0, "eval_envs": 32}


def gae_loop(r, v, term, trunc, last, gamma, lam):
  T, B = r.shape
  adv = np.zeros((T, B))
  for b in range(B):
    acc = 0.0
    for t in reversed(range(T)):
      nv = last[b] if t == T - 1 else v[t + 1, b]
      delta = (r[t, b] + gamma * (1 - term[t, b]) * nv - v[t, b]) * (1 - trunc[t, b])
      acc = delta + gamma * lam * (1 - term[t, b]) * (1 - trunc[t, b]) * acc
      adv[t, b] = acc
  return adv


def test_gae_matches_a_plain_loop():
  rng = np.random.default_rng(0)
  T, B = 17, 5
  r, v, last = rng.normal(size=(T, B)), rng.normal(size=(T, B)), rng.normal(size=B)
  term = (rng.random((T, B)) < 0.1).astype(float)
  trunc = ((rng.random((T, B)) < 0.1) & (term == 0)).astype(float)
  adv, targets = losses.compute_gae(*(jnp.asarray(x, jnp.float32) for x in (r, v, term, trunc, last)), 0.97, 0.9)
  expected = gae_loop(r, v, term, trunc, last, 0.97, 0.9)
  np.testing.assert_allclose(np.asarray(adv), expected, rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(np.asarray(targets), expected + v, rtol=1e-4, atol=1e-5)


def test_a_non_finite_step_stays_inside_its_own_episode():
  """A NaN reward or value in one episode once leaked back across the boundary (0 * NaN is NaN) into
  every earlier step of that env, and so into many skipped minibatches."""
  r = np.array([1.0, 1.0, 1.0, 1.0, np.nan, 1.0])[:, None]  # NaN reward in the episode after t=2
  v = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.5])[:, None]
  for term, trunc in (([0, 0, 1, 0, 0, 0], [0] * 6), ([0] * 6, [0, 0, 1, 0, 0, 0])):
    args = (r, v, np.array(term, float)[:, None], np.array(trunc, float)[:, None], np.ones(1))
    adv, targets = losses.compute_gae(*(jnp.asarray(x, jnp.float32) for x in args), 0.97, 0.9)
    adv, targets = np.asarray(adv)[:, 0], np.asarray(targets)[:, 0]
    assert np.isfinite(adv[:3]).all() and np.isfinite(targets[:3]).all(), (term, trunc, adv)
    clean = np.where(np.isnan(r), 0.0, r)[:3]  # what the episode before the boundary sees, NaN or not
    expected = gae_loop(clean, v[:3], args[2][:3], args[3][:3], np.zeros(1), 0.97, 0.9)[:, 0]
    np.testing.assert_allclose(adv[:3], expected, rtol=1e-5, atol=1e-6)
    assert np.isnan(adv[4])  # the bad step itself stays visible (its minibatch is skipped)
  v_nan = v.copy()
  v_nan[3] = np.nan  # the first value of the next episode, past a termination at t=2
  args = (np.ones((6, 1)), v_nan, np.array([0, 0, 1, 0, 0, 0], float)[:, None], np.zeros((6, 1)), np.ones(1))
  adv, _ = losses.compute_gae(*(jnp.asarray(x, jnp.float32) for x in args), 0.97, 0.9)
  assert np.isfinite(np.asarray(adv)[:3]).all()


def test_ppo_objective_equals_hand_computed_values():
  new_logp = jnp.array([0.0, np.log(1.5), np.log(0.5)])
  old_logp = jnp.zeros(3)
  adv = jnp.array([1.0, 2.0, -1.0])
  values, old_values, targets = jnp.array([1.0, 0.0, 3.0]), jnp.array([0.5, 0.5, 0.5]), jnp.array([0.0, 1.0, 2.0])
  ent = jnp.array([0.3, 0.3, 0.3])
  loss, m = losses.ppo_objective(new_logp, old_logp, adv, values, old_values, targets, ent, clip_eps=0.2,
                                 clip_value=True, vf_coef=0.5, ent_coef=0.1, normalize_advantages=False)
  # ratios 1, 1.5, 0.5: surrogates min(1*1, 1*1) = 1, min(1.5*2, 1.2*2) = 2.4, min(0.5*-1, 0.8*-1) = -0.8
  policy_loss = -(1.0 + 2.4 - 0.8) / 3
  # clipped values 0.7, 0.3, 0.7: max((1-0)^2, 0.7^2) = 1, max(1, 0.49) = 1, max(1, 1.69) = 1.69
  value_loss = 0.5 * (1.0 + 1.0 + 1.69) / 3
  assert float(m["policy_loss"]) == pytest.approx(policy_loss, rel=1e-5)
  assert float(m["value_loss"]) == pytest.approx(value_loss, rel=1e-5)
  assert float(loss) == pytest.approx(policy_loss + 0.5 * value_loss - 0.1 * 0.3, rel=1e-5)
  assert float(m["clip_fraction"]) == pytest.approx(2 / 3)
  kl = np.mean([0.0, 0.5 - np.log(1.5), -0.5 - np.log(0.5)])
  assert float(m["approx_kl"]) == pytest.approx(kl, rel=1e-5)


def test_tanh_normal_log_prob_is_the_change_of_variables():
  raw, mean, log_std = jnp.array([0.3, -1.2]), jnp.array([0.1, -0.5]), jnp.array([-0.2, 0.4])
  expected = jnp.sum(jnorm.logpdf(raw, mean, jnp.exp(log_std)) - jnp.log(1 - jnp.tanh(raw) ** 2))
  assert float(losses.log_prob(raw, mean, log_std, True)) == pytest.approx(float(expected), rel=1e-5)
  assert float(losses.log_prob(raw, mean, log_std, False)) == pytest.approx(
    float(jnp.sum(jnorm.logpdf(raw, mean, jnp.exp(log_std)))), rel=1e-5)


def test_tanh_entropy_bonus_reaches_the_mean_through_a_reparameterized_sample():
  mean, log_std = jnp.array([1.5, -0.3]), jnp.array([0.5, 0.5])
  eps = jax.random.normal(jax.random.PRNGKey(0), (4096, 2))
  raw = mean + jnp.exp(log_std) * eps  # the stored raw actions

  def bonus(m, s):
    return jnp.mean(losses.entropy(m, s, raw, True))

  def reparameterized(m, s):  # Normal entropy + log-det of tanh at m + std * eps, eps held fixed
    return jnp.mean(jnp.sum(s + 0.5 * np.log(2 * np.pi * np.e)) + losses.tanh_log_det(m + jnp.exp(s) * eps))

  assert float(bonus(mean, log_std)) == pytest.approx(float(reparameterized(mean, log_std)), rel=1e-5)
  got, want = jax.grad(bonus, (0, 1))(mean, log_std), jax.grad(reparameterized, (0, 1))(mean, log_std)
  for g, w in zip(got, want):
    np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-4, atol=1e-6)
  # the bonus pulls each mean towards 0, out of tanh's flat tails (a stored-action log-det would not move it)
  assert float(got[0][0]) < -0.1 and float(got[0][1]) > 0.01


def probe_fns(env, policy_name, updates, **overrides):
  cfg = PPOConfig(**{**PROBE, **overrides, "total_timesteps": updates * 64 * 4})
  policy = make_policy(policy_name, env, **({"hidden_size": 16} if policy_name != "mlp" else {}))
  return make_train(cfg, env, policy)


def train_probe(env, policy_name, updates, seed=0, **overrides):
  fns = probe_fns(env, policy_name, updates, **overrides)
  state, metrics = jax.jit(fns.train)(jax.random.PRNGKey(seed))
  return state, metrics, jax.jit(fns.evaluate)(state, jax.random.PRNGKey(99))


@pytest.mark.parametrize("policy_name", ["mlp", "gcn"])
def test_ppo_solves_the_cue_bandit(policy_name):
  # one-step episodes; random actions score about -0.5 - 2 * 0.25 * ... ; the optimum is 0
  _, metrics, ev = train_probe(CueProbe(length=1), policy_name, updates=60)
  assert float(ev["eval_return"]) > -0.02, ev
  assert np.isfinite(np.asarray(metrics["loss"])).all()


def test_only_the_recurrent_policy_solves_the_memory_probe():
  env = CueProbe(length=4, memory=True)
  _, _, ev_rec = train_probe(env, "recgcn", updates=80)
  _, _, ev_gcn = train_probe(env, "gcn", updates=80)
  memoryless_best = -0.25 * 2 * 3
  assert float(ev_rec["eval_return"]) > -0.15, ev_rec
  assert float(ev_gcn["eval_return"]) < 0.8 * memoryless_best, ev_gcn


def test_same_seed_same_metrics_and_vmap_over_seeds():
  env = CueProbe(length=2)
  cfg = PPOConfig(**{**PROBE, "total_timesteps": 3 * 64 * 4})
  fns = make_train(cfg, env, make_policy("gcn", env, hidden_size=8))
  train = jax.jit(fns.train)
  _, a = train(jax.random.PRNGKey(0))
  _, b = train(jax.random.PRNGKey(0))
  _, c = train(jax.random.PRNGKey(1))
  for k in a:
    np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))
  assert not np.array_equal(np.asarray(a["loss"]), np.asarray(c["loss"]))
  _, v = jax.jit(jax.vmap(fns.train))(jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)]))
  np.testing.assert_allclose(np.asarray(v["loss"][1]), np.asarray(c["loss"]), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("name", ["mlp", "gcn"])
def test_stateless_loss_in_one_apply_equals_the_step_by_step_replay(name):
  env = CueProbe(length=2)
  cfg = PPOConfig(**{**PROBE, "total_timesteps": 2 * 64 * 4})
  policy = make_policy(name, env, hidden_size=8) if name == "gcn" else make_policy(name, env, hidden_sizes=(8,))
  runs = [jax.jit(make_train(cfg, env, p).train)(jax.random.PRNGKey(0))
          for p in (policy, policy._replace(recurrent=True))]  # recurrent: the scan replay path
  (state, m), (state_scan, m_scan) = runs
  for k in ("loss", "approx_kl", "entropy"):
    np.testing.assert_allclose(np.asarray(m[k]), np.asarray(m_scan[k]), rtol=1e-5, atol=1e-6)
  for a, b in zip(jax.tree_util.tree_leaves(state.params), jax.tree_util.tree_leaves(state_scan.params)):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_remat_and_unrolled_bptt_give_the_same_recurrent_gradients():
  env = CueProbe(length=4, memory=True)
  looped = {"remat": False, "unroll_bptt": False}  # the plain rolled scan that stores its activations
  state, m, _ = train_probe(env, "recgcn", updates=2, **looped)
  init = probe_fns(env, "recgcn", updates=2).init(jax.random.PRNGKey(0))  # train_probe's seed-0 start
  leaves = lambda s: [np.asarray(x) for x in jax.tree_util.tree_leaves(s.params)]  # noqa: E731
  # the updates moved the params, so equal params below mean equal gradients, not two no-ops
  assert any(not np.allclose(a, a0) for a, a0 in zip(leaves(state), leaves(init)))
  for option in ({"remat": True}, {"unroll_bptt": True}, {"remat": True, "unroll_bptt": True}):
    state_on, m_on, _ = train_probe(env, "recgcn", updates=2, **{**looped, **option})
    for k in ("loss", "approx_kl", "entropy"):
      np.testing.assert_allclose(np.asarray(m[k]), np.asarray(m_on[k]), rtol=1e-5, atol=1e-6, err_msg=str(option))
    for a, b in zip(leaves(state), leaves(state_on)):
      np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=str(option))


def test_non_finite_updates_are_skipped():
  env = CueProbe(length=1, nan_reward=True)
  state, metrics, _ = train_probe(env, "mlp", updates=2)
  assert int(metrics["skipped_updates"][-1]) == 2 * PROBE["update_epochs"] * PROBE["num_minibatches"]
  assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree_util.tree_leaves(state.params))
  # Nothing was learned from: the losses say NaN (not 0, which reads as converged) and no epoch ran.
  for k in ("loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"):
    assert np.isnan(np.asarray(metrics[k])).all(), (k, metrics[k])
  assert (np.asarray(metrics["epochs_run"]) == 0).all()


def test_a_skipped_minibatch_leaves_the_update_metrics_finite():
  env = CueProbe(length=1, nan_reward=0.004)  # a few NaN rewards: some minibatches skipped, not all
  state, metrics, _ = train_probe(env, "mlp", updates=6)
  skipped = np.diff(np.asarray(metrics["skipped_updates"]), prepend=0)
  partly = (skipped > 0) & (np.asarray(metrics["epochs_run"]) > 0)
  assert partly.any(), (skipped, metrics["epochs_run"])
  for k in ("loss", "policy_loss", "value_loss", "entropy", "approx_kl"):
    assert np.isfinite(np.asarray(metrics[k])[partly]).all(), (k, metrics[k])
  assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree_util.tree_leaves(state.params))


def test_minibatches_masked_by_the_kl_stop_are_not_counted_as_skipped():
  """skipped_updates counts updates refused for non-finite loss or gradients; a non-finite minibatch
  after the KL stop would not have been applied anyway (it once counted, as if refused for its NaN)."""
  env = CueProbe(length=1, nan_reward=0.01)
  _, free, _ = train_probe(env, "mlp", updates=1)  # same params, same rollout: the same NaN minibatches
  _, stopped, _ = train_probe(env, "mlp", updates=1, target_kl=1e-9)
  steps = PROBE["update_epochs"] * PROBE["num_minibatches"]
  assert 0 < int(free["skipped_updates"][0]) < steps, free["skipped_updates"]
  applied = float(stopped["epochs_run"][0]) * PROBE["num_minibatches"]
  assert applied < steps - int(free["skipped_updates"][0])  # the stop masked some finite minibatches too
  assert int(stopped["skipped_updates"][0]) < int(free["skipped_updates"][0])


def test_the_observation_statistics_count_each_rollout_observation_once():
  """They start empty (the first rollout sees raw inputs) and fold in each update's observations: once
  seeded with the reset observations, features constant at reset had variance 0 (clipped to +-10 in the
  first update), and those observations were counted a second time in the first rollout."""
  fns = probe_fns(CueProbe(length=1), "mlp", updates=2, normalize_observations=True)
  state = jax.jit(fns.init)(jax.random.PRNGKey(0))
  assert {k: float(s.count) for k, s in state.obs_stats.items()} == {k: 0.0 for k in state.obs_stats}
  rows = {k: np.prod(state.env_state.obs[k].shape[:-1]) for k in state.obs_stats}  # envs (x nodes) per step
  state, _ = jax.jit(fns.update)(state)
  steps = PROBE["unroll_length"] * PROBE["num_unrolls"]
  assert {k: float(s.count) for k, s in state.obs_stats.items()} == {k: float(steps * rows[k]) for k in rows}


def test_annealed_learning_rate_counts_scheduled_steps_not_applied_ones():
  env = CueProbe(length=1)
  updates, per_update = 4, PROBE["update_epochs"] * PROBE["num_minibatches"]
  _, m, _ = train_probe(env, "mlp", updates=updates, anneal_lr=True, target_kl=1e-9)
  assert np.all(np.asarray(m["epochs_run"])[1:] < PROBE["update_epochs"])  # most steps were KL-stopped
  expected = PROBE["learning_rate"] * (1 - np.arange(updates) * per_update / (updates * per_update))
  np.testing.assert_allclose(np.asarray(m["learning_rate"]), expected, rtol=1e-6)


def test_target_kl_stops_the_epochs_early():
  env = CueProbe(length=1)
  _, free, _ = train_probe(env, "mlp", updates=3)
  _, stopped, _ = train_probe(env, "mlp", updates=3, target_kl=1e-9, learning_rate=1e-2)
  assert np.all(np.asarray(free["epochs_run"]) == PROBE["update_epochs"])
  assert np.all(np.asarray(stopped["epochs_run"])[1:] < PROBE["update_epochs"])
  # the logged KL counts the minibatch that tripped the stop: above half the threshold (the first
  # minibatch of an update has KL 0: it replays the rollout's own params)
  assert np.all(np.asarray(stopped["approx_kl"])[1:] > 0.5 * 1.5 * 1e-9), stopped["approx_kl"]


@pytest.mark.parametrize("overrides,fragment", [
  ({"num_envs": 10, "num_minibatches": 4, "num_unrolls": 1}, "do not split into num_minibatches"),
  ({"total_timesteps": 10}, "less than one update"),
  ({"total_timesteps": -5}, "total_timesteps must be an integer >= 1"),
  ({"distribution": "beta"}, "unknown distribution 'beta'"),
  ({"gamma": 1.5}, "got gamma=1.5, gae_lambda=0.95"),
])
def test_bad_ppo_values(overrides, fragment):
  with pytest.raises(ConfigError, match=fragment):
    PPOConfig(**{**PROBE, "total_timesteps": 64 * 4, **overrides})
