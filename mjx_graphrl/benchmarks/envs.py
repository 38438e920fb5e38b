"""Raw stepping throughput (env steps/s) of the MJX creatures next to Brax's `ant` (backend mjx).

`python -m mjx_graphrl.benchmarks envs [--envs legged6 legged18 ant] [--batch-sizes 4096 16384 65536]`
(lists as the other benchmarks take them, or comma-separated: `--envs legged6,ant --batch-sizes 4096,16384`)

Each jitted call steps B envs `--steps-per-call` times in a `lax.scan` with fresh uniform random
actions, without auto-reset (raw physics, as the issue's numbers). Timing goes through `time_steady`:
warm-up windows until the rate is stable, then timed calls; both rates are reported.
"""

from __future__ import annotations

import argparse
import sys
import time

import jax

from mjx_graphrl.benchmarks.common import format_table, machine_info, time_steady, write_jsonl
from mjx_graphrl.config import parse_assignments
from mjx_graphrl.errors import ArgumentParser, ConfigError, positive_int, writable_file

DEFAULT_ENVS = ("legged6", "legged10", "legged18", "legged6_multijoint", "ant")


def make_bench_env(name: str, overrides: dict | None = None):
  """Our registered envs by name, with config `overrides`; `ant` is Brax's, on the mjx backend."""
  if name == "ant":
    from brax import envs as brax_envs
    return brax_envs.get_environment("ant", backend="mjx")
  from mjx_graphrl.envs import make_env
  return make_env(name, **(overrides or {}))


def make_stepper(env, batch_size: int, steps_per_call: int):
  """(init(key) -> carry, call(carry) -> carry): `steps_per_call` vmapped steps per jitted call."""
  reset = jax.jit(jax.vmap(env.reset))

  def init(key):
    k_reset, k_act = jax.random.split(key)
    # One call first: Brax's ant returns a state of another pytree structure than its reset's, so
    # without this the first timed calls would include a second compile.
    return call((reset(jax.random.split(k_reset, batch_size)), k_act))

  @jax.jit
  def call(carry):
    state, key = carry

    def body(state, key):
      action = jax.random.uniform(key, (batch_size, env.action_size), minval=-1.0, maxval=1.0)
      return jax.vmap(env.step)(state, action), None

    key, sub = jax.random.split(key)
    state, _ = jax.lax.scan(body, state, jax.random.split(sub, steps_per_call))
    return state, key

  return init, call


def bench(name: str, env, batch_size: int, steps_per_call: int, window: int, max_warmup_calls: int,
          timed_calls: int, min_warmup_calls: int, overrides: dict) -> dict:
  """One row: `env` (made by `make_bench_env(name, overrides)`) stepped at `batch_size` envs."""
  init, call = make_stepper(env, batch_size, steps_per_call)
  t = time.perf_counter()
  carry = jax.block_until_ready(init(jax.random.PRNGKey(0)))
  reset_s = time.perf_counter() - t
  timing = time_steady(call, carry, window=window, min_warmup_calls=min_warmup_calls,
                       max_warmup_calls=max_warmup_calls, timed_calls=timed_calls)
  steps = batch_size * steps_per_call
  return {
    "benchmark": "envs", "env": name, "env_set": {} if name == "ant" else dict(overrides),
    "batch_size": batch_size, "steps_per_call": steps_per_call,
    "action_size": int(env.action_size), "init_s": reset_s, **timing,
    "total_compile_s": reset_s + timing["compile_s"],
    "warmup_steps_per_s": steps * timing["warmup_calls"] / timing["warmup_s"],
    "steady_steps_per_s": steps / timing["per_call_s"]
  }


def split_list(values: list[str]) -> list[str]:
  """["a,b", "c"] -> ["a", "b", "c"]: space- and comma-separated lists both work."""
  return [v for value in values for v in value.split(",") if v]


def main(argv: list[str]) -> int:
  parser = ArgumentParser(prog="python -m mjx_graphrl.benchmarks envs", description=__doc__)
  parser.add_argument("--envs", nargs="+", default=list(DEFAULT_ENVS), help="env names (ant = Brax's)")
  parser.add_argument("--batch-sizes", nargs="+", default=["4096", "16384", "65536"], help="numbers of envs")
  parser.add_argument("--steps-per-call", type=positive_int, default=100, help="env steps per jitted call")
  parser.add_argument("--window", type=positive_int, default=10, help="calls per warm-up window")
  # Lower it at big batches: one call of 65536 envs x 100 steps takes seconds, and 50 of them would
  # take most of a GPU slot.
  parser.add_argument("--min-warmup-calls", type=positive_int, default=50, help="warm-up calls before timing, at least")
  parser.add_argument("--max-warmup-calls", type=positive_int, default=400)
  parser.add_argument("--timed-calls", type=positive_int, default=20)
  parser.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                      help="config of our creatures (not ant), e.g. jacobian=sparse ls_iterations=2")
  parser.add_argument("--out", type=writable_file, default=None, help="append JSON lines here")
  args = parser.parse_args(argv)
  if args.min_warmup_calls > args.max_warmup_calls:  # (both >= 1: positive_int)
    parser.error(f"--min-warmup-calls must be in 1..--max-warmup-calls ({args.max_warmup_calls}), "
                 f"got {args.min_warmup_calls}")
  names = split_list(args.envs)
  try:
    sizes = [positive_int(b) for b in split_list(args.batch_sizes)]
  except argparse.ArgumentTypeError:
    parser.error(f"--batch-sizes takes whole numbers of envs >= 1, got {' '.join(args.batch_sizes)}")
  for flag, values in (("--envs", names), ("--batch-sizes", sizes)):
    if not values:  # e.g. `--envs ,`: nothing would be measured, and the run would look like a success
      parser.error(f"{flag} names nothing")
  try:  # bad names or values fail here, before anything compiles
    overrides = parse_assignments(args.set, "--set")
    envs = {name: make_bench_env(name, overrides) for name in names}
  except ConfigError as e:
    parser.error(str(e))
  info = machine_info()
  rows = []
  for batch_size in sizes:
    for name in names:
      row = {**bench(name, envs[name], batch_size, args.steps_per_call, args.window, args.max_warmup_calls,
                     args.timed_calls, args.min_warmup_calls, overrides), **info}
      rows.append(row)
      write_jsonl([row], args.out)
  # Each creature's steady rate relative to Brax's ant at the same batch size.
  ant = {r["batch_size"]: r["steady_steps_per_s"] for r in rows if r["env"] == "ant"}
  for r in rows:
    if r["batch_size"] in ant:
      r["vs_ant"] = r["steady_steps_per_s"] / ant[r["batch_size"]]
    r["set"] = " ".join(f"{k}={v}" for k, v in r["env_set"].items()) or None
  print(format_table(rows, [
    ("env", "env"), ("set", "set"), ("batch_size", "envs"), ("action_size", "actions"),
    ("total_compile_s", "compile s"),
    ("warmup_calls", "warm-up calls"), ("warmup_steps_per_s", "warm-up steps/s"),
    ("steady_steps_per_s", "steady steps/s"), ("vs_ant", "x ant")]))
  return 0


if __name__ == "__main__":
  raise SystemExit(main(sys.argv[1:]))
