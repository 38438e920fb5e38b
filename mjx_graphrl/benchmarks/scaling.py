"""Scaling of `python train.py` over the devices of one host: the same run on 1 and on k devices at
k times the env batch, side by side in one call.

`python -m mjx_graphrl.benchmarks scaling [--devices 1 2] [--env legged18] [--policy recgcn]
    [--envs-per-device 4096] [--timesteps 10000000] [--evals 8] [--set algo.KEY=VALUE ...]`

Each device count d runs train.py in its own process that sees only the first d GPUs
(CUDA_VISIBLE_DEVICES; `--cpu` forces d host devices instead, to try the benchmark without GPUs), with
algo.num_envs = d x --envs-per-device and the same total env steps. The d-device run evaluates
--evals / d times, so that each of its jitted chunks holds as many updates, of the same work per
device, as a chunk of the 1-device run: on a host without a bottleneck the chunks take equally long.
Per run: steady env-steps/s (median over the chunks after the first, whose first calls on a GPU run
slowly; metrics.csv's rates and chunk times are the jitted chunks' alone, neither compile nor
evaluation), median seconds per update (a chunk over its updates), the process's wall time
and the final evaluation return. Against 1 device: `speedup` (target >= 0.9 d) and `update_time_ratio`
(target <= 1.1). `--plot` overlays the return curves over env steps.
"""

from __future__ import annotations

import os
import platform
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

from mjx_graphrl.benchmarks.common import format_table, library_versions, plot_file, write_jsonl
from mjx_graphrl.errors import ArgumentParser, positive_int, writable_file
from mjx_graphrl.logger import evaluation_rows

TRAIN_PY = Path(__file__).resolve().parents[2] / "train.py"
FIXED_KEYS = ("algo.num_envs", "algo.total_timesteps", "algo.num_evals", "algo.num_seeds", "run_dir", "resume", "env",
              "policy", "algo")  # (num_seeds > 1 runs on one device: the runs on more would fail)


def read_chunks(metrics_csv: Path) -> list[dict]:
  """The rows of metrics.csv that end a chunk (those with an evaluation), each with the number of
  updates its chunk ran. Returns [{update, updates, env_steps, eval_return, env_steps_per_s, chunk_s}]."""
  out, prev = [], 0
  for r in evaluation_rows(metrics_csv):
    update = int(r["update"])
    out.append({"update": update, "updates": update - prev, "env_steps": int(r["env_steps"]),
                "eval_return": float(r["eval_return"]), "env_steps_per_s": float(r["env_steps_per_s"]),
                "chunk_s": float(r["chunk_s"])})
    prev = update
  return out


def summarize(chunks: list[dict]) -> dict:
  """Steady rate and seconds per update from the chunks after the first (all of them if only one)."""
  steady = chunks[1:] or chunks
  if len(chunks) < 2:  # its one chunk ran the program's first calls: its rate is no steady rate
    print("warning: a run of one chunk: its rate is a first chunk's; give more --timesteps or --evals",
          file=sys.stderr, flush=True)
  return {"chunks": len(chunks), "steady_steps_per_s": statistics.median(c["env_steps_per_s"] for c in steady),
          "update_s": statistics.median(c["chunk_s"] / c["updates"] for c in steady),
          "env_steps": chunks[-1]["env_steps"], "final_return": chunks[-1]["eval_return"]}


def compare(rows: list[dict]) -> None:
  """Add speedup and update-time ratio against the 1-device row (when there is one) to every row."""
  base = next((r for r in rows if r["devices"] == 1), None)
  if base is None:
    return
  for r in rows:
    r["speedup"] = r["steady_steps_per_s"] / base["steady_steps_per_s"]
    r["speedup_target"] = 0.9 * r["devices"]
    r["update_time_ratio"] = r["update_s"] / base["update_s"]


def child_env(devices: int, cpu: bool) -> dict:
  env = {**os.environ, "NCCL_NVLS_ENABLE": "0"}  # NVLink multicast stays off on these hosts
  if cpu:
    env["JAX_PLATFORMS"] = "cpu"
    flags = re.sub(r"--xla_force_host_platform_device_count=\d+", "", env.get("XLA_FLAGS", ""))
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
  else:
    env["CUDA_VISIBLE_DEVICES"] = ",".join(str(i) for i in range(devices))
  return env


def run_one(devices: int, args, run_dir: Path) -> tuple[dict, list[dict]]:
  """train.py on `devices` devices. Returns (its row: chunks summarized, its chunks from metrics.csv)."""
  cmd = [sys.executable, str(TRAIN_PY), f"env={args.env}", f"policy={args.policy}", "algo=ppo",
         f"algo.num_envs={devices * args.envs_per_device}", f"algo.total_timesteps={args.timesteps}",
         f"algo.num_evals={args.evals // devices}", f"run_dir={run_dir}", *args.set]
  print(f"== {devices} device(s): {' '.join(cmd[1:])}", flush=True)
  t0 = time.perf_counter()
  # Its stdout is echoed line by line as it comes (a run may take minutes) and kept to read the device count.
  lines = []

  def echo():
    for line in proc.stdout:
      print(line, end="", flush=True)
      lines.append(line)

  with subprocess.Popen(cmd, env=child_env(devices, args.cpu), stdout=subprocess.PIPE, text=True) as proc:
    try:
      echo()
    except KeyboardInterrupt:
      # Ctrl-C at a terminal (or from `timeout`) reaches the whole process group, train.py too: it stops
      # after its chunk in flight and saves a checkpoint, echoed before this process says it was
      # interrupted. A second Ctrl-C kills it, as a SIGINT sent to this process alone needs.
      try:
        echo()
        proc.wait()
      except KeyboardInterrupt:
        proc.kill()
      raise
  wall = time.perf_counter() - t0
  found = re.search(r"on (\d+) device\(s\)", "".join(lines))
  if proc.returncode != 0 or found is None:
    raise SystemExit(f"error: train.py on {devices} device(s) failed (exit {proc.returncode}); see its output above")
  if int(found.group(1)) != devices:  # e.g. fewer GPUs than asked for: CUDA_VISIBLE_DEVICES cannot add any
    raise SystemExit(f"error: train.py saw {found.group(1)} device(s) where {devices} were asked for; this host "
                     "has fewer (`--cpu` dry-runs the benchmark on forced CPU devices)")
  chunks = read_chunks(run_dir / "metrics.csv")
  return {"benchmark": "scaling", "env": args.env, "policy": args.policy, "devices": devices,
          "devices_seen": int(found.group(1)), "num_envs": devices * args.envs_per_device,
          **summarize(chunks), "wall_s": wall, "run_dir": str(run_dir)}, chunks


def plot_curves(runs: dict[str, list[dict]], path: Path, title: str) -> None:
  """Evaluation return over env steps, one line per run: runs[label] = read_chunks(...)."""
  from matplotlib.figure import Figure

  fig = Figure(figsize=(5.5, 3.5))  # no pyplot, as plots.py
  ax = fig.subplots()
  for label, chunks in runs.items():
    ax.plot([c["env_steps"] for c in chunks], [c["eval_return"] for c in chunks], "o-", label=label)
  ax.set_xlabel("env steps")
  ax.set_ylabel("evaluation return")
  ax.set_title(title)
  ax.grid(True, alpha=0.3)
  ax.legend()
  fig.tight_layout()
  Path(path).parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=110)


def gpu_names() -> list[str]:
  """The local NVIDIA GPUs' names from nvidia-smi, [] where there is none (the parent never starts JAX,
  so the GPUs stay free for train.py)."""
  try:
    out = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True,
                         text=True, check=True).stdout
  except (OSError, subprocess.CalledProcessError):
    return []
  return [line.strip() for line in out.splitlines() if line.strip()]


def main(argv: list[str]) -> int:
  p = ArgumentParser(prog="python -m mjx_graphrl.benchmarks scaling", description=__doc__)
  p.add_argument("--devices", type=int, nargs="+", default=[1, 2], help="device counts to run, e.g. 1 2 4 8")
  p.add_argument("--env", default="legged18", help="default: %(default)s")
  p.add_argument("--policy", default="recgcn", help="default: %(default)s")
  p.add_argument("--envs-per-device", type=positive_int, default=4096, help="default: %(default)s")
  p.add_argument("--timesteps", type=positive_int, default=10_000_000, help="env steps of every run")
  p.add_argument("--evals", type=positive_int, default=8, help="evaluations of the 1-device run (d devices: evals / d)")
  p.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", help="more train.py overrides")
  p.add_argument("--cpu", action="store_true", help="force d CPU devices instead of using GPUs (a dry run)")
  p.add_argument("--run-root", default=None, help="run directories go here (default runs/scaling-<time>)")
  p.add_argument("--out", type=writable_file, default=None, help="append JSON lines here")
  p.add_argument("--plot", type=plot_file, default=None, help="return curves PNG (default <run-root>/scaling.png)")
  args = p.parse_args(argv)
  if not TRAIN_PY.is_file():
    p.error(f"needs train.py at {TRAIN_PY}: run it from a checkout of the repository")
  from mjx_graphrl.envs import env_names
  from mjx_graphrl.policies import policy_names

  for group, choices in (("env", env_names()), ("policy", policy_names())):  # before any run starts
    if getattr(args, group) not in choices:  # (train.py refuses it only then, and this exits 1)
      p.error(f"unknown {group} '{getattr(args, group)}'; valid choices: {', '.join(choices)}")
  if any(d < 1 for d in args.devices) or len(set(args.devices)) != len(args.devices):
    p.error(f"--devices takes distinct counts >= 1, got {args.devices}")
  if any(args.evals % d for d in args.devices):
    p.error(f"--evals ({args.evals}) must be a positive multiple of every device count {args.devices}, so "
            "that every run's chunks hold the same number of updates")
  if args.evals // max(args.devices) < 2:
    p.error(f"--evals ({args.evals}) gives the {max(args.devices)}-device run fewer than 2 chunks; its steady rate "
            f"leaves out the first (compile) chunk: use --evals >= {2 * max(args.devices)}")
  fixed = [s for s in args.set if s.lstrip("+").partition("=")[0] in FIXED_KEYS]
  if fixed:
    p.error(f"--set cannot change what the benchmark sets itself: {' '.join(fixed)}")
  gpus = [] if args.cpu else gpu_names()
  if not args.cpu and len(gpus) < max(args.devices):
    p.error(f"asked for {max(args.devices)} GPUs, nvidia-smi finds {len(gpus)}; --cpu dry-runs the benchmark "
            "on forced CPU devices")
  root = Path(args.run_root or f"runs/scaling-{time.strftime('%Y%m%d-%H%M%S')}")
  if root.exists() and not root.is_dir():
    p.error(f"--run-root {root} is a file, not a directory")
  held = [f"devices{d}" for d in args.devices if (root / f"devices{d}" / "metrics.csv").exists()]
  if held:  # train.py refuses a run dir that holds a run, but only once the runs before it are done
    p.error(f"--run-root {root} holds runs of an earlier benchmark ({', '.join(held)}); choose another")
  if args.cpu and args.env != "consensus":
    from mjx_graphrl.algos.ppo_run import forced_cpu_devices_can_hang  # (here: it imports the envs and policies)

    can_hang, cores = forced_cpu_devices_can_hang(max(args.devices))
    if can_hang:  # train.py refuses these too (ppo_run.sharding_for), but only after the runs with fewer devices
      p.error(f"--cpu: {max(args.devices)} forced devices on {cores} cores can hang in jaxlib's batched LAPACK "
              f"(MJX's solver, every env but consensus); use fewer devices than cores, or --env consensus")
  root.mkdir(parents=True, exist_ok=True)

  info = {"device": gpus[0] if gpus else "cpu", "python": platform.python_version(), "versions": library_versions()}
  rows, curves = [], {}
  for d in sorted(args.devices):
    row, chunks = run_one(d, args, root / f"devices{d}")
    rows.append({**row, **info})
    curves[f"{d} device(s), {row['num_envs']} envs"] = chunks
    compare(rows)  # against the 1-device row, which runs first
    write_jsonl(rows[-1:], args.out)  # each run's row as soon as it is done: a later run may be cut off
  plot = Path(args.plot or root / "scaling.png")
  plot_curves(curves, plot, f"{args.env} {args.policy}, {args.timesteps:,} env steps")
  print(format_table(rows, [
    ("devices", "devices"), ("num_envs", "envs"), ("steady_steps_per_s", "steady steps/s"), ("speedup", "speedup"),
    ("speedup_target", "target"), ("update_s", "s/update"), ("update_time_ratio", "vs 1 device"),
    ("final_return", "final return"), ("wall_s", "wall s")]))
  print(f"return curves: {plot}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main(sys.argv[1:]))
