"""The MJX creatures: jitted, vmapped rollouts, MJX vs C MuJoCo, rewards, termination, Brax PPO.

MJX compiles slowly on CPU, so every test reuses one compiled function per creature (module fixtures).
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import FAST_COMPILE, LEGACY_FUSION, ROOT

from mjx_graphrl.envs import ENVS, make_env
from mjx_graphrl.envs.legged import NODE_FEATURES, REWARD_TERMS, ensure_brax_compat
from mjx_graphrl.envs.wrappers import AutoReset

CREATURES = sorted(name for name in ENVS if name.startswith("legged"))
BATCH, STEPS = 2, 1000
# MJX vs C over the first 20 env steps (100 physics steps), with the Newton solver run to convergence:
# MJX runs in float32 and C in float64, so errors start near 1e-7 and grow through contacts to ~1e-5.
# With the training default of one Newton iteration the two solvers stop at different unconverged
# points once feet touch, and trajectories separate by ~1e-1 within 20 steps; that is not a bug.
COMPARE_STEPS, COMPARE_SOLVER = 20, {"solver_iterations": 20, "ls_iterations": 20}
QPOS_TOL, QVEL_TOL = 1e-3, 1e-2


def _rollout(env, steps, key):
  """Reset BATCH envs and step them `steps` times with uniform random actions, all in one scan."""
  k_reset, k_act = jax.random.split(key)
  first = jax.vmap(env.reset)(jax.random.split(k_reset, BATCH))
  actions = jax.random.uniform(k_act, (steps, BATCH, env.action_size), minval=-1.0, maxval=1.0)

  def body(state, action):
    state = jax.vmap(env.step)(state, action)
    d = state.pipeline_state
    return state, (d.qpos, d.qvel, state.done, state.reward)

  last, trajectory = jax.lax.scan(body, first, actions)
  return first, last, actions, trajectory


@pytest.fixture(scope="module", params=CREATURES)
def rollout(request):
  env = make_env(request.param)
  return env, jax.jit(functools.partial(_rollout, env, STEPS))(jax.random.PRNGKey(0))


def test_random_rollout_in_mjx(rollout):
  env, (first, last, _, (qpos, qvel, done, reward)) = rollout
  n, a = env.num_nodes, env.action_size
  assert first.obs["state"].shape == last.obs["state"].shape == (BATCH, env.observation_size)
  assert first.obs["nodes"].shape == last.obs["nodes"].shape == (BATCH, n, NODE_FEATURES)
  assert env.node_feature_size == NODE_FEATURES and a == env.config.num_legs * env.config.joints_per_leg
  assert last.reward.shape == last.done.shape == (BATCH,)
  assert qpos.shape == (STEPS, BATCH, env.mj_model.nq)
  assert bool(jnp.all(jnp.isfinite(qpos))) and bool(jnp.all(jnp.isfinite(qvel)))
  assert bool(jnp.all(jnp.isfinite(reward)))
  assert set(first.metrics) == set(last.metrics) >= {f"reward/{t}" for t in REWARD_TERMS}
  assert set(first.info) == set(last.info) == {"rng", "step_count", "truncation"}
  # No auto-reset here: the step count runs on, and the time limit ends the episode exactly at its end.
  np.testing.assert_array_equal(last.info["step_count"], STEPS)
  assert bool(jnp.all(done[env.episode_length - 1] == 1.0))
  # The node features carry the flat state: joint angles, and the head's height and velocity.
  nodes, d = last.obs["nodes"], last.pipeline_state
  np.testing.assert_allclose(nodes[:, env.actuator_nodes, 5], d.qpos[:, 7:], atol=1e-6)
  np.testing.assert_allclose(nodes[:, env.actuator_nodes, 6], d.qvel[:, 6:], atol=1e-6)
  np.testing.assert_allclose(first.obs["nodes"][:, 0, 7], first.pipeline_state.qpos[:, 2], atol=1e-6)
  np.testing.assert_allclose(first.obs["nodes"][:, 0, 14:17], first.pipeline_state.qvel[:, 3:6], atol=1e-5)


# legged10/18 only add segments to what legged6 and legged6_multijoint already compare: slow, kept out of CI.
COMPARED = [pytest.param(n, marks=pytest.mark.slow) if n in ("legged10", "legged18") else n for n in CREATURES]


MJX_TRAJECTORY = """
import functools, sys, jax, numpy as np
sys.path[:0] = [{root!r}, {root!r} + "/tests"]
from test_legged_env import COMPARE_SOLVER, COMPARE_STEPS, _rollout
from mjx_graphrl.envs import make_env
env = make_env({name!r}, **COMPARE_SOLVER)
first, _, actions, (qpos, qvel, _, _) = jax.jit(functools.partial(_rollout, env, COMPARE_STEPS))(jax.random.PRNGKey(1))
np.savez({out!r}, qpos0=first.pipeline_state.qpos[0], qvel0=first.pipeline_state.qvel[0], actions=actions[:, 0],
         qpos=qpos[:, 0], qvel=qvel[:, 0])
"""


@pytest.mark.parametrize("name", COMPARED)
def test_mjx_matches_c_mujoco(name, tmp_path):
  # The MJX side runs in a process with XLA's default optimization: the tests' unoptimized code
  # (conftest) changes float rounding enough to move a contact event within 20 steps. The older fusion
  # code generation alone (faster to compile) keeps the trajectory within the tolerances.
  out = tmp_path / "mjx.npz"
  env_vars = {**os.environ, "XLA_FLAGS": LEGACY_FUSION if LEGACY_FUSION in FAST_COMPILE else ""}
  code = MJX_TRAJECTORY.format(root=str(ROOT), name=name, out=str(out))
  result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env_vars,
                          check=False)
  assert result.returncode == 0, result.stderr[-3000:]
  mjx_run = np.load(out)
  env = make_env(name, **COMPARE_SOLVER)
  m = env.mj_model
  d = mujoco.MjData(m)
  d.qpos[:], d.qvel[:] = mjx_run["qpos0"], mjx_run["qvel0"]
  for t in range(COMPARE_STEPS):
    d.ctrl[:] = mjx_run["actions"][t]
    for _ in range(env.config.frame_skip):
      mujoco.mj_step(m, d)
    np.testing.assert_allclose(mjx_run["qpos"][t], d.qpos, atol=QPOS_TOL, err_msg=f"qpos at step {t}")
    np.testing.assert_allclose(mjx_run["qvel"][t], d.qvel, atol=QVEL_TOL, err_msg=f"qvel at step {t}")
  assert np.abs(d.qpos[2] - m.qpos0[2]) > 1e-3  # it moved: the comparison is not of a still creature


@pytest.fixture(scope="module")
def randomized():
  """legged6 with mass and friction randomization, under the project's AutoReset wrapper."""
  env = AutoReset(make_env("legged6", randomize_mass=0.3, randomize_friction=0.3))
  states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(2), BATCH))
  return env, states, jax.jit(jax.vmap(env.step))


def _with_qvel(states, index, value):
  d = states.pipeline_state
  return states.replace(pipeline_state=d.replace(qvel=d.qvel.at[:, index].set(value)))


def test_forward_push_gives_positive_forward_reward(randomized):
  env, states, step = randomized
  zero = jnp.zeros((BATCH, env.action_size))
  pushed = step(_with_qvel(states, 0, 2.0), zero)
  backward = step(_with_qvel(states, 0, -2.0), zero)
  assert bool(jnp.all(pushed.metrics["reward/forward"] > 0.5))
  assert bool(jnp.all(backward.metrics["reward/forward"] < -0.5))
  # The torso's displacement over the whole env step (frame_skip physics steps), at most the push's 2 m/s
  cfg = env.config
  dx = pushed.pipeline_state.qpos[:, 0] - states.pipeline_state.qpos[:, 0]
  np.testing.assert_allclose(pushed.metrics["reward/forward"],
                             cfg.forward_reward_weight * dx / (cfg.timestep * cfg.frame_skip), rtol=1e-4, atol=1e-5)
  assert bool(jnp.all(pushed.metrics["reward/forward"] < 2.0 * cfg.forward_reward_weight))
  assert bool(jnp.all(pushed.done == 0.0)) and bool(jnp.all(pushed.info["step_count"] == 1))
  terms = sum(pushed.metrics[f"reward/{t}"] for t in REWARD_TERMS)
  np.testing.assert_allclose(pushed.reward, terms, rtol=1e-6)
  np.testing.assert_allclose(pushed.metrics["reward/healthy"], 1.0)


def test_nan_state_ends_episode_and_auto_resets(randomized):
  env, states, step = randomized
  bad = _with_qvel(states, 0, jnp.array([jnp.nan, 0.0]))  # env 0 blown up, env 1 fine
  out = step(bad, jnp.zeros((BATCH, env.action_size)))
  np.testing.assert_array_equal(out.done, [1.0, 0.0])
  assert bool(jnp.all(jnp.isfinite(out.reward)))
  assert all(bool(jnp.all(jnp.isfinite(v))) for v in out.metrics.values())
  # The blown-up env restarted (finite obs and state, step count 0); the other one goes on.
  assert bool(jnp.all(jnp.isfinite(out.obs["state"]))) and bool(jnp.all(jnp.isfinite(out.pipeline_state.qpos)))
  np.testing.assert_array_equal(out.info["step_count"], [0, 1])
  # Domain randomization is drawn per episode: the restarted env has new scales, the other keeps its own.
  for key in ("mass_scale", "friction_scale"):
    before, after = np.asarray(bad.info[key]), np.asarray(out.info[key])
    assert not np.allclose(after[0], before[0]) and np.array_equal(after[1], before[1]), key
  assert set(out.info) == set(states.info)


def test_non_finite_action_ends_episode_and_a_wrong_sized_one_is_refused(randomized):
  env, states, step = randomized
  action = jnp.zeros((BATCH, env.action_size)).at[0, 0].set(jnp.inf)  # MJX clamps it: the state stays finite
  out = step(states, action)
  np.testing.assert_array_equal(out.done, [1.0, 0.0])
  assert bool(jnp.all(jnp.isfinite(out.reward))) and abs(float(out.reward[0])) < 1e3  # not nan_to_num(-inf)
  with pytest.raises(ValueError, match=rf"action must have shape \({env.action_size},\)"):
    step(states, jnp.zeros((BATCH, 1)))  # MJX would broadcast it to every actuator


def test_leaving_height_band_ends_episode(randomized):
  env, states, step = randomized
  d = states.pipeline_state
  low = states.replace(pipeline_state=d.replace(qpos=d.qpos.at[:, 2].set(jnp.array([1.5, 0.45]))))
  out = step(low, jnp.zeros((BATCH, env.action_size)))
  np.testing.assert_array_equal(out.done, [1.0, 0.0])


def test_domain_randomization_differs_per_env(randomized):
  env, states, step = randomized
  mass, friction = states.info["mass_scale"], states.info["friction_scale"]
  assert mass.shape == (BATCH, env.mj_model.nbody) and friction.shape == (BATCH, env.mj_model.ngeom)
  assert bool(jnp.all((mass >= 0.7) & (mass <= 1.3))) and not np.allclose(mass[0], mass[1])
  feet = [mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_GEOM, f"foot{i}") for i in range(6)]
  assert not np.allclose(friction[0, feet], friction[1, feet])
  floor = mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  np.testing.assert_allclose(np.asarray(friction[:, floor]), 0.7)
  np.testing.assert_array_equal(np.delete(np.asarray(friction), feet + [floor], axis=1), 1.0)
  # A contact uses the larger friction of its geoms: with the floor at the lowest draw, each foot's
  # own scale is what acts, so some contacts really get less friction than the unrandomized 1.
  effective = np.maximum(np.asarray(friction[:, feet]), np.asarray(friction[:, floor])[:, None])
  np.testing.assert_allclose(effective, np.asarray(friction[:, feet]))
  assert effective.min() < 1.0
  # The same start and action under the two envs' physics give different motion.
  same = jax.tree_util.tree_map(lambda x: jnp.stack([x[0], x[0]]), states)
  same = same.replace(info={**same.info, "mass_scale": mass, "friction_scale": friction})
  out = step(same, jnp.ones((BATCH, env.action_size)))
  assert not np.allclose(out.pipeline_state.qvel[0], out.pipeline_state.qvel[1])


def test_one_brax_ppo_iteration_on_legged6():
  from brax.training.agents.ppo import train as ppo

  ensure_brax_compat()
  env = make_env("legged6", episode_length=16, flat_obs=True)
  snapshots, progress = [], []
  make_policy, params, _ = ppo.train(
    env, num_timesteps=64, episode_length=16, num_envs=4, batch_size=4, num_minibatches=2,
    unroll_length=4, num_updates_per_batch=1, num_evals=1, run_evals=False, normalize_observations=True,
    seed=0, progress_fn=lambda step, m: progress.append((step, m)),
    policy_params_fn=lambda step, make, p: snapshots.append(p))
  assert progress and progress[-1][0] >= 64
  losses = {k: v for k, v in progress[-1][1].items() if k.endswith("loss")}
  assert losses and all(np.isfinite(v) for v in losses.values())
  before, after = jax.tree_util.tree_leaves(snapshots[0][1]), jax.tree_util.tree_leaves(snapshots[-1][1])
  assert any(not np.allclose(a, b) for a, b in zip(before, after))  # the policy was updated
  obs = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2)).obs
  assert obs.shape == (2, env.observation_size)
  action, _ = make_policy(params, deterministic=True)(obs, jax.random.PRNGKey(1))
  assert action.shape == (2, env.action_size) and bool(jnp.all(jnp.abs(action) <= 1.0))


def test_brax_wrappers_own_the_time_limit_episode_after_episode():
  """Brax's EpisodeWrapper adds to info["steps"]: sharing that key counted each step twice (episodes ended
  at half their length); a count of the env's own was never zeroed by Brax's auto-reset (every step after
  the first episode ended one); and the env's own time limit, hit with Brax's, read as a failure
  (truncation 0). Under Brax's wrappers Brax's episode_length alone ends episodes, as time limits."""
  from brax.envs.wrappers import training

  env = training.wrap(make_env("legged6", flat_obs=True, episode_length=4), episode_length=4, action_repeat=1)
  state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 1))
  step = jax.jit(env.step)
  dones, truncations = [], []
  for _ in range(10):
    state = step(state, jnp.zeros((1, env.action_size)))
    dones.append(float(state.done[0]))
    truncations.append(float(state.info["truncation"][0]))
  assert dones == [0, 0, 0, 1, 0, 0, 0, 1, 0, 0], dones
  assert truncations == dones, truncations  # time limits, not failures


def test_sparse_jacobian_is_the_same_physics():
  """`jacobian=sparse` (a speed option) gives the dense layout's accelerations, contacts included."""
  from mujoco import mjx

  from mjx_graphrl.errors import ConfigError

  def qacc(jacobian):
    env = make_env("legged6", jacobian=jacobian)
    assert env.mj_model.opt.jacobian == getattr(mujoco.mjtJacobian, f"mjJAC_{jacobian.upper()}")
    d = mjx.put_data(env.mj_model, mujoco.MjData(env.mj_model))  # each layout's own data (its qM differs)
    d = d.replace(ctrl=jnp.full(env.action_size, 0.7), qpos=d.qpos.at[2].add(-0.05),  # lowered onto the
                  qvel=d.qvel.at[6:].set(0.5))  # floor: the feet's contacts are active
    return jax.jit(mjx.forward)(env.mjx_model, d).qacc

  dense = qacc("dense")
  assert float(jnp.max(jnp.abs(dense))) > 1.0  # gravity, motors and contacts all push
  np.testing.assert_allclose(qacc("sparse"), dense, rtol=1e-3, atol=1e-2)
  with pytest.raises(ConfigError, match="legged: unknown jacobian 'csr'; valid choices: auto, dense, sparse"):
    make_env("legged6", jacobian="csr")
