"""`python -m mjx_graphrl.benchmarks <name> [options]`: run one benchmark (each has its own --help)."""

from __future__ import annotations

import importlib
import sys

from mjx_graphrl.interrupt import exit_skipping_teardown, redeliver_swallowed_ctrl_c

# name -> module with a `main(argv)`.
BENCHMARKS = {
  "consensus": "mjx_graphrl.benchmarks.consensus",
  "ppo": "mjx_graphrl.benchmarks.ppo",
  "envs": "mjx_graphrl.benchmarks.envs",
  "policies": "mjx_graphrl.benchmarks.policies",
  "scaling": "mjx_graphrl.benchmarks.scaling",
}


def main(argv: list[str]) -> int:
  if not argv or argv[0] in ("-h", "--help"):
    print(f"usage: python -m mjx_graphrl.benchmarks {{{','.join(BENCHMARKS)}}} [options]")
    return 0 if argv else 2
  name = argv[0]
  if name not in BENCHMARKS:
    print(f"error: unknown benchmark '{name}'; valid choices: {', '.join(BENCHMARKS)}", file=sys.stderr)
    return 2
  from mjx_graphrl.errors import ConfigError

  try:
    return importlib.import_module(BENCHMARKS[name]).main(argv[1:]) or 0
  except ConfigError as e:  # bad settings, found before anything compiles: one line
    print(f"error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:  # Ctrl-C (or SIGINT from a time limit): a line, not a traceback
    print("interrupted: the JSON rows printed above are kept (and appended to --out, when given)",
          file=sys.stderr)
    return 130


if __name__ == "__main__":
  redeliver_swallowed_ctrl_c()
  code = main(sys.argv[1:])
  if code == 130:  # every finished row is written already
    exit_skipping_teardown(code)
  sys.exit(code)
