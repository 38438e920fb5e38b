"""Shared test setup: CPU only, fast XLA compilation, and the repo root on sys.path for train.py."""

import os
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Unoptimized XLA code generation: the tests' tiny runs are mostly compilation (MJX steps, PPO's
# scans), which this roughly halves on 2 CPU cores. Subprocesses inherit it through os.environ.
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
os.environ.setdefault("XLA_FLAGS", FAST_COMPILE)
# No persistent compilation cache (train.py's default): each test compiles as a fresh run would;
# test_cli checks the cache itself with an explicit compile_cache=<dir>.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def cpu_subprocess_env() -> dict:
  """Environment for a CLI run as a subprocess: CPU, fast compilation, the repo importable."""
  return {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT), "XLA_FLAGS": FAST_COMPILE}
