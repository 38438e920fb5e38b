"""`python -m mjx_graphrl.benchmarks <name> [options]`: run one benchmark (each has its own --help)."""

from __future__ import annotations

import importlib
import sys

from mjx_graphrl.interrupt import run_command

# name -> (module with a `main(argv)`, what it measures: --help's list, without importing the modules).
BENCHMARKS = {
  "consensus": ("mjx_graphrl.benchmarks.consensus", "swarm agent-steps/s for N in {6, 100} at several batch sizes"),
  "ppo": ("mjx_graphrl.benchmarks.ppo", "our PPO vs Brax's on the ant; legged18 training with mlp / gcn / recgcn; "
          "1 vs 16 seeds; an update's rollout vs learner time"),
  "envs": ("mjx_graphrl.benchmarks.envs", "raw env-steps/s of each creature next to Brax's ant (mjx)"),
  "policies": ("mjx_graphrl.benchmarks.policies",
               "gcn / recgcn forward and training throughput, dense vs segment-sum message passing"),
  "scaling": ("mjx_graphrl.benchmarks.scaling", "train.py on 1 and on k GPUs of one host at k times the env batch"),
}


def usage() -> str:
  width = max(map(len, BENCHMARKS))
  lines = [f"usage: python -m mjx_graphrl.benchmarks {{{','.join(BENCHMARKS)}}} [options]", "",
           "Each writes JSON lines (--out) and has its own --help. Benchmarks:"]
  return "\n".join([*lines, *(f"  {name:<{width}}  {what}" for name, (_, what) in BENCHMARKS.items())])


def main(argv: list[str]) -> int:
  if not argv or argv[0] in ("-h", "--help"):
    print(usage())
    return 0 if argv else 2
  name = argv[0]
  if name not in BENCHMARKS:
    print(f"error: unknown benchmark '{name}'; valid choices: {', '.join(BENCHMARKS)}", file=sys.stderr)
    return 2
  from mjx_graphrl.errors import ConfigError

  try:
    return importlib.import_module(BENCHMARKS[name][0]).main(argv[1:]) or 0
  except ConfigError as e:  # bad settings, found before anything compiles: one line
    print(f"error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:  # Ctrl-C (or SIGINT from a time limit): a line, not a traceback
    print("interrupted: the JSON rows printed above are kept (and appended to --out, when given)",
          file=sys.stderr)
    return 130


if __name__ == "__main__":
  run_command(main, sys.argv[1:])
