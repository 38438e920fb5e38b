"""Shared test setup: CPU only, fast XLA compilation, and the repo root on sys.path for train.py."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Unoptimized XLA code generation: the tests' tiny runs are mostly compilation (MJX steps, PPO's
# scans), which this roughly halves on 2 CPU cores. Subprocesses inherit it through os.environ.
BASE_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
# XLA's older CPU fusion code generation compiles MJX's step ~1.6x faster (jaxlib 0.10.2); an XLA
# that does not know the flag aborts, so it is used only where a child process accepts it.
LEGACY_FUSION = "--xla_cpu_use_fusion_emitters=false"


def _fast_compile_flags() -> str:
  known = os.environ.get("MJX_GRAPHRL_TEST_XLA_FLAGS")  # probed once by pytest's first process
  if known is not None:
    return known
  flags = f"{BASE_FLAGS} {LEGACY_FUSION}"
  probe = subprocess.run([sys.executable, "-c", "import jax; jax.devices()"], capture_output=True, check=False,
                         env={**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": flags})
  flags = flags if probe.returncode == 0 else BASE_FLAGS
  os.environ["MJX_GRAPHRL_TEST_XLA_FLAGS"] = flags  # xdist's workers and subprocesses inherit it
  return flags


FAST_COMPILE = _fast_compile_flags()
os.environ.setdefault("XLA_FLAGS", FAST_COMPILE)
# No persistent compilation cache (train.py's default): each test compiles as a fresh run would;
# test_cli checks the cache itself with an explicit compile_cache=<dir>.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "")
# A suite started in the background from a script (`pytest ... &`, nohup) inherits an ignored SIGINT, and
# so would the CLIs that the Ctrl-C tests interrupt, which then ran on to exit 0: give them the default.
# (A Python handler is reset to the default in an exec'd child; an ignored signal stays ignored.)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
  signal.signal(signal.SIGINT, signal.default_int_handler)
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def dot_precisions(fn, *args) -> list[str]:
  """The precision of every dot_general in fn's jaxpr (nested jaxprs included)."""
  import re

  import jax

  return re.findall(r"precision=(\([^)]*\)|\w+)", str(jax.make_jaxpr(fn)(*args)))


def cpu_subprocess_env() -> dict:
  """Environment for a CLI run as a subprocess: CPU, fast compilation, the repo importable."""
  return {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT), "XLA_FLAGS": FAST_COMPILE}


def sigint_at_first_wait(monkeypatch, module) -> list:
  """Patch `module.wait_ready` (a training loop's wait on its chunk) to send this process SIGINT at its
  first call, as a Ctrl-C during the first chunk. Returns the list its calls append to."""
  real, calls = module.wait_ready, []

  def wait_ready_after_sigint(tree):
    if not calls:
      os.kill(os.getpid(), signal.SIGINT)
      time.sleep(0.05)  # the handler runs in the main thread at its next step
    calls.append(1)
    return real(tree)

  monkeypatch.setattr(module, "wait_ready", wait_ready_after_sigint)
  return calls


# Files whose tests take minutes each (whole small studies, notebooks, train.py subprocesses) run first,
# so that pytest-xdist's two workers do not end with one of them alone on a long test.
LONG_FIRST = ("test_studies.py", "test_notebooks.py", "test_ppo_run.py")


def pytest_collection_modifyitems(items):
  def rank(item):
    name = item.path.name
    return LONG_FIRST.index(name) if name in LONG_FIRST else len(LONG_FIRST)

  items.sort(key=rank)  # stable: each file keeps its own order
