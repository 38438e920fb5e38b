"""Train a policy: `python train.py [env=NAME] [policy=NAME] [algo=NAME] [key=value ...]`.

The only module that knows Hydra: it composes configs/ (groups env/, policy/, algo/), turns the
result into plain frozen dataclasses and hands them to the algorithm. With no arguments it trains
seed 000's consensus network on the swarm by DAgger (a few minutes on a laptop CPU).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
GROUPS = ("env", "policy", "algo")


def check_group_choices(argv: list[str]) -> None:
  """Reject an unknown env/policy/algo name with one line and exit 2, before Hydra or JAX start."""
  for arg in argv:
    key, sep, value = arg.lstrip("+").partition("=")
    if sep and key in GROUPS:
      choices = sorted(p.stem for p in (CONFIG_DIR / key).glob("*.yaml"))
      if value not in choices:
        print(f"error: unknown {key} '{value}'; valid choices: {', '.join(choices)}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
  import hydra
  from omegaconf import OmegaConf

  @hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base=None)
  def run(cfg) -> None:
    from mjx_graphrl.errors import ConfigError

    raw = OmegaConf.to_container(cfg, resolve=True)
    try:
      launch(raw, OmegaConf.to_yaml(cfg))
    except ConfigError as e:
      print(f"error: {e}", file=sys.stderr)
      sys.exit(2)

  run()


ALGOS = ("imitation", "ppo")


def launch(raw: dict, resolved_yaml: str) -> None:
  """Build env, policy and algorithm config from the composed dict, then train."""
  from mjx_graphrl.algos.imitation import ImitationConfig
  from mjx_graphrl.algos.ppo import PPOConfig
  from mjx_graphrl.config import build_config
  from mjx_graphrl.envs import make_env
  from mjx_graphrl.errors import ConfigError
  from mjx_graphrl.policies import make_policy

  env_cfg, policy_cfg, algo_cfg = (dict(raw[g]) for g in GROUPS)
  env_name, policy_name, algo_name = env_cfg.pop("name"), policy_cfg.pop("name"), algo_cfg.pop("name")
  # Validate everything (names, values, combinations) before anything is traced.
  if algo_name not in ALGOS:
    raise ConfigError(f"unknown algorithm name '{algo_name}'; valid choices: {', '.join(ALGOS)}")
  dist = dict(raw.get("distributed") or {})
  if dist.pop("enabled", False):
    if algo_name != "ppo":
      raise ConfigError(f"distributed runs train with algo=ppo only, not algo={algo_name}")
    if not (raw.get("run_dir") or raw.get("resume")):
      raise ConfigError("distributed: give run_dir=<path all processes share> (a dated default would differ)")
    from mjx_graphrl import multihost
    multihost.initialize(**dist)  # before any JAX computation, so that jax.devices() spans all hosts
  if raw.get("compile_cache"):
    import jax
    jax.config.update("jax_compilation_cache_dir", str(Path(raw["compile_cache"]).expanduser()))
  env = make_env(env_name, **env_cfg)
  policy = make_policy(policy_name, env, **policy_cfg)
  if algo_name == "imitation":
    config = build_config(ImitationConfig, algo_cfg, "imitation algo")
    if not env.has_expert:
      raise ConfigError(f"algo=imitation needs an env with an expert controller; env={env_name} has none "
                        "(use algo=ppo)")
    if policy.recurrent:
      raise ConfigError(f"algo=imitation trains stateless policies; policy={policy_name} is recurrent (use algo=ppo)")
    if raw.get("resume"):
      raise ConfigError("resume is supported for algo=ppo only")
  else:
    from mjx_graphrl.algos.ppo_run import sharding_for
    config = build_config(PPOConfig, algo_cfg, "ppo algo")
    sharding_for(config)  # the batch must split over the devices
    if raw.get("resume") and not (Path(raw["resume"]) / "checkpoints").is_dir():
      raise ConfigError(f"resume: {raw['resume']} has no checkpoints/ directory")

  default_dir = f"runs/{env_name}-{policy_name}-{algo_name}-{time.strftime('%Y%m%d-%H%M%S')}"
  run_dir = Path(raw.get("run_dir") or raw.get("resume") or default_dir)
  run_dir.mkdir(parents=True, exist_ok=True)
  import jax
  if jax.process_index() == 0:
    (run_dir / "config.yaml").write_text(resolved_yaml)
  if algo_name == "imitation":
    from mjx_graphrl.algos.imitation_run import run_imitation
    run_imitation(run_dir, int(raw["seed"]), env_name, env_cfg, policy_name, policy_cfg, config)
  else:
    from mjx_graphrl.algos.ppo_run import run_ppo
    run_ppo(run_dir, int(raw["seed"]), env_name, env_cfg, policy_name, policy_cfg, config, resume=raw.get("resume"))


if __name__ == "__main__":
  check_group_choices(sys.argv[1:])
  main()
