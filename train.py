"""Train a policy: `python train.py [env=NAME] [policy=NAME] [algo=NAME] [key=value ...]`.

The only module that knows Hydra: it composes configs/ (groups env/, policy/, algo/), turns the
result into plain frozen dataclasses and hands them to the algorithm. With no arguments it trains
seed 000's consensus network on the swarm by DAgger (about a minute on a laptop CPU).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
GROUPS = ("env", "policy", "algo")


def check_group_choices(argv: list[str]) -> dict[str, str]:
  """Reject an unknown env/policy/algo name, or a group named twice, with one line and exit 2, before
  Hydra or JAX start. A sweep's comma-separated names (`-m env=legged6,legged10`) are checked each.
  Returns the groups given: name -> value (as written, commas and all)."""
  sweep = any(a in ("-m", "--multirun") or a.upper() == "HYDRA.MODE=MULTIRUN" for a in argv)
  given = {}
  for arg in argv:
    key, sep, value = arg.lstrip("+").partition("=")
    if sep and key in GROUPS:
      if key in given:  # Hydra keeps the last without a word: env=legged6 env=legged18 trained legged18
        print(f"error: {key} is chosen twice ({key}={given[key]} and {key}={value}); give it once",
              file=sys.stderr)
        sys.exit(2)
      given[key] = value
      choices = sorted(p.stem for p in (CONFIG_DIR / key).glob("*.yaml"))
      if "," in value and not sweep:  # (Hydra's own report of it is three lines and exit 1)
        print(f"error: {key}={value} names several; give one, or add -m to sweep over them", file=sys.stderr)
        sys.exit(2)
      for name in value.split(","):
        if name not in choices:
          print(f"error: unknown {key} '{name}'; valid choices: {', '.join(choices)}", file=sys.stderr)
          sys.exit(2)
  return given


def check_overrides(argv: list[str]) -> None:
  """Compose the config once before Hydra's own run, so that an override it cannot apply (a misspelt
  key, a syntax error) stops with one line and exit 2 instead of Hydra's multi-line report. Command
  lines of Hydra's flags (--multirun, --cfg, ...) or sweeps (hydra.mode=MULTIRUN) are left to Hydra."""
  if not argv or any(a.startswith(("-", "hydra.mode=")) for a in argv):
    return
  from hydra import compose, initialize_config_dir
  from hydra.errors import HydraException

  def composed(overrides):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base=None):
      return compose("config", overrides=overrides)

  try:
    composed(argv)
    return
  except HydraException as e:
    message = "; ".join(line.strip() for line in str(e).splitlines() if line.strip())
  from hydra.core.override_parser.overrides_parser import OverridesParser

  for arg in argv:  # a syntax error: name the override that has it
    try:
      OverridesParser.create().parse_overrides([arg])
    except HydraException:
      print(f"error: cannot parse the override '{arg}': {message}", file=sys.stderr)
      sys.exit(2)
  base = composed([a for a in argv if a.partition("=")[0] in GROUPS])  # the chosen env/policy/algo files
  for arg in argv:
    key = arg.partition("=")[0]
    if arg.startswith(("+", "~")) or "=" not in arg or key in GROUPS or any(c in key for c in "/@"):
      continue  # additions, deletions, group choices and packages: Hydra's report stands for those
    unknown = _unknown_key(base, key)
    if unknown:
      message = unknown
      break
  print(f"error: {message}", file=sys.stderr)
  sys.exit(2)


def _unknown_key(config, key: str) -> str | None:
  """Why `key` (a.b.c) is not in the composed config, naming its first missing part and the closest
  existing key; None where every part exists (or a part is not a mapping, which Hydra judges)."""
  import difflib

  from omegaconf import OmegaConf

  node, parts = config, key.split(".")
  for i, part in enumerate(parts):
    if not OmegaConf.is_dict(node):
      return None
    if part not in node:
      prefix = ".".join(parts[:i])
      keys = [str(k) for k in node.keys() if k != "name"]
      close = difflib.get_close_matches(part, keys, n=1)
      hint = f"; did you mean {prefix + '.' if prefix else ''}{close[0]}?" if close else ""
      return f"unknown config key '{key}'{hint} (keys of {prefix or 'the top level'}: {', '.join(keys)})"
    node = node[part]
  return None


def main(release_ctrl_c=lambda: None) -> None:
  """Compose the config with Hydra and launch the run; `release_ctrl_c` (interrupt.HeldCtrlC.release) is called
  once Hydra has composed it."""
  import hydra
  from omegaconf import OmegaConf

  from mjx_graphrl.interrupt import one_line_warnings

  one_line_warnings()

  @hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base=None)
  def run(cfg) -> None:
    release_ctrl_c()
    from hydra.core.hydra_config import HydraConfig
    from omegaconf.errors import OmegaConfBaseException

    from mjx_graphrl.errors import ConfigError

    try:
      raw = OmegaConf.to_container(cfg, resolve=True)
    except OmegaConfBaseException as e:  # ${oc.env:UNSET} or ${no.such.key}: one line, not a traceback
      print(f"error: cannot resolve the config: {str(e).splitlines()[0]}", file=sys.stderr)
      sys.exit(2)
    preset = HydraConfig.get().runtime.choices.get("algo")  # the algo/ file: ppo or ppo_thesis
    try:
      launch(raw, OmegaConf.to_yaml(cfg, resolve=True), preset)  # as run: interpolations resolved
    except ConfigError as e:
      print(f"error: {e}", file=sys.stderr)
      sys.exit(2)

  run()


ALGOS = ("imitation", "ppo")
TOP_KEYS = ("env", "policy", "algo", "seed", "resume", "run_dir", "compile_cache", "distributed")
DISTRIBUTED_KEYS = ("enabled", "coordinator_address", "num_processes", "process_id")


def launch(raw: dict, resolved_yaml: str, preset: str | None = None) -> None:
  """Build env, policy and algorithm config from the composed dict, then train. `preset` (the algo/
  file chosen) names the default run dir, so that ppo_thesis and ppo runs tell apart."""
  from mjx_graphrl.algos.imitation import ImitationConfig
  from mjx_graphrl.algos.ppo import PPOConfig
  from mjx_graphrl.config import build_config
  from mjx_graphrl.envs import env_label, make_env
  from mjx_graphrl.errors import ConfigError, check_output_path
  from mjx_graphrl.policies import make_policy

  env_cfg, policy_cfg, algo_cfg = (dict(raw[g]) for g in GROUPS)
  env_name, policy_name, algo_name = env_cfg.pop("name"), policy_cfg.pop("name"), algo_cfg.pop("name")
  # Validate everything (names, values, combinations) before anything is traced.
  if algo_name not in ALGOS:
    raise ConfigError(f"unknown algorithm name '{algo_name}'; valid choices: {', '.join(ALGOS)}")
  dist = dict(raw.get("distributed") or {})
  # A key added with `+key=value` that nothing reads would be ignored without a word.
  for where, keys, known in (("the top level", raw, TOP_KEYS), ("distributed", dist, DISTRIBUTED_KEYS)):
    unknown = sorted(set(keys) - set(known))
    if unknown:
      raise ConfigError(f"unknown config key(s) of {where}: {', '.join(unknown)}; valid: {', '.join(known)}")
  if dist.pop("enabled", False):
    if algo_name != "ppo":
      raise ConfigError(f"distributed runs train with algo=ppo only, not algo={algo_name}")
    if not (raw.get("run_dir") or raw.get("resume")):
      raise ConfigError("distributed: give run_dir=<path all processes share> (a dated default would differ)")
    from mjx_graphrl import multihost
    multihost.initialize(**dist)  # before any JAX computation, so that jax.devices() spans all hosts
  seed = raw.get("seed")  # an int, or a string of one (${oc.env:SLURM_ARRAY_TASK_ID} resolves to a string)
  if isinstance(seed, str) and seed.strip().lstrip("-").isdigit():
    seed = int(seed)
  if isinstance(seed, bool) or not isinstance(seed, int):
    raise ConfigError(f"seed must be an integer, got {seed!r}")
  if raw.get("resume"):
    check_resume(Path(raw["resume"]), raw)
  import jax
  # null is off, also where $JAX_COMPILATION_CACHE_DIR named a cache to jax at import
  cache = raw.get("compile_cache")
  if cache:  # one that cannot be written is only a slower start: say so once (jax warned at every compile)
    try:
      check_output_path(cache, "compile_cache", directory=True)
    except ConfigError as e:
      print(f"note: {e}; compiling without a persistent cache (compile_cache=<dir> names another)", flush=True)
      cache = None
  jax.config.update("jax_compilation_cache_dir", str(Path(cache).expanduser()) if cache else None)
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
    from mjx_graphrl.algos.imitation_run import check_evaluation
    check_evaluation(env_name, env_cfg, config)
  else:
    from mjx_graphrl.algos.ppo_run import sharding_for
    config = build_config(PPOConfig, algo_cfg, "ppo algo")
    sharding_for(config, env)  # the batch must split over the devices (and not hang on CPU ones)
    if raw.get("resume") and not (Path(raw["resume"]) / "checkpoints").is_dir():
      raise ConfigError(f"resume: {raw['resume']} has no checkpoints/ directory")

  method = config.mode if algo_name == "imitation" else (preset or algo_name)  # dagger or bc; ppo or ppo_thesis
  default_dir = f"runs/{env_label(env_name, env_cfg)}-{policy_name}-{method}-{time.strftime('%Y%m%d-%H%M%S')}"
  run_dir = Path(raw.get("run_dir") or raw.get("resume") or default_dir)
  if not raw.get("resume") or run_dir.resolve() != Path(raw["resume"]).resolve():  # resume=A run_dir=B: B too
    check_fresh_run_dir(run_dir, algo_name)
  check_output_path(run_dir, "run_dir", directory=True)
  try:
    run_dir.mkdir(parents=True, exist_ok=True)
  except OSError as e:
    raise ConfigError(f"run_dir: cannot create {run_dir}: {e.strerror}") from None
  finished = False  # a resume with nothing left to train keeps the run's config.yaml: it still describes it
  if raw.get("resume") and algo_name != "imitation":
    from mjx_graphrl import checkpoint
    latest = checkpoint.latest(Path(raw["resume"]) / "checkpoints")
    finished = latest is not None and int(latest.name) >= config.num_updates
  if jax.process_index() == 0 and not finished:  # atomically: the other processes of a resumed run may read it
    tmp = run_dir / "config.yaml.tmp"
    tmp.write_text(resolved_yaml)
    tmp.replace(run_dir / "config.yaml")
  from mjx_graphrl.interrupt import exit_skipping_teardown
  try:
    if algo_name == "imitation":
      from mjx_graphrl.algos.imitation_run import run_imitation
      result = run_imitation(run_dir, seed, env_name, env_cfg, policy_name, policy_cfg, config)
    else:
      from mjx_graphrl.algos.ppo_run import run_ppo
      result = run_ppo(run_dir, seed, env_name, env_cfg, policy_name, policy_cfg, config, resume=raw.get("resume"))
  except KeyboardInterrupt:  # Ctrl-C before the loop, pressed twice, or in the final evaluation: one line
    print(interrupted_line(run_dir, algo_name), file=sys.stderr)
    exit_skipping_teardown(130)  # orbax names a checkpoint <step> only once it is whole
  # Ctrl-C came (all written): not a finished run for `train.py ... && next`. That holds for a run Ctrl-C
  # let finish its last chunk too, as for any program stopped by Ctrl-C, so that `&& next` does not start.
  if result.get("stop_requested"):  # (set wherever "interrupted" is)
    exit_skipping_teardown(130)  # without joining a compile that Ctrl-C left running


def interrupted_line(run_dir: Path, algo_name: str) -> str:
  """What a run stopped by KeyboardInterrupt leaves: its newest checkpoint, and how to go on."""
  from mjx_graphrl import checkpoint

  latest = checkpoint.latest(run_dir / "checkpoints")
  if latest is None:  # (imitation does not resume: say what is there, not what is not to resume)
    missing = "to resume" if algo_name == "ppo" else "saved"
    return f"interrupted before the first checkpoint: nothing {missing} in {run_dir}"
  resume = f"; add resume={run_dir} to the same overrides to continue from it" if algo_name == "ppo" else ""
  return f"interrupted: the last checkpoint, {latest}, is kept{resume}"


# Settings a resumed run may change: where it runs and how far (a longer algo.total_timesteps extends
# a finished or stopped run), and how, not what, it trains (the replay switches, ppo.REPLAY_SWITCHES).
RESUME_FREE = ("resume", "run_dir", "compile_cache", "distributed", "algo.total_timesteps", "algo.num_evals",
               "algo.remat", "algo.unroll_bptt")


def _flat(d: dict, prefix: str = "") -> dict:
  out = {}
  for k, v in d.items():
    if isinstance(v, dict):
      out.update(_flat(v, f"{prefix}{k}."))
    else:
      out[f"{prefix}{k}"] = v
  return out


def check_fresh_run_dir(run_dir: Path, algo_name: str) -> None:
  """A new run must not write into another's run dir: its checkpoints would mix with the old ones (the
  oldest pruned first, whichever run they are from) and render or resume would then read a state that
  is not this config's."""
  from mjx_graphrl import checkpoint
  from mjx_graphrl.errors import ConfigError

  held = [name for name in ("checkpoints", "policy") if any((run_dir / name).glob("*"))]
  held += ["metrics.csv"] if (run_dir / "metrics.csv").exists() else []
  if held:
    resumable = checkpoint.latest(run_dir / "checkpoints") is not None  # not a half-written one (orbax's -tmp)
    if not resumable and checkpoint.latest(run_dir / "policy") is None:  # stopped before its first checkpoint
      raise ConfigError(f"run_dir {run_dir} holds a run stopped before its first checkpoint ({', '.join(held)}), "
                        "nothing to resume: delete it, or choose another run_dir")
    go_on = f"add resume={run_dir} to continue it, " if algo_name == "ppo" and resumable else ""
    raise ConfigError(f"run_dir {run_dir} already holds a run ({', '.join(held)}): {go_on}delete it, "
                      "or choose another run_dir")


def _same(a, b) -> bool:
  """Whether a saved setting and the current one are the same value (as text, or as numbers)."""
  if str(a) == str(b):
    return True
  numbers = [x for x in (a, b) if isinstance(x, (int, float)) and not isinstance(x, bool)]
  return len(numbers) == 2 and float(a) == float(b)


def check_resume(run: Path, raw: dict) -> None:
  """A resumed run must have the settings it was trained with (else its checkpoint would not fit,
  or would train something else): compare with the run's config.yaml, before anything is written."""
  from omegaconf import OmegaConf

  from mjx_graphrl.errors import ConfigError

  saved_path = run / "config.yaml"
  if not saved_path.is_file():
    if not (run / "checkpoints").is_dir():
      raise ConfigError(f"resume: {run} is not a run directory (no config.yaml, no checkpoints/)")
    return
  try:
    saved = _flat(OmegaConf.to_container(OmegaConf.load(saved_path), resolve=True))
  except Exception as e:  # unreadable YAML, or an interpolation this environment cannot resolve
    raise ConfigError(f"resume: cannot read {saved_path}: {str(e).splitlines()[0]}") from e
  now = _flat(raw)
  # Keys in both only: a run saved before an option existed (or after one was dropped) still resumes.
  # Equal as text is equal too: a seed from ${oc.env:...} is saved as '3' and checked here as 3; and
  # equal as numbers: algo.num_envs=8.0 (which the configs take as 8) or total_timesteps=1e6 saved.
  diffs = [k for k in sorted(set(saved) & set(now), key=lambda k: (not k.endswith(".name"), k))  # names first
           if not any(k == f or k.startswith(f + ".") for f in RESUME_FREE) and not _same(saved[k], now[k])]
  if diffs:
    shown = ", ".join(f"{k}: {saved[k]!r} there, {now[k]!r} here" for k in diffs[:3])
    more = f" and {len(diffs) - 3} more" if len(diffs) > 3 else ""
    raise ConfigError(f"resume: {run} was trained with other settings ({shown}{more}); give the overrides "
                      f"it was started with (its config.yaml has them all)")
  steps = "algo.total_timesteps"
  if str(now.get("algo.anneal_lr")).lower() == "true" and str(saved.get(steps)) != str(now.get(steps)):
    print(f"note: algo.anneal_lr: the learning rate now decays to 0 over {steps}={now.get(steps)}, not the "
          f"{saved.get(steps)} this run started with, so it steps up or down where the run resumes", flush=True)


STARTUP_STOP = "interrupted before training started: nothing was trained"


def preload(groups: dict[str, str]) -> None:
  """Import what a run loads, while Ctrl-C is held: jax, the runners (orbax, tensorboardX) and, for a
  creature (or the ant), MuJoCo and MJX. `groups`: check_group_choices' (the swarm is the default env)."""
  import importlib

  creature = bool(set(groups.get("env", "consensus").split(",")) - {"consensus"})
  modules = ["jax", "tensorboardX", "hydra", "mjx_graphrl.algos.ppo_run", "mjx_graphrl.algos.imitation_run"]
  for name in modules + (["mujoco", "mujoco.mjx"] if creature else []):
    importlib.import_module(name)


if __name__ == "__main__":
  from mjx_graphrl.interrupt import HeldCtrlC, exit_skipping_teardown, redeliver_swallowed_ctrl_c  # stdlib alone

  try:
    held = HeldCtrlC(STARTUP_STOP)
    groups = check_group_choices(sys.argv[1:])
    check_overrides(sys.argv[1:])
    preload(groups)
    redeliver_swallowed_ctrl_c()  # a Ctrl-C inside jax's garbage-collector callback still stops the run
    main(held.release)
  except KeyboardInterrupt:  # Ctrl-C while Hydra, JAX or the env still load (main answers it from then on)
    print(STARTUP_STOP, file=sys.stderr)
    exit_skipping_teardown(130)  # the teardown crashed after a Ctrl-C inside XLA
