"""Where one legged18 PPO update spends its GPU time: a jax.profiler trace of steady updates, summed.

  python docs/benchmarks/profile_update.py OUT.jsonl [POLICY] [PRECISION] ['{"policy": {...}, "ppo": {...}}']

Builds `benchmarks ppo`'s legged18 update (4096 envs, unroll 5 x 16, 32 minibatches, 4 epochs, plus the
JSON's overrides; NUM_ENVS=64 in the environment for a quick try on a CPU; PROFILE_ENV=ant for Brax's ant,
e.g. with '{"policy": {"hidden_sizes": [256, 256], "activation": "swish"}}', the `brax` part's policy (the
PPO settings stay legged18's, e.g. max_grad_norm 1, where the brax part's is 1e9: no matter for timing);
WARMUP=N untraced updates first (timed one by one), default 4: an ant update is short, and the slow start
lasts tens of calls), warms it up, traces two updates and sums the device's kernel time per kernel name
and per kind of kernel (matmul, copy/transpose, the rest). Appends one JSON line to OUT.jsonl; with HLO=1
in the environment also writes hlo_<policy>.txt.gz (the optimized HLO) and ops_<policy>.json (time per
kernel and hlo_op) beside it. (On the GPU a kernel's `hlo_op` names its command buffer, not its fusion,
unless command buffers are off: hence kernel names.)
It also sums kernel time by the Python source of the HLO instruction each kernel runs (the instruction's
`metadata`: a fusion carries its root op's), as `by_source_ms_per_update` (physics, policy, optimizer, ...)
and `top_lines` (file:line). A kernel maps by its `hlo_op` or else by its own name (XLA names a fusion's
kernel after it: the first of identical fusions that share one); cuBLAS gemms map only with command
buffers off (XLA_FLAGS=--xla_gpu_enable_command_buffer=), as their kernels are cuBLAS's own. The HLO keeps
one or two frames of an instruction's stack, mostly the innermost, so a shared helper's kernels count where
the helper lives: `wrappers.select` counts as "env wrappers" also where the SGD step calls it.
"""
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

import jax

import mjx_graphrl
from mjx_graphrl.algos.ppo import make_train
from mjx_graphrl.benchmarks.common import machine_info
from mjx_graphrl.benchmarks.ppo import legged_config
from mjx_graphrl.envs import make_env
from mjx_graphrl.policies import make_policy

REPO = os.path.dirname(os.path.dirname(os.path.abspath(mjx_graphrl.__file__))) + os.sep  # stripped from file names


def sanitize(name: str) -> str:
  return re.sub(r"[^A-Za-z0-9_]", "_", name)


def _table(hlo_text: str, title: str) -> dict[int, str]:
  """One of the id tables XLA prints before a module's computations (FileNames, StackFrames, ...)."""
  m = re.search(rf"^{title}\n((?:\d+ [^\n]*\n)*)", hlo_text, re.M)
  return {int(k): v for k, v in re.findall(r"^(\d+) ([^\n]*)$", m.group(1), re.M)} if m else {}


def hlo_sources(hlo_text: str) -> dict[str, tuple[tuple[str, ...], str]]:
  """Instruction name (sanitized, as kernel names are) -> (its Python stack as "file:line", innermost
  first; op_name), over every computation. Reads both metadata styles: stack_frame_id into the module's
  tables (jax >= 0.10) and source_file/source_line."""
  files = {k: v.strip('"') for k, v in _table(hlo_text, "FileNames").items()}
  locations = {}
  for k, v in _table(hlo_text, "FileLocations").items():
    f, line = re.search(r"file_name_id=(\d+)", v), re.search(r"\bline=(\d+)", v)
    locations[k] = f"{files.get(int(f.group(1)), '?') if f else '?'}:{line.group(1) if line else '?'}"
  frames = {}
  for k, v in _table(hlo_text, "StackFrames").items():
    loc, parent = re.search(r"file_location_id=(\d+)", v), re.search(r"parent_frame_id=(\d+)", v)
    frames[k] = (int(loc.group(1)) if loc else 0, int(parent.group(1)) if parent else 0)

  def stack(frame_id: int) -> tuple[str, ...]:
    out, seen = [], set()
    while frame_id in frames and frame_id not in seen:  # a frame's parent is 0 (or itself) at the top
      seen.add(frame_id)
      loc, frame_id = frames[frame_id]
      out.append(locations.get(loc, "?"))
    return tuple(out)

  out = {}
  for m in re.finditer(r"^\s*(?:ROOT\s+)?%?([\w.\-]+) = [^\n]*?metadata=\{([^}\n]*)\}", hlo_text, re.M):
    meta = m.group(2)
    op = re.search(r'op_name="([^"]*)"', meta)
    frame, f = re.search(r"stack_frame_id=(\d+)", meta), re.search(r'source_file="([^"]*)"', meta)
    if frame:
      srcs = stack(int(frame.group(1)))
    else:
      line = re.search(r"source_line=(\d+)", meta)
      srcs = (f"{f.group(1)}:{line.group(1) if line else '?'}",) if f else ()
    out[sanitize(m.group(1))] = (srcs or ("?",), op.group(1) if op else "")
  return out


def category(stack: tuple[str, ...], op_name: str) -> str:
  """What a kernel's source belongs to: the first of these found anywhere in its (short) Python stack."""
  backward = "transpose(" in op_name
  joined = " ".join(stack)
  for needle, cat in (("mujoco/mjx", "physics (mjx)"), ("brax/", "brax env"), ("optax/", "optimizer"),
                      ("mjx_graphrl/policies", "policy"), ("flax/", "policy"), ("algos/losses", "ppo losses"),
                      ("algos/normalization", "obs normalization"), ("mjx_graphrl/envs", "env wrappers"),
                      ("jax/_src/random", "rng"), ("jax/_src/prng", "rng"), ("algos/ppo", "ppo")):
    if needle in joined:
      return cat + (" backward" if backward and cat in ("policy", "ppo losses", "obs normalization") else "")
  return "other: " + stack[0].rsplit("/", 1)[-1].split(":")[0]


def kind(kernel: str) -> str:
  k = kernel.lower()
  if any(s in k for s in ("gemm", "xmma", "cutlass", "cublas", "matmul", "triton_dot", "dot")):
    return "matmul"
  if any(s in k for s in ("memcpy", "memset", "copy", "transpose")):
    return "copy/transpose"
  return "other"


out_path = sys.argv[1]
name = sys.argv[2] if len(sys.argv) > 2 else "recgcn"
precision = sys.argv[3] if len(sys.argv) > 3 else "tf32"
extra = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
env_name = os.environ.get("PROFILE_ENV", "legged18")
env = make_env(env_name)
policy = make_policy(name, env, precision=precision, **extra.get("policy", {}))
cfg = legged_config(int(os.environ.get("NUM_ENVS", 4096)), 10**9, **extra.get("ppo", {}))
fns = make_train(cfg, env, policy)
update = jax.jit(lambda s: fns.update(s)[0])
state = jax.jit(fns.init)(jax.random.PRNGKey(0))
compiled = update.lower(state).compile()
hlo_text = compiled.as_text()
sources = hlo_sources(hlo_text)
if os.environ.get("HLO") == "1":
  with gzip.open(os.path.join(os.path.dirname(os.path.abspath(out_path)), f"hlo_{name}.txt.gz"), "wt") as f:
    f.write(hlo_text)
times = []
for _ in range(int(os.environ.get("WARMUP", 4))):  # the slow start is over within a few multi-second calls
  t = time.perf_counter()
  state = jax.block_until_ready(compiled(state))
  times.append(time.perf_counter() - t)
trace_dir = tempfile.mkdtemp()
t = time.perf_counter()
with jax.profiler.trace(trace_dir):
  for _ in range(2):
    state = jax.block_until_ready(compiled(state))
traced_s = (time.perf_counter() - t) / 2

by_op, by_kind = collections.defaultdict(lambda: [0.0, 0, ""]), collections.Counter()
by_source, by_line, unmapped = collections.Counter(), collections.Counter(), collections.Counter()
by_kernel_op = collections.defaultdict(lambda: [0.0, 0])
spans, busy = [], 0.0
on_gpu = jax.default_backend() == "gpu"
device_plane = "/device:GPU" if on_gpu else "/host:CPU"
for path in glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True):
  for plane in jax.profiler.ProfileData.from_file(path).planes:
    if not plane.name.startswith(device_plane):
      continue
    for line in plane.lines:
      if on_gpu and "stream" not in line.name.lower():  # kernels and copies sit on the stream lines
        continue
      for ev in line.events:
        stats = dict(ev.stats)
        if not on_gpu and "hlo_op" not in stats:  # a CPU trace (to try the script): XLA's ops only
          continue
        op = ev.name if on_gpu else str(stats["hlo_op"])
        ms = ev.duration_ns / 1e6
        row = by_op[op]
        row[0] += ms
        row[1] += 1
        hlo_op = str(stats.get("hlo_op", ""))
        row[2] = row[2] or hlo_op[:60]
        by_kind[kind(ev.name)] += ms
        by_kernel_op[(ev.name, hlo_op)][0] += ms
        by_kernel_op[(ev.name, hlo_op)][1] += 1
        # hlo_op first: XLA compiles identical fusions to one kernel, named after the first of them, so a
        # kernel's name can be another instruction's (with command buffers on, hlo_op names the buffer).
        hit = sources.get(sanitize(hlo_op)) or sources.get(sanitize(ev.name))
        if hit:
          by_source[category(*hit)] += ms
          by_line[hit[0][0].split("site-packages/")[-1].removeprefix(REPO)] += ms
        else:
          by_source["unmapped"] += ms
          unmapped[ev.name[:60]] += ms
        busy += ms
        spans.append((ev.start_ns, ev.start_ns + ev.duration_ns))
wall_ms = (max(e for _, e in spans) - min(s for s, _ in spans)) / 1e6 if spans else float("nan")
top = sorted(by_op.items(), key=lambda kv: -kv[1][0])[:40]
copies = collections.defaultdict(lambda: [0.0, 0])  # device-to-device copies by the HLO op that made them
for (kernel, hlo_op), (ms, n) in by_kernel_op.items():
  if "memcpy" in kernel.lower():
    copies[hlo_op][0] += ms
    copies[hlo_op][1] += n
result = {
  "env": env_name, "policy": name, "precision": policy.precision, "extra": extra, **machine_info(),
  "untraced_update_s": times, "traced_update_s": traced_s,
  "kernel_ms_per_update": busy / 2, "trace_span_ms_per_update": wall_ms / 2, "kernels_per_update": len(spans) / 2,
  "by_kind_ms_per_update": {k: v / 2 for k, v in by_kind.items()},
  "xla_flags": os.environ.get("XLA_FLAGS", ""),
  "by_source_ms_per_update": {k: v / 2 for k, v in by_source.most_common()},
  "top_lines": [{"line": k, "ms_per_update": v / 2} for k, v in by_line.most_common(40)],
  "top_copies": [{"hlo_op": k, "ms_per_update": v[0] / 2, "calls_per_update": v[1] / 2}
                 for k, v in sorted(copies.items(), key=lambda kv: -kv[1][0])[:60]],
  "top_unmapped": [{"kernel": k, "ms_per_update": v / 2} for k, v in unmapped.most_common(10)],
  "top_ops": [{"op": op, "ms_per_update": ms / 2, "calls_per_update": n / 2, "hlo_op": kern}
              for op, (ms, n, kern) in top],
}
with open(out_path, "a") as f:
  f.write(json.dumps(result) + "\n")
if os.environ.get("HLO") == "1":  # every kernel, for reading against the HLO
  with open(os.path.join(os.path.dirname(os.path.abspath(out_path)), f"ops_{name}.json"), "w") as f:
    json.dump([{"kernel": k, "hlo_op": op, "ms_per_update": ms / 2, "calls_per_update": n / 2}
               for (k, op), (ms, n) in sorted(by_kernel_op.items(), key=lambda kv: -kv[1][0])], f)
print(json.dumps({k: v for k, v in result.items() if k not in ("top_ops", "top_lines", "top_unmapped", "top_copies")}))
for r in result["top_lines"][:25]:
  print(f"{r['ms_per_update']:9.2f} ms  {r['line']}")
for r in result["top_ops"][:25]:
  print(f"{r['ms_per_update']:9.1f} ms {r['calls_per_update']:8.0f}x  {r['op'][:70]:70s} {r['hlo_op'][:40]}")
