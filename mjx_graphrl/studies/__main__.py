"""`python -m mjx_graphrl.studies <name> [--scale small|full] [--out DIR] [--seeds S] [--timesteps T]
[--ppo-set KEY=VALUE ...] [--experiments fig5_1,fig5_5]` (locomotion only) [--policies gcn]
[--transfers legged6:legged18]` (transfer only)."""

from __future__ import annotations

import importlib
import sys

from mjx_graphrl.config import parse_assignments
from mjx_graphrl.errors import ArgumentParser, ConfigError, check_output_path, positive_int
from mjx_graphrl.interrupt import run_command
from mjx_graphrl.studies import SCALES, STUDIES

# Flags that only one study reads (comma-separated lists; --transfers' items are SOURCE:TARGET).
ONE_STUDY_FLAGS = {"experiments": "locomotion", "policies": "transfer", "transfers": "transfer"}


def _names(text: str) -> tuple[str, ...]:
  return tuple(e.strip() for e in text.split(",") if e.strip())


def main(argv: list[str] | None = None) -> int:
  parser = ArgumentParser(prog="python -m mjx_graphrl.studies",
                          description=importlib.import_module("mjx_graphrl.studies").__doc__)
  parser.add_argument("name", help=f"one of {', '.join(STUDIES)}")
  parser.add_argument("--scale", default="small",
                      help="small (CPU, minutes; the default) or full (GPU, the issue's budget)")
  parser.add_argument("--out", default="results", help="results directory; the study writes <out>/<name>/")
  parser.add_argument("--seeds", type=positive_int, default=None, help="override the scale's number of seeds")
  parser.add_argument("--timesteps", type=positive_int, default=None,
                      help="override the scale's PPO env steps per run (e.g. 10000000 or 1e7)")
  parser.add_argument("--seed", type=int, default=0, help="first seed")
  parser.add_argument("--ppo-set", nargs="+", default=[], metavar="KEY=VALUE",
                      help="override the scale's PPO settings, e.g. num_envs=128 eval_envs=16 num_evals=10")
  parser.add_argument("--experiments", default=None,
                      help="locomotion only: comma-separated figures to run (fig5_1,fig5_3,fig5_4,fig5_5,fig5_6; "
                           "default: all five at --scale full, fig5_3 alone at --scale small)")
  parser.add_argument("--policies", default=None,
                      help="transfer only: comma-separated graph policies to compare (gcn,recgcn)")
  parser.add_argument("--transfers", default=None,
                      help="transfer only: comma-separated SOURCE:TARGET creatures "
                           "(legged6:legged10,legged6:legged18,legged10:legged18)")
  args = parser.parse_args(argv)
  try:
    if args.name not in STUDIES:
      raise ConfigError(f"unknown study '{args.name}'; valid choices: {', '.join(STUDIES)}")
    if args.scale not in SCALES:
      raise ConfigError(f"unknown scale '{args.scale}'; valid choices: {', '.join(SCALES)}")
    check_output_path(args.out, "--out", directory=True)
    extra = {"ppo_set": parse_assignments(args.ppo_set, "--ppo-set")} if args.ppo_set else {}
    for flag, study in ONE_STUDY_FLAGS.items():
      if getattr(args, flag) is None:
        continue
      if args.name != study:
        raise ConfigError(f"--{flag} applies to the {study} study only, not '{args.name}'")
      names = _names(getattr(args, flag))
      extra[flag] = tuple(tuple(n.split(":")) for n in names) if flag == "transfers" else names
    module = importlib.import_module(STUDIES[args.name])
    module.settings(args.scale, args.seeds, args.timesteps, **extra)  # bad settings fail here, before compiling
    module.run(args.out, args.scale, seeds=args.seeds, timesteps=args.timesteps, seed=args.seed, **extra)
  except ConfigError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:  # Ctrl-C (or SIGINT from a time limit): a line, not a traceback
    print(f"interrupted: the PPO runs are kept under {args.out}/{args.name}/runs/ and the same command "
          "reuses those that finished and resumes the others from their last checkpoint", file=sys.stderr)
    return 130
  return 0


if __name__ == "__main__":
  run_command(main)
