"""The creature generator and its registered creatures in C MuJoCo: cheap checks, no MJX compile."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_graphrl.envs import ENVS, make_env
from mjx_graphrl.envs.creatures import CreatureSpec, creature_xml
from mjx_graphrl.envs.legged import LeggedConfig
from mjx_graphrl.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
CREATURES = sorted(name for name in ENVS if name.startswith("legged"))


@pytest.fixture(scope="module", params=CREATURES)
def creature(request):
  return request.param, make_env(request.param)


def test_registered_creatures():
  assert CREATURES == ["legged10", "legged18", "legged6", "legged6_multijoint"]


def test_committed_xml_equals_generator(creature):
  name, env = creature
  committed = (ROOT / "assets" / f"{name}.xml").read_text()
  assert committed == creature_xml(env.config.spec()), (
    f"assets/{name}.xml is stale: regenerate it with python -m mjx_graphrl.envs.creatures")


def test_cli_writes_the_generator_output(tmp_path):
  out = tmp_path / "c.xml"
  cmd = [sys.executable, "-m", "mjx_graphrl.envs.creatures", "--legs", "8", "--joints-per-leg", "3",
         "--torso-joints", "--out", str(out)]
  ran = subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, text=True)
  assert ran.stdout == f"wrote {out}: 8 legs x 3 joints = 24 actuators\n"
  assert out.read_text() == creature_xml(CreatureSpec(num_legs=8, joints_per_leg=3, torso_joints=True))
  bad = subprocess.run(cmd[:4] + ["7"], check=False, cwd=ROOT, capture_output=True, text=True)
  assert bad.returncode == 2 and "even integer >= 4" in bad.stderr
  from mjx_graphrl.envs.creatures import main  # an --out that is a folder: one line, nothing written
  before = sorted(tmp_path.iterdir())
  assert main(["--out", str(tmp_path)]) == 2
  assert sorted(tmp_path.iterdir()) == before


def test_loads_in_c_and_mjx(creature):
  _, env = creature
  cfg, m = env.config, env.mj_model
  legs, joints = cfg.num_legs, cfg.joints_per_leg
  assert m.nu == env.action_size == legs * joints
  assert m.nv == 6 + legs * joints and m.nq == 7 + legs * joints
  assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON and m.opt.iterations == cfg.solver_iterations
  # Only feet touch the floor: every geom that may collide is a foot or the floor.
  colliding = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)
               if m.geom_contype[g] or m.geom_conaffinity[g]]
  assert sorted(colliding) == sorted(["floor"] + [f"foot{i}" for i in range(legs)])
  mx = mjx.put_model(m)
  assert mjx.make_data(mx).qpos.shape == (m.nq,)


def test_random_actions_in_c_stay_finite(creature):
  _, env = creature
  m = env.mj_model
  d = mujoco.MjData(m)
  rng = np.random.default_rng(0)
  for _ in range(1000):
    d.ctrl[:] = rng.uniform(-1, 1, m.nu)
    for _ in range(env.config.frame_skip):
      mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))


def test_graph_matches_kinematic_tree(creature):
  _, env = creature
  legs, joints = env.config.num_legs, env.config.joints_per_leg
  segments = legs // 2
  n = segments + legs * joints
  g = env.graph
  assert env.num_nodes == n and int(g.n_node[0]) == n
  assert g.senders.size == g.receivers.size == int(g.n_edge[0]) == 2 * (n - 1)  # a tree, both directions
  edges = set(zip(g.senders.tolist(), g.receivers.tolist()))
  assert all((r, s) in edges for s, r in edges)
  # Torso chain, each segment to its two hips, each joint to the next joint of its leg.
  expected = {(i, i + 1) for i in range(segments - 1)}
  for leg in range(legs):
    first = segments + leg * joints
    expected.add((leg // 2, first))
    expected |= {(first + k, first + k + 1) for k in range(joints - 1)}
  assert {(min(e), max(e)) for e in edges} == expected
  # Each actuator is driven by its own joint node, in actuator order.
  np.testing.assert_array_equal(env.actuator_nodes, segments + np.arange(legs * joints))
  np.testing.assert_array_equal(env.actuator_slots, np.zeros(legs * joints))
  for a in range(env.action_size):
    joint = env.mj_model.actuator_trnid[a, 0]
    leg, k = divmod(a, joints)
    assert mujoco.mj_id2name(env.mj_model, mujoco.mjtObj.mjOBJ_JOINT, joint) == f"leg{leg}_j{k}"


def test_any_even_leg_count_through_config():
  env = make_env("legged6", num_legs=12, joints_per_leg=1, torso_joints=True)
  assert env.action_size == 12 and env.num_nodes == 6 + 12
  assert env.mj_model.nv == 6 + 12 + 5  # five passive torso hinges
  assert env.observation_size == env.mj_model.nq - 2 + env.mj_model.nv


@pytest.mark.parametrize("overrides, message", [
  ({"num_legs": 7}, "even integer >= 4"),
  ({"num_legs": 2}, "even integer >= 4"),
  ({"num_legs": 6.5}, "num_legs must be an integer, got 6.5"),
  ({"joints_per_leg": 0}, "joints_per_leg must be an integer >= 1"),
  ({"frame_skip": 0}, "frame_skip"),
  ({"healthy_z_range": (1.0, 0.5)}, "healthy_z_range"),
  ({"randomize_mass": 1.5}, "randomize_mass"),
  ({"healthy_reward": float("nan")}, "healthy_reward must be finite"),
  ({"ctrl_cost_weight": float("inf")}, "ctrl_cost_weight must be finite"),
  ({"legs": 6}, "unknown legged env option"),
])
def test_bad_config_raises_config_error(overrides, message):
  with pytest.raises(ConfigError, match=message):
    make_env("legged6", **overrides)


def test_valid_num_legs_is_the_one_rule():
  """CreatureSpec, LeggedConfig and the benchmarks' centipede graph all ask valid_num_legs."""
  from mjx_graphrl.envs.creatures import valid_num_legs
  assert [n for n in range(12) if valid_num_legs(n)] == [4, 6, 8, 10]
  assert valid_num_legs(np.int64(18))  # a NumPy integer from a sweep is an integer
  assert not valid_num_legs(True) and not valid_num_legs(6.0)


def test_bad_spec_and_unknown_env():
  with pytest.raises(ConfigError, match="even integer"):
    CreatureSpec(num_legs=5)
  with pytest.raises(ConfigError, match="unknown env 'legged7'"):
    make_env("legged7")
  with pytest.raises(ConfigError):
    LeggedConfig(joints_per_leg=-1)


def _body_tree_graph(m: mujoco.MjModel, spec: CreatureSpec) -> set[tuple[int, int]]:
  """Graph edges read off the MJCF body tree: a segment body is its segment's node, a leg body its hinge's."""
  node = {int(m.site_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"seg{i}")]): i
          for i in range(spec.num_segments)}
  for n in range(spec.num_legs * spec.joints_per_leg):
    leg, k = divmod(n, spec.joints_per_leg)
    joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"leg{leg}_j{k}")
    node[int(m.jnt_bodyid[joint])] = spec.num_segments + n
  return {(node[int(m.body_parentid[b])], n) for b, n in node.items() if m.body_parentid[b] != 0}


def test_graph_is_the_body_tree_of_the_jointed_torso_and_the_rigid_torso_is_one_body():
  from mjx_graphrl.envs.legged import kinematic_graph

  jointed = CreatureSpec(num_legs=10, joints_per_leg=3, torso_joints=True)
  rigid = CreatureSpec(num_legs=10, joints_per_leg=3)
  m_j = mujoco.MjModel.from_xml_string(creature_xml(jointed))
  m_r = mujoco.MjModel.from_xml_string(creature_xml(rigid))
  parents, children = kinematic_graph(jointed)
  assert _body_tree_graph(m_j, jointed) == set(zip(parents.tolist(), children.tolist()))
  # The rigid torso is one body: the tree is 1 + joints_per_leg deep, whatever the leg count.
  depth = np.zeros(m_r.nbody, int)
  for b in range(1, m_r.nbody):
    depth[b] = depth[m_r.body_parentid[b]] + 1
  assert depth.max() == 1 + rigid.joints_per_leg and m_r.nbody == 2 + rigid.num_legs * rigid.joints_per_leg
  # ... yet the same creature: at zero torso angles every geom sits where the jointed one's does, and
  # it weighs the same.
  d_j, d_r = mujoco.MjData(m_j), mujoco.MjData(m_r)
  mujoco.mj_forward(m_j, d_j), mujoco.mj_forward(m_r, d_r)
  names = [mujoco.mj_id2name(m_r, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m_r.ngeom)]
  np.testing.assert_allclose(d_r.geom_xpos, [d_j.geom(n).xpos for n in names], atol=1e-12)
  np.testing.assert_allclose(m_r.body_subtreemass[1], m_j.body_subtreemass[1], rtol=1e-12)
