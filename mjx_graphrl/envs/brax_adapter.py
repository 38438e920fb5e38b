"""Brax's own environments (e.g. `ant` on the mjx backend) behind this project's env interface.

`make_env("ant")` gives Brax's ant with obs {"state": [obs_dim]}, `info["steps"]`/`info["truncation"]`
and a time limit, so our PPO trains it exactly as it trains the creatures, and benchmarks can put the
two side by side.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import warnings

import jax
import jax.numpy as jnp

from mjx_graphrl.config import build_config, check
from mjx_graphrl.envs.base import Env, State


@dataclasses.dataclass(frozen=True)
class BraxEnvConfig:
  """Settings of a wrapped Brax env."""

  name: str = "ant"
  """Brax env name (brax.envs.get_environment)."""
  backend: str = "mjx"
  """Brax physics backend."""
  episode_length: int = 1000
  """Steps before the episode is truncated."""

  def __post_init__(self):
    check(self.episode_length >= 1, f"brax env: episode_length must be >= 1, got {self.episode_length}")


class BraxEnv(Env):
  def __init__(self, config: BraxEnvConfig):
    with contextlib.redirect_stdout(io.StringIO()):  # mjx's "Failed to import warp" notice
      from brax import envs as brax_envs
    self.config = config
    with warnings.catch_warnings():  # Brax's "not actively being maintained" notice, at every env made
      warnings.filterwarnings("ignore", message="Brax System, piplines and environments are not actively")
      self.env = brax_envs.get_environment(config.name, backend=config.backend)
    self.episode_length = config.episode_length

  @property
  def action_size(self) -> int:
    return self.env.action_size

  @property
  def observation_size(self) -> int:
    return self.env.observation_size

  @property
  def dt(self) -> float:
    return float(self.env.dt)

  @property
  def mj_model(self):
    """The MjModel whose qpos/qvel the states of Brax's mjx backend carry (what `render` draws). Other
    backends' states carry q/qd instead, so for them there is no model to draw them with."""
    if self.config.backend != "mjx":
      raise AttributeError(f"brax env '{self.config.name}' on the {self.config.backend} backend: its states carry "
                           "no qpos/qvel, so only backend=mjx has a model to draw them with")
    return self.env.sys.mj_model

  def _wrap(self, s, info) -> State:
    # Strong float32 scalars: Brax's reset returns weakly typed zeros, which a scan carry rejects.
    f32 = lambda x: jax.lax.convert_element_type(x, jnp.float32)  # noqa: E731
    metrics = jax.tree_util.tree_map(f32, s.metrics)
    return State(s.pipeline_state, {"state": s.obs}, f32(s.reward), f32(s.done), metrics, {**info, "brax": s.info})

  def reset(self, key: jax.Array) -> State:
    key, k = jax.random.split(key)
    zero = jnp.zeros(())
    s = self.env.reset(k)
    # Kept for `restart`: the episode's first physics state, observation and Brax info.
    first = {"pipeline_state": s.pipeline_state, "obs": s.obs, "brax": s.info}
    return self._wrap(s, {"rng": key, "steps": jnp.zeros((), jnp.int32), "truncation": zero, "first": first})

  def restart(self, state: State) -> State:
    """The stored first state of this env's first episode, as Brax's own AutoResetWrapper restarts
    (so the PPO-vs-Brax benchmark compares like with like): Brax's reset runs a full mjx forward,
    which on every step of every env cost ~70% on top of the ant's step (2-core CPU, 128 envs)."""
    first = state.info["first"]
    zero = jnp.zeros(())
    metrics = jax.tree_util.tree_map(jnp.zeros_like, state.metrics)
    info = {**state.info, "rng": jax.random.split(state.info["rng"])[0], "steps": jnp.zeros((), jnp.int32),
            "truncation": zero, "brax": first["brax"]}
    return State(first["pipeline_state"], {"state": first["obs"]}, zero, zero, metrics, info)

  def step(self, state: State, action: jax.Array) -> State:
    from brax.envs.base import State as BraxState
    inner = BraxState(state.pipeline_state, state.obs["state"], state.reward, state.done, state.metrics,
                      state.info["brax"])
    s = self.env.step(inner, action)
    # A blown-up env (NaN physics) must not poison the batch: zero its reward and metrics, and end it
    # (AutoReset then restarts it), as the creatures do.
    finite = jnp.all(jnp.isfinite(s.obs)) & jnp.isfinite(s.reward)
    s = s.replace(reward=jnp.where(finite, s.reward, 0.0), done=jnp.where(finite, s.done, 1.0),
                  metrics=jax.tree_util.tree_map(lambda m: jnp.where(finite, m, jnp.zeros_like(m)), s.metrics))
    steps = state.info["steps"] + 1
    timeout = steps >= self.config.episode_length
    done = jnp.maximum(s.done, timeout.astype(jnp.float32))
    info = {**state.info, "steps": steps, "truncation": (timeout & (s.done == 0)).astype(jnp.float32)}
    return self._wrap(s.replace(done=done), info)


def make_brax_env(**overrides) -> BraxEnv:
  return BraxEnv(build_config(BraxEnvConfig, overrides, "brax env"))
