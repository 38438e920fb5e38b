"""Figures written into run directories (matplotlib, no display needed).

Every figure here is a `matplotlib.figure.Figure` of its own, never pyplot's: nothing selects a backend
or keeps a figure alive, so a notebook or script that imports this keeps its own plotting setup."""

from __future__ import annotations

from pathlib import Path

import matplotlib
from matplotlib.figure import Figure


def plot_consensus_curves(curves: dict, path: str | Path, title: str = "") -> None:
  """Disagreement vs time, expert (dashed) vs learned policy (solid): one panel per topology,
  one colour per swarm size. curves[(topology, N)] = {"time", "expert", "policy"} arrays."""
  topologies = list(dict.fromkeys(t for t, _ in curves))
  sizes = sorted({n for _, n in curves})
  cols = min(3, len(topologies))
  rows = (len(topologies) + cols - 1) // cols
  fig = Figure(figsize=(4.2 * cols, 3.2 * rows))
  axes = fig.subplots(rows, cols, squeeze=False, sharey=True)
  colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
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


def plot_metric(steps, values, path: str | Path, ylabel: str, xlabel: str = "iteration", log: bool = False) -> None:
  """One training curve."""
  fig = Figure(figsize=(5, 3.2))
  ax = fig.subplots()
  (ax.semilogy if log else ax.plot)(steps, values)
  ax.set_xlabel(xlabel)
  ax.set_ylabel(ylabel)
  ax.grid(True, alpha=0.3)
  fig.tight_layout()
  fig.savefig(path, dpi=110)


def plot_learning_curve(metrics_csv: str | Path, path: str | Path, title: str = "") -> Figure | None:
  """A PPO run's returns against env steps, from its metrics.csv: the deterministic evaluation at each
  chunk's end (bold; one thin line per seed where there are several) over the mean return of the
  training episodes that ended in each update (faint). Returns the figure; None (and no file) where no
  row has a finite return yet."""
  import csv

  from mjx_graphrl.logger import evaluation_rows

  with Path(metrics_csv).open() as f:
    rows = list(csv.DictReader(f))
  eval_rows = evaluation_rows(metrics_csv)

  def column(name, rows):
    pts = [(float(r["env_steps"]), float(r[name])) for r in rows if r.get(name) not in (None, "")]
    return [p for p in pts if p[1] == p[1]]  # NaN: no episode ended / no evaluation

  evals = column("eval_return", eval_rows)
  train = column("episode_return", rows)
  if not evals and not train:
    return None
  fig = Figure(figsize=(6, 3.6))
  ax = fig.subplots()
  if train:
    ax.plot(*zip(*train), ".-", color="0.6", lw=0.8, ms=3, label="training episodes (mean)")  # (a lone point too)
  seeds = sorted((k for k in rows[0] if k.startswith("eval_return_seed")), key=lambda k: int(k[16:]))
  if len(seeds) > 1:
    for k in seeds:
      if pts := column(k, eval_rows):
        ax.plot(*zip(*pts), color="C0", lw=0.6, alpha=0.4)
  if evals:
    label = f"evaluation (mean of {len(seeds)} seeds)" if len(seeds) > 1 else "evaluation"
    ax.plot(*zip(*evals), "o-", color="C0", lw=1.8, ms=3, label=label)
  ax.set_xlabel("env steps")
  ax.set_ylabel("episode return")
  ax.grid(True, alpha=0.3)
  ax.legend(fontsize=8)
  if title:
    ax.set_title(title)
  fig.tight_layout()
  fig.savefig(path, dpi=110)
  return fig
