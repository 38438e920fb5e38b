"""Centipede-like MJX creatures (seed 001 sections 5.2-5.3) with flat and graph observations.

The creature comes from `creatures.creature_xml` (S = num_legs / 2 torso segments, J hinges per leg).
One env is unbatched: `jax.vmap` its `reset`/`step`. `State.pipeline_state` is the `mjx.Data`.

Graph: one node per torso segment and one per leg joint, N = S + num_legs * J, in this order:
  nodes 0..S-1        torso segments, head first
  nodes S..N-1        leg joints in actuator order (leg 0 joints 0..J-1, leg 1, ...)
Edges follow the kinematic tree, both directions: segment i - segment i + 1, segment - hip of each
of its legs, joint k - joint k + 1 of a leg; so E = 2 (N - 1). Every node has the same features
(F = NODE_FEATURES), zero where a feature does not belong to its kind, so one graph policy runs on
any leg count:
  0 is_torso, 1 is_joint, 2 position along the body in [0, 1] (head 0), 3 side (+1 left, -1 right,
  0 torso), 4 joint depth (k + 1) / J, 5 joint angle, 6 joint velocity (torso nodes: their torso
  hinge, if any), 7 segment height, 8-10 world up axis in the segment frame (orientation),
  11-13 segment linear velocity and 14-16 angular velocity, both in the segment frame.
Each actuator is driven by output slot 0 of its joint's node (`actuator_nodes`, `actuator_slots`).

Observations (`State.obs`), a dict (or just the `state` array with `flat_obs`, for Brax's trainers):
  state  [nq - 2 + nv]  qpos without the torso's x, y, then qvel (Brax ant's layout)
  nodes  [N, F]         the node features above
Segment heights/orientations/velocities come from the kinematics of the last physics substep's start
(MuJoCo's mj_step leaves them one `timestep` behind qpos): cheaper than an extra forward pass.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io

import jax
import jax.numpy as jnp
import jraph
import mujoco
import numpy as np

# mujoco.mjx prints "Failed to import warp" on every import where the optional Warp backend is not
# installed; we never use that backend, so keep the message off the user's terminal.
with contextlib.redirect_stdout(io.StringIO()):
  from mujoco import mjx

from mjx_graphrl.config import build_config, check
from mjx_graphrl.envs.base import Env, State
from mjx_graphrl.envs.creatures import CreatureSpec, creature_xml, leg_joint_name, valid_num_legs

NODE_FEATURES = 17
REWARD_TERMS = ("forward", "ctrl", "contact", "healthy")
JACOBIANS = {"auto": mujoco.mjtJacobian.mjJAC_AUTO, "dense": mujoco.mjtJacobian.mjJAC_DENSE,
             "sparse": mujoco.mjtJacobian.mjJAC_SPARSE}


@dataclasses.dataclass(frozen=True)
class LeggedConfig:
  """Settings of a legged creature; `make_env("legged6", **overrides)` replaces any of them."""

  num_legs: int = 6
  """Total legs (even, >= 4): num_legs / 2 torso segments."""
  joints_per_leg: int = 2
  """Hinges per leg: 1 hip only, 2 hip + knee, more = multi-joint legs."""
  torso_joints: bool = False
  """Passive yaw hinges between torso segments (off: a rigid torso, one MJCF body: fewer DoF and a
  shallower body tree, faster)."""
  torso_contacts: bool = False
  """Torso spheres collide with the floor too (off: feet only, as Brax's ant)."""
  gear: float = 30.0
  """Motor gear: torque = gear * action, action clipped to [-1, 1] by the ctrlrange."""
  timestep: float = 0.01
  """Physics timestep in seconds."""
  frame_skip: int = 5
  """Physics steps per env step: dt = timestep * frame_skip."""
  solver_iterations: int = 1
  """Newton solver iterations per physics step."""
  ls_iterations: int = 4
  """Line-search iterations per Newton iteration."""
  jacobian: str = "auto"
  """Mass matrix and constraint Jacobian layout: dense, sparse, or auto (MJX: sparse from 60 DoF or on
  a TPU, else dense). The same physics either way (up to float rounding); only the speed differs."""
  episode_length: int = 1000
  """Env steps before `done` (with info["truncation"] = 1); under Brax's training wrappers theirs applies
  instead (their `episode_length`)."""
  forward_reward_weight: float = 1.0
  """Weight of the head's forward (+x) velocity."""
  ctrl_cost_weight: float = 4.0
  """Control cost = weight * mean_a(action_a^2): a mean, so it does not grow with the leg count
  (4.0 equals Brax ant's 0.5 * sum over its 8 actuators)."""
  contact_cost_weight: float = 5e-4
  """Contact cost = weight * sum over contacts of min(normal force, contact_force_max)^2."""
  contact_force_max: float = 1.0
  """Clip of each contact's normal force in the contact cost (Gymnasium Ant's clip)."""
  healthy_reward: float = 1.0
  """Reward per step of the episode, the step whose head leaves the healthy band (and ends it) included,
  as Brax's ant pays it."""
  healthy_z_range: tuple[float, float] = (0.2, 1.0)
  """The episode ends when the head's height leaves [low, high]."""
  reset_noise_scale: float = 0.1
  """Joint angles get U(-s, s) noise at reset, all velocities N(0, s^2)."""
  randomize_mass: float = 0.0
  """Domain randomization: each body's mass and inertia scaled by U(1 - r, 1 + r) per episode (drawn at
  reset: under Brax's own trainer, whose auto-reset restores each env's first state, once per env). The
  constraint solver's softness keeps the nominal masses' inverse weights (MJX's body_invweight0 and
  dof_invweight0, which MuJoCo computes once, at qpos0, when it compiles the model)."""
  randomize_friction: float = 0.0
  """Domain randomization: the feet's sliding friction scaled by U(1 - r, 1 + r) per episode (as mass)."""
  flat_obs: bool = False
  """obs is just the flat state array [obs_dim], no dict: Brax's trainers need this (their observation
  normalizer takes only 1-D observation leaves, so `nodes` [N, F] would break it)."""

  def __post_init__(self):
    check(valid_num_legs(self.num_legs), f"legged: num_legs must be an even integer >= 4, got {self.num_legs}")
    check(isinstance(self.joints_per_leg, (int, np.integer)) and self.joints_per_leg >= 1,
          f"legged: joints_per_leg must be an integer >= 1, got {self.joints_per_leg}")
    check(self.gear > 0, f"legged: gear must be > 0, got {self.gear}")
    check(self.timestep > 0, f"legged: timestep must be > 0, got {self.timestep}")
    check(self.frame_skip >= 1, f"legged: frame_skip must be >= 1, got {self.frame_skip}")
    check(self.solver_iterations >= 1, f"legged: solver_iterations must be >= 1, got {self.solver_iterations}")
    check(self.ls_iterations >= 1, f"legged: ls_iterations must be >= 1, got {self.ls_iterations}")
    check(self.jacobian in JACOBIANS,
          f"legged: unknown jacobian '{self.jacobian}'; valid choices: {', '.join(JACOBIANS)}")
    check(self.episode_length >= 1, f"legged: episode_length must be >= 1, got {self.episode_length}")
    for name in ("ctrl_cost_weight", "contact_cost_weight", "contact_force_max", "reset_noise_scale"):
      check(getattr(self, name) >= 0, f"legged: {name} must be >= 0, got {getattr(self, name)}")
    # (contact_force_max may be inf: no clipping; an infinite weight would make every reward -inf or NaN)
    for name in ("forward_reward_weight", "healthy_reward", "ctrl_cost_weight", "contact_cost_weight",
                 "reset_noise_scale"):
      check(np.isfinite(getattr(self, name)), f"legged: {name} must be finite, got {getattr(self, name)}")
    check(len(self.healthy_z_range) == 2 and 0 <= self.healthy_z_range[0] < self.healthy_z_range[1],
          f"legged: healthy_z_range must be (low, high) with 0 <= low < high, got {self.healthy_z_range}")
    for name in ("randomize_mass", "randomize_friction"):
      check(0 <= getattr(self, name) < 1, f"legged: {name} must be in [0, 1), got {getattr(self, name)}")
    object.__setattr__(self, "num_legs", int(self.num_legs))
    object.__setattr__(self, "joints_per_leg", int(self.joints_per_leg))
    object.__setattr__(self, "healthy_z_range", tuple(float(z) for z in self.healthy_z_range))

  def spec(self) -> CreatureSpec:
    """The body plan and physics options the MJCF is generated from."""
    return CreatureSpec(num_legs=self.num_legs, joints_per_leg=self.joints_per_leg,
                        torso_joints=self.torso_joints, torso_contacts=self.torso_contacts, gear=self.gear,
                        timestep=self.timestep, iterations=self.solver_iterations,
                        ls_iterations=self.ls_iterations)


def kinematic_graph(spec: CreatureSpec) -> tuple[np.ndarray, np.ndarray]:
  """Undirected tree edges (parent node, child node) [N - 1] of the creature's kinematic tree.

  Segment i - 1 is the parent of segment i, segment s of the hips of legs 2s and 2s + 1, and joint k
  of a leg of its joint k + 1. This is the MJCF body tree where every segment is a body of its own
  (`torso_joints`); a rigid torso is one MJCF body, but keeps its segment chain here."""
  S, J = spec.num_segments, spec.joints_per_leg
  hips = S + J * np.arange(spec.num_legs)
  parents = [np.arange(S - 1), np.arange(spec.num_legs) // 2]
  children = [np.arange(1, S), hips]
  for k in range(1, J):
    parents.append(hips + k - 1)
    children.append(hips + k)
  return np.concatenate(parents).astype(np.int32), np.concatenate(children).astype(np.int32)


class LeggedEnv(Env):
  """Vectorizable MJX creature: `jax.vmap(env.reset)(keys)`, `jax.vmap(env.step)(states, actions)`."""

  def __init__(self, config: LeggedConfig):
    self.config = config
    spec = config.spec()
    self.spec = spec
    self.xml = creature_xml(spec)
    self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
    self.mj_model.opt.jacobian = JACOBIANS[config.jacobian]
    self.mjx_model = mjx.put_model(self.mj_model)
    m = self.mj_model
    S, L, J = spec.num_segments, spec.num_legs, spec.joints_per_leg

    leg_joints = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, leg_joint_name(leg, k))
                           for leg in range(L) for k in range(J)])
    self._leg_qpos = m.jnt_qposadr[leg_joints]
    self._leg_dof = m.jnt_dofadr[leg_joints]
    # Segment i is the site seg{i}, on body seg{i} (torso_joints) or on the one torso body seg0.
    self._seg_sites = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"seg{i}") for i in range(S)])
    self._seg_bodies = m.site_bodyid[self._seg_sites]
    torso_joint = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"torso{i}") for i in range(S)])
    self._torso_has_joint = (torso_joint >= 0).astype(np.float32)
    self._torso_qpos = np.where(torso_joint >= 0, m.jnt_qposadr[np.maximum(torso_joint, 0)], 0)
    self._torso_dof = np.where(torso_joint >= 0, m.jnt_dofadr[np.maximum(torso_joint, 0)], 0)
    self._hinge_qpos = np.arange(7, m.nq)  # every hinge after the free joint, for reset noise

    joint_to_node = {int(j): S + n for n, j in enumerate(leg_joints)}
    self._actuator_nodes = np.array([joint_to_node[int(j)] for j in m.actuator_trnid[:, 0]], np.int32)
    parents, children = kinematic_graph(spec)
    senders = np.concatenate([parents, children])
    receivers = np.concatenate([children, parents])
    self._graph = jraph.GraphsTuple(
      nodes=None, edges=None, senders=senders, receivers=receivers, globals=None,
      n_node=np.array([S + L * J], np.int32), n_edge=np.array([senders.size], np.int32))

    # The constant columns of the node features (kind, place along the body, side, depth).
    along = np.arange(S) / max(S - 1, 1)
    leg, leg_k = np.divmod(np.arange(L * J), J)
    leg_seg, leg_side = leg // 2, np.where(leg % 2 == 0, 1.0, -1.0)
    static = np.zeros((S + L * J, 5), np.float32)
    static[:S, 0], static[:S, 2] = 1.0, along
    static[S:, 1], static[S:, 2], static[S:, 3] = 1.0, along[leg_seg], leg_side
    static[S:, 4] = (leg_k + 1) / J
    self._static_features = static

    # Contact rows of the constraint vector: fixed in MJX (every possible contact has its rows).
    data0 = mjx.make_data(self.mjx_model)
    contact = data0._impl.contact
    dim = np.asarray(contact.dim)
    rows = 2 * (dim - 1)  # pyramidal cone: 2 (condim - 1) rows per contact
    check(np.all(rows == rows[0]) if rows.size else True, "legged: contacts must share one condim")
    self._contact_rows = (np.asarray(contact.efc_address)[:, None] + np.arange(rows[0] if rows.size else 0))
    self._data0 = data0
    self._foot_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"foot{leg}") for leg in range(L)])
    self._floor_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")

  # -- properties ----------------------------------------------------------------------------------
  @property
  def action_size(self) -> int:
    return int(self.mj_model.nu)

  @property
  def observation_size(self) -> int:
    return int(self.mj_model.nq - 2 + self.mj_model.nv)

  @property
  def num_legs(self) -> int:
    return self.spec.num_legs

  @property
  def num_nodes(self) -> int:
    return int(self._graph.n_node[0])

  @property
  def node_feature_size(self) -> int:
    return NODE_FEATURES

  @property
  def graph(self) -> jraph.GraphsTuple:
    """The static kinematic tree: senders/receivers [2 (N - 1)] numpy int32, both directions."""
    return self._graph

  @property
  def actuator_nodes(self) -> np.ndarray:
    """Node driving each actuator [A], in actuator order."""
    return self._actuator_nodes

  @property
  def actuator_slots(self) -> np.ndarray:
    """Output slot of its node that drives each actuator [A]: one output per joint node, so all 0."""
    return np.zeros(self.action_size, np.int32)

  @property
  def episode_length(self) -> int:
    return self.config.episode_length

  @property
  def dt(self) -> float:
    return self.config.timestep * self.config.frame_skip

  @property
  def backend(self) -> str:
    return "mjx"

  # -- internals -----------------------------------------------------------------------------------
  def _randomize(self, key: jax.Array) -> dict[str, jax.Array]:
    """Per-episode scales of body masses [nbody] and geom friction [ngeom] (1 where not randomized)."""
    cfg, m = self.config, self.mj_model
    k_mass, k_fric = jax.random.split(key)
    out = {}
    if cfg.randomize_mass > 0:
      r = cfg.randomize_mass
      out["mass_scale"] = jax.random.uniform(k_mass, (m.nbody,), minval=1 - r, maxval=1 + r)
    if cfg.randomize_friction > 0:
      r = cfg.randomize_friction
      scale = jnp.ones((m.ngeom,)).at[self._foot_geoms].set(
        jax.random.uniform(k_fric, (self.num_legs,), minval=1 - r, maxval=1 + r))
      # A contact takes the larger friction of its two geoms: lowering the floor's to the smallest
      # possible draw makes each foot's own (scaled) friction the one that acts, below 1 too.
      out["friction_scale"] = scale.at[self._floor_geom].set(1 - r)
    return out

  def _model(self, info: dict) -> mjx.Model:
    """The mjx model of this env: the shared one, with this episode's randomized fields if any."""
    mx = self.mjx_model
    if "mass_scale" in info:
      s = info["mass_scale"]
      mx = mx.replace(body_mass=mx.body_mass * s, body_inertia=mx.body_inertia * s[:, None])
    if "friction_scale" in info:
      mx = mx.replace(geom_friction=mx.geom_friction.at[:, 0].multiply(info["friction_scale"]))
    return mx

  def _nodes(self, d: mjx.Data) -> jax.Array:
    """Node features [N, F] (layout in the module docstring)."""
    b, site = self._seg_bodies, self._seg_sites
    rot = d.site_xmat[site]                                     # [S, 3, 3] segment -> world
    pos = d.site_xpos[site]                                     # [S, 3] segment centres
    com = d.subtree_com[self.mj_model.body_rootid[b]]
    ang, lin = d.cvel[b, :3], d.cvel[b, 3:]                     # of its body, about the root's subtree com
    lin = lin + jnp.cross(ang, pos - com)                       # velocity of the segment centre
    to_local = lambda v: jnp.einsum("sji,sj->si", rot, v)       # R^T v
    torso = jnp.concatenate([
      (d.qpos[self._torso_qpos] * self._torso_has_joint)[:, None],
      (d.qvel[self._torso_dof] * self._torso_has_joint)[:, None],
      pos[:, 2:3], rot[:, 2, :], to_local(lin), to_local(ang)], axis=-1)
    joints = jnp.concatenate([
      d.qpos[self._leg_qpos][:, None], d.qvel[self._leg_dof][:, None],
      jnp.zeros((self._leg_qpos.size, 10))], axis=-1)
    dynamic = jnp.concatenate([torso, joints], axis=0)
    return jnp.concatenate([jnp.asarray(self._static_features), dynamic], axis=-1)

  def _obs(self, d: mjx.Data) -> dict[str, jax.Array] | jax.Array:
    state = jnp.concatenate([d.qpos[2:], d.qvel])
    return state if self.config.flat_obs else {"state": state, "nodes": self._nodes(d)}

  def _contact_forces(self, d: mjx.Data) -> jax.Array:
    """Normal force of every possible contact [ncon] (0 where not touching)."""
    if self._contact_rows.size == 0:
      return jnp.zeros((0,))
    return jnp.sum(d._impl.efc_force[self._contact_rows], axis=-1)

  # -- the interface -------------------------------------------------------------------------------
  def reset(self, key: jax.Array) -> State:
    cfg, m = self.config, self.mj_model
    key, k_q, k_qd, k_dr = jax.random.split(key, 4)
    s = cfg.reset_noise_scale
    qpos = jnp.asarray(m.qpos0).at[self._hinge_qpos].add(
      jax.random.uniform(k_q, (self._hinge_qpos.size,), minval=-s, maxval=s))
    qvel = s * jax.random.normal(k_qd, (m.nv,))
    dr = self._randomize(k_dr)
    mx = self._model(dr)
    # Positions and velocities only: mjx.step recomputes everything else from qpos/qvel.
    d = self._data0.replace(qpos=qpos, qvel=qvel)
    d = mjx.com_vel(mx, mjx.com_pos(mx, mjx.kinematics(mx, d)))
    zero = jnp.zeros(())
    metrics = {f"reward/{name}": zero for name in REWARD_TERMS}
    metrics.update(x_position=qpos[0], x_velocity=zero, height=qpos[2])
    # step_count, not Brax's "steps" (Brax's EpisodeWrapper adds to that key too, so sharing it counted each
    # step twice under Brax's trainer); the name sorts where "steps" did, so older checkpoints still restore.
    info = {"rng": key, "step_count": jnp.zeros((), jnp.int32), "truncation": zero, **dr}
    return State(d, self._obs(d), zero, zero, metrics, info)

  def step(self, state: State, action: jax.Array) -> State:
    """Advance `frame_skip` physics steps. action: [A] in actuator order, in [-1, 1]."""
    if jnp.shape(action) != (self.action_size,):  # MJX would broadcast a [1] or [] action to every actuator
      raise ValueError(f"legged: step: action must have shape ({self.action_size},) (vmap over envs), "
                       f"got {jnp.shape(action)}")
    cfg = self.config
    mx = self._model(state.info)
    d0 = state.pipeline_state
    d = d0.replace(ctrl=action)
    d = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=cfg.frame_skip)[0]

    # A non-finite action counts too: MJX clamps an inf to the ctrlrange (the state stays finite), but its
    # control cost would be -inf.
    finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel)) & jnp.all(jnp.isfinite(action))
    z = d.qpos[2]
    low, high = cfg.healthy_z_range
    healthy = (z >= low) & (z <= high)
    velocity = (d.qpos[0] - d0.qpos[0]) / self.dt
    terms = {
      "forward": cfg.forward_reward_weight * velocity,
      "ctrl": -cfg.ctrl_cost_weight * jnp.mean(jnp.square(action)),
      "contact": -cfg.contact_cost_weight * jnp.sum(
        jnp.square(jnp.clip(self._contact_forces(d), 0.0, cfg.contact_force_max))),
      "healthy": cfg.healthy_reward * jnp.ones(()),
    }
    # A blown-up env must not poison the batch: zero its reward and metrics, and end it.
    terms = {k: jnp.where(finite, jnp.nan_to_num(v), 0.0) for k, v in terms.items()}
    reward = sum(terms.values())
    terminated = ~(finite & healthy)
    if "steps" in state.info:
      # Inside Brax's EpisodeWrapper (its reset adds "steps"; this env writes no such key), which counts the
      # steps and ends episodes at its own episode_length; Brax's auto-reset zeroes that count and no other,
      # so a time limit of this env's would never restart. Brax's alone applies.
      steps = state.info["steps"].astype(jnp.int32) + 1  # (Brax counts in floats; the carry keeps int32)
      timeout = jnp.zeros((), bool)
    else:
      steps = state.info["step_count"] + 1
      timeout = steps >= cfg.episode_length
    done = (terminated | timeout).astype(jnp.float32)
    # Start from the incoming metrics: wrappers (Brax's EvalWrapper) add keys that must carry through.
    metrics = {**state.metrics, **{f"reward/{k}": v for k, v in terms.items()}}
    metrics.update(x_position=jnp.where(finite, d.qpos[0], 0.0),
                   x_velocity=jnp.where(finite, jnp.nan_to_num(velocity), 0.0),
                   height=jnp.where(finite, z, 0.0))
    info = {**state.info, "step_count": steps, "truncation": (timeout & ~terminated).astype(jnp.float32)}
    return state.replace(pipeline_state=d, obs=self._obs(d), reward=reward, done=done,
                         metrics=metrics, info=info)


def make_legged_env(**overrides) -> LeggedEnv:
  """`make_env("legged6", num_legs=12, joints_per_leg=3, ...)`: any field of LeggedConfig."""
  return LeggedEnv(build_config(LeggedConfig, overrides, "legged env"))


def ensure_brax_compat() -> None:
  """Give jax `device_put_replicated` where it is missing (Brax 0.14.2's PPO calls it; newer jax
  dropped it). Replicates a pytree over `devices` with a leading device axis, as the original did."""
  if not hasattr(jax, "device_put_replicated"):
    def device_put_replicated(x, devices):
      return jax.pmap(lambda _: x, devices=devices)(np.arange(len(devices)))
    jax.device_put_replicated = device_put_replicated
