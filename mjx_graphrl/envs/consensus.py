"""The swarm-consensus simulator (seed 000): N single-integrator robots in the plane.

Dynamics `p_i <- p_i + dt * u_i`; the expert is seed 000's eq. (5), `u_i = -sum_j A_ij K_ij (p_i - p_j)`
with `K_ij = gain` (the edge weights of a weighted graph sit in A). Everything is pure JAX: `jax.vmap`
`reset`/`step` over a batch, and each env draws its own random topology from its key.

Observations (`State.obs`):
  state     [2N]    all positions, flat (what a centralized MLP sees)
  nodes     [N, 2]  per-robot local offset sum_j A_ij (p_j - p_i) (what robot i measures of its neighbours)
  adjacency [N, N]  the (weighted) communication graph of this env at this step
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjx_graphrl.config import build_config, check
from mjx_graphrl.envs.base import Env, State
from mjx_graphrl.graphs import topologies as topo

_HIGHEST = jax.lax.Precision.HIGHEST  # the sim's sums must not silently run in TF32 on GPUs


@dataclasses.dataclass(frozen=True)
class ConsensusConfig:
  """Settings of the swarm; `make_env("consensus", **overrides)` replaces any of them."""

  num_robots: int = 6
  """N, the number of robots (static: it sets array shapes)."""
  topology: str | tuple[str, ...] = "complete"
  """One of complete, cycle, line, random, weak, disk; a tuple draws one uniformly per episode."""
  gain: float = 1.0
  """Expert gain K_ij = gain."""
  dt: float = 0.01
  """Integration step in seconds."""
  episode_length: int = 1000
  """Steps per episode before `done`."""
  max_speed: float = 0.0
  """Clip each robot's speed |u_i| to this; 0 means no clipping."""
  init_radius: float = 1.0
  """Initial positions are uniform in the square [-init_radius, init_radius]^2."""
  edge_prob: float = 0.3
  """Edge probability of the `random` (connected Erdos-Renyi) topology."""
  comm_radius: float = 1.0
  """Communication radius of the `disk` topology (its graph is recomputed every step)."""
  weighted: bool = False
  """Draw edge weights from `weight_range` (disk: 1 - distance / comm_radius) instead of 1."""
  weight_range: tuple[float, float] = (0.5, 1.5)
  """Range of random edge weights when `weighted`."""
  consensus_eps: float = 0.01
  """Consensus is reached once disagreement <= consensus_eps * initial disagreement, and stays so: the
  consensus time is the first step from which it holds to the episode's end."""
  control_cost: float = 0.01
  """Reward = -disagreement - control_cost * mean_i |u_i|^2."""

  def __post_init__(self):
    names = (self.topology,) if isinstance(self.topology, str) else tuple(self.topology)
    check(len(names) > 0, "consensus: topology must name at least one topology")
    for name in names:
      check(name in topo.TOPOLOGIES,
            f"consensus: unknown topology '{name}'; valid choices: {', '.join(topo.TOPOLOGIES)}")
    check(int(self.num_robots) == self.num_robots and self.num_robots >= 2,
          f"consensus: num_robots must be an integer >= 2, got {self.num_robots}")
    check(self.dt > 0, f"consensus: dt must be > 0, got {self.dt}")
    check(self.gain > 0, f"consensus: gain must be > 0, got {self.gain}")
    check(self.episode_length >= 1, f"consensus: episode_length must be >= 1, got {self.episode_length}")
    check(self.max_speed >= 0, f"consensus: max_speed must be >= 0 (0 = no clipping), got {self.max_speed}")
    check(self.init_radius > 0, f"consensus: init_radius must be > 0, got {self.init_radius}")
    check(0.0 <= self.edge_prob <= 1.0, f"consensus: edge_prob must be in [0, 1], got {self.edge_prob}")
    check(self.comm_radius > 0, f"consensus: comm_radius must be > 0, got {self.comm_radius}")
    check(len(self.weight_range) == 2 and 0 < self.weight_range[0] <= self.weight_range[1],
          f"consensus: weight_range must be (low, high) with 0 < low <= high, got {self.weight_range}")
    check(0 < self.consensus_eps < 1, f"consensus: consensus_eps must be in (0, 1), got {self.consensus_eps}")
    check(self.control_cost >= 0, f"consensus: control_cost must be >= 0, got {self.control_cost}")
    for name in ("dt", "gain", "init_radius", "comm_radius", "control_cost"):  # inf passes the checks above
      check(math.isfinite(getattr(self, name)), f"consensus: {name} must be finite, got {getattr(self, name)}")
    check(math.isfinite(self.weight_range[1]), f"consensus: weight_range must be finite, got {self.weight_range}")
    object.__setattr__(self, "num_robots", int(self.num_robots))
    object.__setattr__(self, "topology", names if len(names) > 1 else names[0])

  @property
  def topologies(self) -> tuple[str, ...]:
    return (self.topology,) if isinstance(self.topology, str) else self.topology


@struct.dataclass
class SwarmState:
  """The simulator's state (State.pipeline_state) of one env.

  positions [N, 2]; adjacency [N, N] (weighted, zero diagonal); labels [N] int32 connected-component
  label of each robot in the graph the episode started with; topology int32 index into the config's
  topologies. Disagreement is measured within those groups for the whole episode: on a disk graph the
  edges follow the robots but the groups do not, so pushing robots out of range cannot read as consensus.
  """

  positions: jax.Array
  adjacency: jax.Array
  labels: jax.Array
  topology: jax.Array


def local_offsets(positions: jax.Array, adjacency: jax.Array) -> jax.Array:
  """sum_j A_ij (p_j - p_i) for each robot: [N, 2]."""
  neighbour_sum = jnp.matmul(adjacency, positions, precision=_HIGHEST)
  return neighbour_sum - jnp.sum(adjacency, axis=1, keepdims=True) * positions


def component_means(positions: jax.Array, labels: jax.Array | None) -> jax.Array:
  """Mean position of each robot's connected component [N, 2]; labels None means one component."""
  if labels is None:
    return jnp.broadcast_to(jnp.mean(positions, axis=0), positions.shape)
  same = (labels[:, None] == labels[None, :]).astype(positions.dtype)
  return jnp.matmul(same, positions, precision=_HIGHEST) / jnp.sum(same, axis=1, keepdims=True)


def disagreement(positions: jax.Array, labels: jax.Array | None) -> jax.Array:
  """Max distance of a robot to its connected component's mean (scalar)."""
  return jnp.max(jnp.linalg.norm(positions - component_means(positions, labels), axis=-1))


def seed_stop_quantity(positions: jax.Array) -> jax.Array:
  """Seed 000's stopping quantity d = sum_j |(x_1 - x_j) + (y_1 - y_j)| (robot 1 is index 0)."""
  diff = positions[0] - positions
  return jnp.sum(jnp.abs(diff[:, 0] + diff[:, 1]))


class ConsensusEnv(Env):
  """Vectorizable swarm: `jax.vmap(env.reset)(keys)`, `jax.vmap(env.step)(states, actions)`."""

  def __init__(self, config: ConsensusConfig):
    self.config = config
    self._names = config.topologies
    # Static specializations: skip component bookkeeping when every graph is connected by
    # construction, and skip the per-step disk rebuild when no env can be a disk graph.
    self._connected = all(name in topo.CONNECTED for name in self._names)
    self._has_disk = "disk" in self._names

  # -- properties shared with the creatures --------------------------------------------------------
  @property
  def num_robots(self) -> int:
    return self.config.num_robots

  @property
  def dt(self) -> float:
    return self.config.dt

  @property
  def gain(self) -> float:
    return self.config.gain

  @property
  def action_size(self) -> int:
    return 2 * self.config.num_robots

  @property
  def observation_size(self) -> int:
    return 2 * self.config.num_robots

  @property
  def has_expert(self) -> bool:
    return True

  @property
  def node_feature_size(self) -> int:
    return 2

  @property
  def actuator_nodes(self) -> np.ndarray:
    """Node owning each entry of the flat action [2N]: robot i drives entries 2i (x) and 2i + 1 (y)."""
    return np.repeat(np.arange(self.config.num_robots), 2)

  @property
  def actuator_slots(self) -> np.ndarray:
    """Which of its node's outputs each action entry is: 0 for x, 1 for y."""
    return np.tile(np.arange(2), self.config.num_robots)

  @property
  def episode_length(self) -> int:
    return self.config.episode_length

  # -- graph construction --------------------------------------------------------------------------
  def _graph(self, key: jax.Array, positions: jax.Array, topology: jax.Array) -> jax.Array:
    cfg, n = self.config, self.config.num_robots
    k_graph, k_weights = jax.random.split(key)
    builders = {
      "complete": lambda k, p: topo.complete(k, n),
      "cycle": lambda k, p: topo.cycle(k, n),
      "line": lambda k, p: topo.line(k, n),
      "random": lambda k, p: topo.random(k, n, cfg.edge_prob),
      "weak": lambda k, p: topo.weak(k, n),
      "disk": lambda k, p: topo.disk(p, cfg.comm_radius),
    }
    branches = [builders[name] for name in self._names]
    if len(branches) == 1:
      adjacency = branches[0](k_graph, positions)
    else:
      adjacency = jax.lax.switch(topology, branches, k_graph, positions)
    if cfg.weighted:
      weighted = topo.random_weights(k_weights, adjacency, *cfg.weight_range)
      if self._has_disk:
        disk_w = topo.disk_weights(positions, adjacency, cfg.comm_radius)
        weighted = jnp.where(self._is_disk(topology), disk_w, weighted)
      adjacency = weighted
    return adjacency

  def _is_disk(self, topology: jax.Array) -> jax.Array:
    # A mask, not names.index: a topology list may name "disk" more than once (to draw it more often).
    return jnp.asarray([name == "disk" for name in self._names])[topology]

  def _labels(self, adjacency: jax.Array) -> jax.Array:
    if self._connected:
      return jnp.zeros((self.config.num_robots,), jnp.int32)
    return topo.component_labels(adjacency)

  def _obs(self, s: SwarmState) -> dict[str, jax.Array]:
    return {
      "state": s.positions.reshape(-1),
      "nodes": local_offsets(s.positions, s.adjacency),
      "adjacency": s.adjacency,
    }

  def _disagreement(self, s: SwarmState) -> jax.Array:
    return disagreement(s.positions, None if self._connected else s.labels)

  # -- the interface -------------------------------------------------------------------------------
  def reset(self, key: jax.Array) -> State:
    cfg = self.config
    key, k_pos, k_topo, k_graph = jax.random.split(key, 4)
    positions = jax.random.uniform(k_pos, (cfg.num_robots, 2), minval=-cfg.init_radius,
                                   maxval=cfg.init_radius)
    topology = jax.random.randint(k_topo, (), 0, len(self._names))
    adjacency = self._graph(k_graph, positions, topology)
    s = SwarmState(positions, adjacency, self._labels(adjacency), topology)
    dis = self._disagreement(s)
    zero = jnp.zeros(())
    metrics = {
      "disagreement": dis, "d": seed_stop_quantity(positions), "consensus_time": -jnp.ones(()),
      "control": zero,
    }
    info = {"rng": key, "steps": jnp.zeros((), jnp.int32), "init_disagreement": dis,
            "consensus_time": -jnp.ones(()), "truncation": zero}
    return State(s, self._obs(s), zero, zero, metrics, info)

  def expert_action(self, state: State) -> jax.Array:
    """Seed 000 eq. (5): u_i = -gain * sum_j A_ij (p_i - p_j). Returns [N, 2].

    That sum is exactly the observation `nodes` of this state, so it is reused rather than
    recomputed (one [N, N] @ [N, 2] product per step instead of two)."""
    return self.config.gain * state.obs["nodes"]

  def positions(self, state: State) -> jax.Array:
    """Robot positions [N, 2]."""
    return state.pipeline_state.positions

  def step(self, state: State, action: jax.Array) -> State:
    """Advance all robots by dt. action: [N, 2] or flat [2N]."""
    cfg, s = self.config, state.pipeline_state
    u = jnp.reshape(action, (cfg.num_robots, 2))
    if cfg.max_speed > 0:
      speed = jnp.linalg.norm(u, axis=-1, keepdims=True)
      u = u * jnp.minimum(1.0, cfg.max_speed / jnp.maximum(speed, 1e-12))
    positions = s.positions + cfg.dt * u
    adjacency = s.adjacency
    if self._has_disk:  # the proximity graph follows the robots (its reset components, s.labels, do not)
      is_disk = self._is_disk(s.topology)
      disk_adj = topo.disk(positions, cfg.comm_radius)
      if cfg.weighted:
        disk_adj = topo.disk_weights(positions, disk_adj, cfg.comm_radius)
      adjacency = jnp.where(is_disk, disk_adj, adjacency)
    s = s.replace(positions=positions, adjacency=adjacency)

    steps = state.info["steps"] + 1
    dis = self._disagreement(s)
    control = jnp.mean(jnp.sum(u**2, axis=-1))
    # <=: a swarm that starts in consensus (one robot per group) has reached it. The time restarts
    # whenever the disagreement rises above the threshold again, so it is the time from which consensus
    # held (not a first dip that a controller could overshoot out of; the expert's decay is monotone).
    reached = dis <= cfg.consensus_eps * state.info["init_disagreement"]
    prev = state.info["consensus_time"]
    consensus_time = jnp.where(reached, jnp.where(prev < 0, steps * cfg.dt, prev), -1.0)
    finite = jnp.all(jnp.isfinite(positions))
    init = state.info["init_disagreement"]
    # A swarm that blew up scores as if it stayed at its initial disagreement for the rest of the
    # episode: a reward of 0 there (every other reward is <= 0) would make blowing up the best ending,
    # and a disagreement of 0 (nan_to_num's) would read as perfect consensus.
    reward = jnp.where(finite, -dis - cfg.control_cost * control, -init * (cfg.episode_length - steps + 1))
    dis = jnp.where(finite, dis, init)
    timeout = steps >= cfg.episode_length
    done = (timeout | ~finite).astype(jnp.float32)
    metrics = {
      "disagreement": dis, "d": jnp.nan_to_num(seed_stop_quantity(positions)),
      "consensus_time": consensus_time, "control": jnp.nan_to_num(control),
    }
    # truncation: the episode hit its time limit (not a failure): PPO gives that step no advantage
    # rather than a target of its reward alone (losses.compute_gae).
    info = {**state.info, "steps": steps, "consensus_time": consensus_time,
            "truncation": (timeout & finite).astype(jnp.float32)}
    return state.replace(pipeline_state=s, obs=self._obs(s), reward=reward, done=done,
                         metrics=metrics, info=info)


def make_consensus_env(**overrides) -> ConsensusEnv:
  """`make_env("consensus", num_robots=N, topology=T, gain=k, dt=dt, ...)`."""
  return ConsensusEnv(build_config(ConsensusConfig, overrides, "consensus env"))
