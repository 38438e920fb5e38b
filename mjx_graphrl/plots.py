"""Figures written into run directories (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def plot_consensus_curves(curves: dict, path: str | Path, title: str = "") -> None:
  """Disagreement vs time, expert (dashed) vs learned policy (solid): one panel per topology,
  one colour per swarm size. curves[(topology, N)] = {"time", "expert", "policy"} arrays."""
  topologies = list(dict.fromkeys(t for t, _ in curves))
  sizes = sorted({n for _, n in curves})
  cols = min(3, len(topologies))
  rows = (len(topologies) + cols - 1) // cols
  fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False, sharey=True)
  colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
  for ax, topology in zip(axes.flat, topologies):
    for i, n in enumerate(sizes):
      c = curves.get((topology, n))
      if c is None:
        continue
      ax.semilogy(c["time"], c["expert"], "--", color=colours[i % len(colours)], label=f"expert N={n}")
      ax.semilogy(c["time"], c["policy"], "-", color=colours[i % len(colours)], label=f"policy N={n}")
    ax.set_title(topology)
    ax.set_xlabel("time [s]")
    ax.grid(True, which="both", alpha=0.3)
  for ax in axes[:, 0]:
    ax.set_ylabel("disagreement")
  for ax in list(axes.flat)[len(topologies):]:
    ax.axis("off")
  axes.flat[0].legend(fontsize=7)
  if title:
    fig.suptitle(title)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)


def plot_metric(steps, values, path: str | Path, ylabel: str, xlabel: str = "iteration", log: bool = False) -> None:
  """One training curve."""
  fig, ax = plt.subplots(figsize=(5, 3.2))
  (ax.semilogy if log else ax.plot)(steps, values)
  ax.set_xlabel(xlabel)
  ax.set_ylabel(ylabel)
  ax.grid(True, alpha=0.3)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  plt.close(fig)
