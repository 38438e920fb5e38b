"""The swarm simulator: topologies, expert dynamics against Laplacian theory, metrics, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_graphrl import ConfigError
from mjx_graphrl.envs import make_env
from mjx_graphrl.envs.consensus import seed_stop_quantity
from mjx_graphrl.envs.wrappers import AutoReset
from mjx_graphrl.graphs import topologies as topo


def run_expert(env, key, steps, num_envs=1):
  states = jax.vmap(env.reset)(jax.random.split(key, num_envs))

  def body(s, _):
    s = jax.vmap(env.step)(s, jax.vmap(env.expert_action)(s))
    return s, (s.metrics["disagreement"], s.pipeline_state.positions)

  _, history = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))(states)
  return states, history


def laplacian_lambda2(adjacency):
  a = np.asarray(adjacency, np.float64)
  return np.sort(np.linalg.eigvalsh(np.diag(a.sum(1)) - a))[1]


@pytest.mark.parametrize("topology,n,weighted", [("cycle", 6, False), ("line", 6, False),
                                                 ("random", 8, True), ("complete", 5, False)])
def test_expert_decays_at_algebraic_connectivity_rate(topology, n, weighted):
  env = make_env("consensus", num_robots=n, topology=topology, weighted=weighted, gain=1.3, dt=0.01,
                 episode_length=10_000)
  steps = 3000
  init, (dis, _) = run_expert(env, jax.random.PRNGKey(3), steps)
  lam2 = laplacian_lambda2(init.pipeline_state.adjacency[0])
  # The slowest mode of p <- (I - dt k L) p shrinks by (1 - dt k lambda_2) per step.
  expected = -np.log(1 - env.dt * env.gain * lam2) / env.dt
  # Measure over the window where disagreement falls from 1e-1 to 1e-4 of its initial value: late
  # enough that faster modes have died out, early enough to stay clear of float32 rounding.
  rel = np.asarray(dis[:, 0]) / float(init.metrics["disagreement"][0])
  t1, t2 = int(np.argmax(rel < 1e-1)), int(np.argmax(rel < 1e-4))
  assert 0 < t1 < t2, "the expert did not converge within the horizon"
  measured = np.log(rel[t1] / rel[t2]) / ((t2 - t1) * env.dt)
  assert measured == pytest.approx(expected, rel=0.03)


def test_weak_graph_components_converge_to_their_own_means():
  env = make_env("consensus", num_robots=7, topology="weak", episode_length=10_000)
  init, (dis, pos) = run_expert(env, jax.random.PRNGKey(0), 800)
  p0 = np.asarray(init.pipeline_state.positions[0])
  labels = np.asarray(init.pipeline_state.labels[0])
  final = np.asarray(pos[-1, 0])
  groups = [np.flatnonzero(labels == lab) for lab in np.unique(labels)]
  assert sorted(len(g) for g in groups) == [3, 4]
  for g in groups:
    np.testing.assert_allclose(final[g], np.broadcast_to(p0[g].mean(0), final[g].shape), atol=1e-4)
  # The two groups do not merge: their means stay apart, yet the proper disagreement goes to zero.
  assert np.linalg.norm(p0[groups[0]].mean(0) - p0[groups[1]].mean(0)) > 1e-2
  assert float(dis[-1, 0]) < 1e-4 * float(init.metrics["disagreement"][0])


def test_topology_structure():
  n = 9
  key = jax.random.PRNGKey(1)
  for name, fn in [("complete", topo.complete), ("cycle", topo.cycle), ("line", topo.line)]:
    a = np.asarray(fn(key, n))
    assert np.allclose(a, a.T) and np.all(np.diag(a) == 0), name
  assert np.all(np.asarray(topo.complete(key, n)).sum(1) == n - 1)
  assert np.all(np.asarray(topo.cycle(key, n)).sum(1) == 2)
  assert sorted(np.asarray(topo.line(key, n)).sum(1)) == [1, 1] + [2] * (n - 2)
  # Random graphs are connected whatever the edge probability, and differ between keys.
  keys = jax.random.split(key, 50)
  graphs = jax.vmap(lambda k: topo.random(k, n, 0.05))(keys)
  labels = jax.vmap(topo.component_labels)(graphs)
  assert np.all(np.asarray(labels) == 0)
  assert len({np.asarray(g).tobytes() for g in graphs}) > 40
  assert np.allclose(graphs, jnp.swapaxes(graphs, 1, 2))


def test_batch_has_different_random_topologies_and_mixed_kinds():
  env = make_env("consensus", num_robots=10, topology=("random", "weak", "cycle"))
  states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 32))
  kinds = np.asarray(states.pipeline_state.topology)
  assert set(kinds.tolist()) == {0, 1, 2}
  adj = np.asarray(states.pipeline_state.adjacency)
  assert len({a.tobytes() for a in adj[kinds == 0]}) == (kinds == 0).sum()
  weak_labels = np.asarray(states.pipeline_state.labels)[kinds == 1]
  assert all(len(np.unique(lab)) == 2 for lab in weak_labels)


def test_disk_graph_follows_the_robots():
  env = make_env("consensus", num_robots=12, topology="disk", comm_radius=0.7, init_radius=1.5)
  s = env.reset(jax.random.PRNGKey(2))
  for _ in range(30):
    s = env.step(s, env.expert_action(s))
  p = np.asarray(s.pipeline_state.positions)
  d = np.linalg.norm(p[:, None] - p[None], axis=-1)
  expected = (d < 0.7) & ~np.eye(12, dtype=bool)
  np.testing.assert_array_equal(np.asarray(s.obs["adjacency"]) > 0, expected)
  # The groups disagreement is measured in are the components of the graph the episode started with.
  start = env.reset(jax.random.PRNGKey(2))
  np.testing.assert_array_equal(np.asarray(s.pipeline_state.labels),
                                np.asarray(topo.component_labels(start.pipeline_state.adjacency)))


def test_scattering_the_robots_out_of_range_is_not_consensus():
  """On a disk graph, driving robots apart (minus 5x the expert) splits the graph into single robots:
  measured within the components of each step, that read as consensus, 5x faster than the expert's,
  with a better reward. Measured within the reset's components, it is the spread it is."""
  env = make_env("consensus", num_robots=6, topology="disk", episode_length=300)
  states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 16))
  connected = np.array([len(np.unique(lab)) == 1 for lab in np.asarray(states.pipeline_state.labels)])
  assert connected.sum() >= 4  # episodes that start as one group (the others start split)

  def run(gain):
    def body(s, _):
      s = jax.vmap(env.step)(s, gain * jax.vmap(env.expert_action)(s).reshape(16, -1))
      return s, s.reward
    final, rewards = jax.lax.scan(body, states, None, length=300)
    return final, rewards.sum(0)

  expert, expert_return = jax.jit(lambda: run(1.0))()
  scatter, scatter_return = jax.jit(lambda: run(-5.0))()
  init = np.asarray(states.info["init_disagreement"])
  assert (np.asarray(scatter.metrics["consensus_time"]) == -1).all()
  assert (np.asarray(scatter.metrics["disagreement"]) > init).all()
  assert (np.asarray(scatter_return) < np.asarray(expert_return)).all()
  assert (np.asarray(expert.metrics["consensus_time"])[connected] > 0).all()


def test_consensus_time_is_when_consensus_began_to_hold():
  """A controller that dips below the threshold and is pushed out again gets the time of its second
  arrival, not its first."""
  env = make_env("consensus", num_robots=6, topology="complete", consensus_eps=0.1)
  s = env.reset(jax.random.PRNGKey(4))
  step = jax.jit(env.step)

  def expert_until_reached(s, t):
    while float(s.metrics["consensus_time"]) < 0:
      s, t = step(s, env.expert_action(s)), t + 1
    return s, t

  s, first = expert_until_reached(s, 0)
  assert float(s.metrics["consensus_time"]) == pytest.approx(first * env.dt)
  spread = 20.0 * (s.pipeline_state.positions - s.pipeline_state.positions.mean(0))  # push them apart
  s = step(s, spread / env.dt)
  assert float(s.metrics["consensus_time"]) == -1.0
  s, second = expert_until_reached(s, first + 1)
  assert second > first + 1
  for _ in range(5):  # and it stays that time while consensus holds
    s = step(s, env.expert_action(s))
  assert float(s.metrics["consensus_time"]) == pytest.approx(second * env.dt)


def test_shapes_under_jit_and_vmap_for_100_robots():
  env = make_env("consensus", num_robots=100, topology="random")
  states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 3))
  actions = jax.vmap(env.expert_action)(states)
  assert actions.shape == (3, 100, 2)
  nxt = jax.jit(jax.vmap(env.step))(states, actions.reshape(3, -1))
  assert nxt.obs["state"].shape == (3, 200)
  assert nxt.obs["nodes"].shape == (3, 100, 2)
  assert nxt.obs["adjacency"].shape == (3, 100, 100)
  assert nxt.reward.shape == nxt.done.shape == (3,)
  assert env.positions(nxt).shape == (3, 100, 2) and env.action_size == 200
  # The node features are what each robot measures: sum_j A_ij (p_j - p_i).
  p, a = np.asarray(nxt.pipeline_state.positions[0]), np.asarray(nxt.obs["adjacency"][0])
  np.testing.assert_allclose(nxt.obs["nodes"][0], (a[:, :, None] * (p[None] - p[:, None])).sum(1), atol=1e-4)


def test_metrics_consensus_time_reward_and_seed_d():
  env = make_env("consensus", num_robots=6, topology="complete", consensus_eps=0.1, control_cost=0.5)
  s = env.reset(jax.random.PRNGKey(4))
  init = float(s.metrics["disagreement"])
  p = np.asarray(s.pipeline_state.positions)
  assert float(s.metrics["d"]) == pytest.approx(np.abs((p[0, 0] - p[:, 0]) + (p[0, 1] - p[:, 1])).sum(), rel=1e-5)
  first = None
  for t in range(1, 200):
    u = env.expert_action(s)
    s = env.step(s, u)
    dis = float(s.metrics["disagreement"])
    assert float(s.reward) == pytest.approx(-dis - 0.5 * float(jnp.mean(jnp.sum(u**2, -1))), rel=1e-4, abs=1e-7)
    if first is None and dis < 0.1 * init:
      first = t
  assert first is not None
  assert float(s.metrics["consensus_time"]) == pytest.approx(first * env.dt)
  assert float(seed_stop_quantity(jnp.zeros((4, 2)))) == 0.0


def test_control_clipping_and_episode_end():
  env = make_env("consensus", num_robots=4, max_speed=0.5, episode_length=3, dt=0.1)
  s = env.reset(jax.random.PRNGKey(0))
  p0 = np.asarray(s.pipeline_state.positions)
  s = env.step(s, jnp.full((4, 2), 100.0))
  step = np.linalg.norm(np.asarray(s.pipeline_state.positions) - p0, axis=-1)
  np.testing.assert_allclose(step, 0.5 * 0.1, rtol=1e-5)
  s = env.step(s, jnp.zeros(8))
  assert float(s.done) == 0.0
  assert float(env.step(s, jnp.zeros(8)).done) == 1.0


def test_non_finite_action_ends_the_episode_and_auto_reset_recovers():
  env = AutoReset(make_env("consensus", num_robots=5))
  s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
  actions = jnp.zeros((2, 10)).at[0, 3].set(jnp.nan)
  nxt = jax.jit(jax.vmap(env.step))(s, actions)
  np.testing.assert_array_equal(np.asarray(nxt.done), [1.0, 0.0])
  assert np.all(np.isfinite(np.asarray(nxt.pipeline_state.positions)))
  assert np.all(np.isfinite(np.asarray(nxt.reward)))
  assert int(nxt.info["steps"][0]) == 0 and int(nxt.info["steps"][1]) == 1
  # Without the reset: the blow-up scores as staying at the initial disagreement for the whole rest of
  # the episode (not 0, which beats every finite reward), and its disagreement reads as that, not as 0.
  bare = make_env("consensus", num_robots=5)
  blown = jax.jit(jax.vmap(bare.step))(jax.vmap(bare.reset)(jax.random.split(jax.random.PRNGKey(0), 2)), actions)
  init = np.asarray(s.info["init_disagreement"])
  assert float(blown.reward[0]) == pytest.approx(-init[0] * bare.config.episode_length, rel=1e-6)
  assert float(blown.metrics["disagreement"][0]) == pytest.approx(init[0], rel=1e-6)


def test_a_topology_named_twice_still_follows_the_robots():
  env = make_env("consensus", num_robots=6, topology=("complete", "disk", "disk"))
  s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), 24))
  nxt = jax.jit(jax.vmap(env.step))(s, jax.random.normal(jax.random.PRNGKey(2), (24, 12)))
  drawn = np.asarray(s.pipeline_state.topology)
  assert set(drawn) == {0, 1, 2}
  for i in np.flatnonzero(drawn > 0):  # both "disk" entries: the graph rebuilt from the new positions
    expected = topo.disk(nxt.pipeline_state.positions[i], env.config.comm_radius)
    np.testing.assert_array_equal(np.asarray(nxt.pipeline_state.adjacency[i]), np.asarray(expected))


@pytest.mark.parametrize("overrides,fragment", [
  ({"num_robots": 1}, "num_robots must be an integer >= 2"),
  ({"dt": 0.0}, "dt must be > 0"),
  ({"gain": -1.0}, "gain must be > 0"),
  ({"gain": float("inf")}, "gain must be finite"),
  ({"comm_radius": float("inf")}, "comm_radius must be finite"),
  ({"weight_range": (0.5, float("inf"))}, "weight_range must be finite"),
  ({"topology": "star"}, "unknown topology 'star'"),
  ({"topology": ("cycle", "tree")}, "unknown topology 'tree'"),
  ({"radius": 1.0}, "unknown consensus env option(s) radius"),
])
def test_bad_values_raise_one_line_config_errors(overrides, fragment):
  with pytest.raises(ConfigError) as err:
    make_env("consensus", **overrides)
  assert fragment in str(err.value) and "\n" not in str(err.value)


def test_unknown_env_name_lists_choices():
  with pytest.raises(ConfigError, match="unknown env 'swarm'; valid choices: .*consensus"):
    make_env("swarm")


def test_auto_reset_keeps_the_time_limit_flag_of_the_ending_step():
  env = AutoReset(make_env("consensus", num_robots=3, episode_length=2))
  s = env.reset(jax.random.PRNGKey(0))
  s = env.step(s, jnp.zeros(6))
  assert float(s.done) == 0.0 and float(s.info["truncation"]) == 0.0
  s = env.step(s, jnp.zeros(6))
  # The episode hit its limit: done and truncation both say so, while the state is already reset.
  assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0 and int(s.info["steps"]) == 0
  s = env.step(s, jnp.zeros(6))
  assert float(s.info["truncation"]) == 0.0
