"""Shared benchmark plumbing: what machine this is, steady-state timing, JSON lines and tables."""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import jax

from mjx_graphrl.errors import writable_file


def plot_file(text: str) -> str:
  """argparse type: a writable figure path in a format matplotlib writes (no suffix: PNG)."""
  from matplotlib.figure import Figure

  text = writable_file(text)
  suffix = Path(text).suffix.lower().lstrip(".")
  formats = Figure().canvas.get_supported_filetypes()
  if suffix and suffix not in formats:
    raise argparse.ArgumentTypeError(f"{text}: matplotlib writes no '.{suffix}' figures; give one of "
                                     f"{', '.join('.' + f for f in sorted(formats))}")
  return text


def library_versions() -> dict[str, str | None]:
  """Installed versions of the libraries that decide the speed (None: not installed)."""
  versions = {}
  for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "jraph"):
    try:
      versions[pkg] = metadata.version(pkg)
    except metadata.PackageNotFoundError:
      versions[pkg] = None
  return versions


def machine_info() -> dict[str, Any]:
  """Card and library versions, stamped on every result."""
  device = jax.devices()[0]
  return {
    "device": getattr(device, "device_kind", str(device)),
    "platform": device.platform,
    "num_devices": jax.device_count(),
    "python": platform.python_version(),
    "versions": library_versions(),
  }


def time_steady(call: Callable[[Any], Any], carry: Any, *, window: int = 10, tolerance: float = 0.05,
                min_warmup_calls: int = 50, max_warmup_calls: int = 400,
                timed_calls: int = 20) -> dict[str, float]:
  """Time `carry = call(carry)` at steady state.

  GPUs here ran the first tens of jitted calls after compilation >10x slower than later ones, so
  calls are first made in windows of `window`, at least `min_warmup_calls` of them (two slow windows
  early on can agree with each other), until two windows' rates agree within `tolerance` (or
  `max_warmup_calls` is reached); then `timed_calls` more are timed.
  Returns seconds: compile (first call), warmup (all warm-up calls), per_call (steady), the calls it
  took to warm up, and warmup_converged: False where max_warmup_calls ran out before two windows
  agreed (the steady rate is then a guess; a warning says so).
  """
  t0 = time.perf_counter()
  carry = jax.block_until_ready(call(carry))
  compile_s = time.perf_counter() - t0
  warm_t0, calls, last, converged = time.perf_counter(), 0, None, False
  while calls < max_warmup_calls:
    t = time.perf_counter()
    for _ in range(window):
      carry = call(carry)
    carry = jax.block_until_ready(carry)
    per_call = (time.perf_counter() - t) / window
    calls += window
    if calls >= min_warmup_calls and last is not None and abs(per_call - last) <= tolerance * last:
      converged = True
      break
    last = per_call
  warmup_s = time.perf_counter() - warm_t0
  if not converged:
    print(f"warning: no two windows of {window} calls agreed within {tolerance:.0%} in {calls} warm-up calls: "
          "the steady rate below may not be one (raise max_warmup_calls: --max-warmup-calls of envs and policies)",
          file=sys.stderr, flush=True)
  t = time.perf_counter()
  for _ in range(timed_calls):
    carry = call(carry)
  jax.block_until_ready(carry)
  steady = (time.perf_counter() - t) / timed_calls
  return {"compile_s": compile_s, "warmup_s": warmup_s, "warmup_calls": calls, "per_call_s": steady,
          "warmup_converged": converged}


def write_jsonl(rows: list[dict], path: str | Path | None) -> None:
  """Append the rows to `path` as JSON lines when given, then print them (flushed, for logs that a
  time limit may cut). The file comes first so that a row seen on stdout is already in it."""
  lines = [json.dumps(row, sort_keys=True) for row in rows]
  if path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
      f.write("\n".join(lines) + "\n")
  print("\n".join(lines), flush=True)


def format_table(rows: list[dict], columns: list[tuple[str, str]]) -> str:
  """A markdown table of `rows` with (key, header) columns; floats get 3 significant digits, missing
  values a dash."""
  def fmt(v):
    if v is None:
      return "-"
    if isinstance(v, float):
      return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"
    return str(v)
  out = ["| " + " | ".join(h for _, h in columns) + " |", "|" + "---|" * len(columns)]
  out += ["| " + " | ".join(fmt(r.get(k)) for k, _ in columns) + " |" for r in rows]
  return "\n".join(out)
