"""Environment registry: `make_env(name, **overrides)` builds any registered env.

Entries name a module and a factory so that `import mjx_graphrl.envs` stays light: the swarm never
imports MuJoCo, and a creature imports it only when made.
"""

from __future__ import annotations

import importlib

from mjx_graphrl.envs.base import Env, State
from mjx_graphrl.errors import ConfigError

# name -> (module, factory, fixed keyword arguments). The factory takes the overrides as keywords.
ENVS: dict[str, tuple[str, str, dict]] = {
  "consensus": ("mjx_graphrl.envs.consensus", "make_consensus_env", {}),
  "ant": ("mjx_graphrl.envs.brax_adapter", "make_brax_env", {"name": "ant"}),
  "legged6": ("mjx_graphrl.envs.legged", "make_legged_env", {"num_legs": 6, "joints_per_leg": 2}),
  "legged10": ("mjx_graphrl.envs.legged", "make_legged_env", {"num_legs": 10, "joints_per_leg": 2}),
  "legged18": ("mjx_graphrl.envs.legged", "make_legged_env", {"num_legs": 18, "joints_per_leg": 2}),
  "legged6_multijoint": ("mjx_graphrl.envs.legged", "make_legged_env", {"num_legs": 6, "joints_per_leg": 3}),
}


def env_names() -> list[str]:
  return sorted(ENVS)


def env_label(name: str, overrides: dict) -> str:
  """What a run of `make_env(name, **overrides)` is called in run dirs and progress lines: the name,
  plus each override that changes what the name fixes (`legged6-num_legs=12`, not `legged6`)."""
  fixed = ENVS[name][2] if name in ENVS else {}
  changed = [f"{k}={overrides[k]}" for k in fixed if k in overrides and overrides[k] != fixed[k]]
  return "-".join([name, *changed])


def make_env(name: str, **overrides) -> Env:
  """Build a registered env; `overrides` replace fields of its config (see that env's config class).

  Raises ConfigError (one line) for an unknown name or a bad value, before anything is traced.
  """
  if name not in ENVS:
    raise ConfigError(f"unknown env '{name}'; valid choices: {', '.join(env_names())}")
  module, factory, fixed = ENVS[name]
  return getattr(importlib.import_module(module), factory)(**{**fixed, **overrides})


__all__ = ["ENVS", "Env", "State", "env_label", "env_names", "make_env"]
