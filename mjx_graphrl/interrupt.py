"""Ctrl-C for long training loops: the first press asks the loop to stop after the jitted chunk in
flight (so a checkpoint is written whole), a second press aborts at once."""

from __future__ import annotations

import _thread
import os
import signal
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor


class StopRequest:
  """`with StopRequest() as stop: ... if stop.requested: break` — SIGINT sets `requested`."""

  def __init__(self):
    self.requested = False
    self._previous = None

  def _handle(self, signum, frame):
    if self.requested:  # second Ctrl-C: the user means it
      signal.signal(signal.SIGINT, self._previous or signal.default_int_handler)
      raise KeyboardInterrupt
    self.requested = True
    print("\nCtrl-C: stopping after the current chunk and saving a checkpoint (Ctrl-C again to abort)",
          file=sys.stderr, flush=True)

  def __enter__(self) -> StopRequest:
    try:
      self._previous = signal.signal(signal.SIGINT, self._handle)
    except ValueError:  # not the main thread: leave Ctrl-C as it is
      self._previous = None
    return self

  def __exit__(self, *exc) -> None:
    if self._previous is not None:
      signal.signal(signal.SIGINT, self._previous)


class HeldCtrlC:
  """Ctrl-C held back while a command starts: a KeyboardInterrupt raised inside an extension's
  initialization (jaxlib's, orbax's, MuJoCo's) crashed the process without a word (SIGSEGV) or turned
  into an ImportError, and one raised inside Hydra's composition into a garbled config error (train.py:
  13 of 20 tries half a second in, 1 of 8 at 2.6 s). A press is answered at `release()` (a
  KeyboardInterrupt); a second press prints `message` and leaves at once, for nothing is written yet."""

  def __init__(self, message: str):
    self.message, self.pressed = message, False
    self._previous = signal.signal(signal.SIGINT, self._hold)

  def _hold(self, signum, frame):
    if self.pressed:
      print(self.message, file=sys.stderr)
      exit_skipping_teardown(130)
    self.pressed = True

  def release(self) -> None:
    if self._previous is not None:
      signal.signal(signal.SIGINT, self._previous)
      self._previous = None
    if self.pressed:
      raise KeyboardInterrupt


def wait_ready(tree, poll_s: float = 0.005):
  """Wait until every jax array in `tree` is computed, in short sleeps rather than one blocking call
  into XLA, and return `tree`. Python runs signal handlers only between its own steps: while the main
  thread sat in a device_get for a minutes-long jitted chunk, Ctrl-C was neither acknowledged nor,
  pressed again, able to abort until the chunk ended."""
  import jax

  pending = [x for x in jax.tree_util.tree_leaves(tree) if isinstance(x, jax.Array)]
  while pending:
    pending = [x for x in pending if not x.is_ready()]
    if pending:
      time.sleep(poll_s)
  return tree


def exit_skipping_teardown(code: int) -> None:
  """Flush and leave at once, without the interpreter's teardown: after Ctrl-C lands while XLA still
  compiles or runs a call, that teardown crashed (SIGSEGV, jax 0.10.2, CPU). Only for exits after
  everything worth keeping is written."""
  sys.stdout.flush()
  sys.stderr.flush()
  os._exit(code)


def redeliver_swallowed_ctrl_c() -> None:
  """A KeyboardInterrupt raised while Python runs a garbage-collector callback (jax registers one) is
  reported as "Exception ignored" and lost, so that Ctrl-C did not stop a study (seen once in CI): this
  delivers such a Ctrl-C to the main thread again, outside the callback. For the command-line tools."""
  previous = sys.unraisablehook

  def hook(unraisable):
    if unraisable.exc_type is KeyboardInterrupt:
      # As if SIGINT came again, from another thread a moment later: done here, its handler would run
      # at once, still inside the callback, and be lost the same way.
      timer = threading.Timer(0.1, _thread.interrupt_main)
      timer.daemon = True  # a program that ends meanwhile does not wait for it
      timer.start()
      return
    previous(unraisable)

  sys.unraisablehook = hook


def one_line_warnings() -> None:
  """A command line's warnings as one line each, like its errors (not Python's file:line and source echo)."""
  import warnings

  warnings.formatwarning = lambda message, category, filename, lineno, line=None: f"warning: {message}\n"


def run_command(main, *args) -> None:
  """The `if __name__ == "__main__":` of a command-line tool whose `main(*args)` returns its exit code,
  130 once Ctrl-C stopped it with what it keeps already written: that exit skips the teardown. Its
  warnings print as one line each (one_line_warnings), as train.py's do."""
  one_line_warnings()
  redeliver_swallowed_ctrl_c()
  code = main(*args)
  if code == 130:
    exit_skipping_teardown(code)
  sys.exit(code)


def compile_ahead(pool: ThreadPoolExecutor, jitted, *args) -> Future:
  """Start tracing and compiling `jitted` for `args` on a worker thread: a Future of the executable
  (called without its static args). XLA compiles outside the GIL, so the evaluation's and the last
  chunk's compiles overlap the first chunk's instead of adding to the wall time."""
  return pool.submit(lambda: jitted.lower(*args).compile())


def wait_compiled(future: Future, stop: StopRequest | None):
  """compile_ahead's executable, or None once `stop` is requested while XLA still compiles it (which,
  on a CPU, may take minutes: the run stops then rather than compile and run one more chunk)."""
  while stop is not None and not future.done():
    if stop.requested:
      return None
    time.sleep(0.005)
  return future.result()
