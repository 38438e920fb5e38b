"""Ctrl-C for long training loops: the first press asks the loop to stop after the jitted chunk in
flight (so a checkpoint is written whole), a second press aborts at once."""

from __future__ import annotations

import os
import signal
import sys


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


def exit_skipping_teardown(code: int) -> None:
  """Flush and leave at once, without the interpreter's teardown: after Ctrl-C lands while XLA still
  compiles or runs a call, that teardown crashed (SIGSEGV, jax 0.10.2, CPU). Only for exits after
  everything worth keeping is written."""
  sys.stdout.flush()
  sys.stderr.flush()
  os._exit(code)
