"""Every config file composes with Hydra and builds its dataclass: the YAML and the code agree."""

import dataclasses

import pytest
from conftest import ROOT
from hydra import compose, initialize_config_dir

from mjx_graphrl.algos.imitation import ImitationConfig
from mjx_graphrl.algos.ppo import PPOConfig
from mjx_graphrl.config import build_config
from mjx_graphrl.envs.consensus import ConsensusConfig
from mjx_graphrl.policies.consensus_net import ConsensusNetConfig
from mjx_graphrl.policies.gcn import GCNConfig
from mjx_graphrl.policies.mlp import MLPConfig
from mjx_graphrl.policies.recgcn import RecGCNConfig

CONFIGS = ROOT / "configs"
POLICY_CLASSES = {"gcn": GCNConfig, "recgcn": RecGCNConfig, "mlp": MLPConfig, "consensus": ConsensusNetConfig}
ALGO_CLASSES = {"imitation": ImitationConfig, "ppo": PPOConfig}


def composed(*overrides):
  with initialize_config_dir(str(CONFIGS), version_base=None):
    return compose("config", overrides=list(overrides))


def as_dict(node):
  from omegaconf import OmegaConf
  d = OmegaConf.to_container(node, resolve=True)
  return d.pop("name"), d


@pytest.mark.parametrize("policy", sorted(p.stem for p in (CONFIGS / "policy").glob("*.yaml")))
def test_policy_files_list_every_field(policy):
  from mjx_graphrl.policies import PRECISIONS

  name, fields = as_dict(composed(f"policy={policy}").policy)
  assert fields.pop("precision") in PRECISIONS  # make_policy's own setting, common to all policies
  cls = POLICY_CLASSES[name]
  assert set(fields) == {f.name for f in dataclasses.fields(cls)}
  build_config(cls, fields, name)


@pytest.mark.parametrize("algo", sorted(p.stem for p in (CONFIGS / "algo").glob("*.yaml")))
def test_algo_files_list_every_field(algo):
  name, fields = as_dict(composed(f"algo={algo}").algo)
  cls = ALGO_CLASSES[name]
  assert set(fields) == {f.name for f in dataclasses.fields(cls)}
  build_config(cls, fields, name)


@pytest.mark.parametrize("env", sorted(p.stem for p in (CONFIGS / "env").glob("*.yaml")))
def test_env_files_pick_defaults_and_list_every_field(env):
  cfg = composed(f"env={env}")
  name, fields = as_dict(cfg.env)
  if name == "consensus":
    assert set(fields) == {f.name for f in dataclasses.fields(ConsensusConfig)}
    assert (cfg.algo.name, cfg.policy.name) == ("imitation", "consensus")
  elif name.startswith("legged"):
    from mjx_graphrl.envs.legged import LeggedConfig
    assert set(fields) == {f.name for f in dataclasses.fields(LeggedConfig)} - {"flat_obs"}
    build_config(LeggedConfig, fields, name)
    assert (cfg.algo.name, cfg.policy.name) == ("ppo", "recgcn")
  else:
    assert (cfg.algo.name, cfg.policy.name) == ("ppo", "mlp")


def wrong_kind(kind):
  """A value no field of this annotation takes: text for numbers, switches and lists, a number for names."""
  return 3 if kind is str or "str |" in str(kind) else "abc"


def all_config_classes():
  from mjx_graphrl.envs.brax_adapter import BraxEnvConfig
  from mjx_graphrl.envs.legged import LeggedConfig
  from mjx_graphrl.render import RenderConfig
  return [*POLICY_CLASSES.values(), *ALGO_CLASSES.values(), ConsensusConfig, LeggedConfig, BraxEnvConfig,
          RenderConfig]


@pytest.mark.parametrize("cls", all_config_classes(), ids=lambda c: c.__name__)
def test_a_value_of_the_wrong_kind_is_named_before_the_config_is_built(cls):
  import typing

  from mjx_graphrl.errors import ConfigError

  kinds = typing.get_type_hints(cls)
  assert set(kinds) == {f.name for f in dataclasses.fields(cls)}
  for name, kind in kinds.items():
    value = wrong_kind(kind)
    with pytest.raises(ConfigError, match=f"^x: {name} must be .*, got {value!r}$"):
      build_config(cls, {name: value}, "x")
  for name in [n for n, kind in kinds.items() if kind is bool]:  # 0/1 or a word are not switches
    for value in (1, "yes"):
      with pytest.raises(ConfigError, match=f"^x: {name} must be true or false"):
        build_config(cls, {name: value}, "x")


def test_numbers_of_either_kind_and_lists_pass_the_kind_check():
  import numpy as np

  cfg = build_config(ConsensusConfig, {"num_robots": np.int64(8), "gain": 2, "weight_range": [1, 2.0],
                                       "topology": ["random", "disk"], "weighted": np.bool_(True)}, "x")
  assert (cfg.num_robots, cfg.gain, cfg.weight_range, cfg.topology) == (8, 2, (1, 2.0), ("random", "disk"))
  with pytest.raises(Exception, match="must be a list of 2 numbers"):
    build_config(ConsensusConfig, {"weight_range": [1, 2, 3]}, "x")


@pytest.mark.parametrize("cls", all_config_classes(), ids=lambda c: c.__name__)
def test_whole_floats_for_integers_come_out_as_ints(cls):
  """8.0 passes the kind check of an int field; it used to reach flax shapes and range() as a float."""
  import typing

  kinds = typing.get_type_hints(cls)
  fields = {f.name: f for f in dataclasses.fields(cls)}
  ints = [n for n, k in kinds.items() if k is int or (typing.get_origin(k) is not tuple and int in typing.get_args(k))]
  for name in ints:
    default = fields[name].default
    value = float(default) if isinstance(default, int) and not isinstance(default, bool) else 3.0
    got = getattr(build_config(cls, {name: value}, "x"), name)
    assert type(got) is int and got == value, (name, got)
  tuples = [n for n, k in kinds.items() if typing.get_origin(k) is tuple and typing.get_args(k)[:1] == (int,)]
  for name in tuples:
    got = getattr(build_config(cls, {name: [8.0, 4.0]}, "x"), name)
    assert got == (8, 4) and all(type(v) is int for v in got), (name, got)


@pytest.mark.parametrize("name,overrides", [("gcn", {"hidden_size": 8.0, "num_layers": 2.0}),
                                            ("recgcn", {"hidden_size": 8.0, "k": 2.0}),
                                            ("consensus", {"hidden_sizes": [8.0]})])
def test_graph_policies_take_whole_floats_for_sizes(name, overrides):
  import jax

  from mjx_graphrl.envs import make_env
  from mjx_graphrl.policies import make_policy

  env = make_env("consensus", num_robots=4)
  policy = make_policy(name, env, **overrides)
  state = env.reset(jax.random.PRNGKey(0))
  params = policy.init(jax.random.PRNGKey(1), state.obs)
  _, out = policy.apply(params, state.obs, policy.initial_hidden())
  assert out.mean.shape == (env.action_size,)


@pytest.mark.parametrize("env", sorted(p.stem for p in (CONFIGS / "env").glob("*.yaml")))
def test_env_label_names_what_overrides_change(env):
  from mjx_graphrl.envs import env_label

  name, fields = as_dict(composed(f"env={env}").env)
  assert env_label(name, fields) == name  # each preset agrees with what its registered name fixes
  if name.startswith("legged"):
    _, fields = as_dict(composed(f"env={env}", "env.num_legs=12").env)
    assert env_label(name, fields) == f"{name}-num_legs=12"
    joints = 2 if name == "legged6_multijoint" else 3  # (legged6 with 3 joints a leg was labelled legged6)
    _, fields = as_dict(composed(f"env={env}", f"env.joints_per_leg={joints}").env)
    assert env_label(name, fields) == f"{name}-joints_per_leg={joints}"


def test_thesis_preset_sets_the_seed_001_table():
  cfg = composed("env=legged18", "algo=ppo_thesis")
  a = cfg.algo
  assert (a.gamma, a.learning_rate, a.clip_eps, a.gae_lambda, a.target_kl, a.update_epochs) == (
    0.99, 3e-4, 0.2, 0.95, 0.01, 10)
  assert a.num_envs * a.unroll_length * a.num_unrolls == 2048 and a.total_timesteps == 10_000_000
  assert cfg.env.episode_length == 200
  assert composed("env=legged18", "algo=ppo_thesis", "env.episode_length=50").env.episode_length == 50
