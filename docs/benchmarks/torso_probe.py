"""Throwaway probe (not in the package): does the torso's body-tree depth cost the creatures speed?

Times bare `mjx.step` x 5 under vmap, random controls, for Brax's ant (with its env's MJX solver
options) and for creatures whose rigid torso is laid out as
  package   what `creature_xml` writes now (one torso body, session 6),
  chain     the old layout: a chain of welded segment bodies,
  star      every segment body directly under the head,
  one_body  the chain rewritten into one body (what the package now writes, up to its sites),
each with the Newton or the CG solver ("cg3": CG with 3 iterations; a plain name: 1, as the assets).
docs/benchmarks.md reports its numbers.

  python docs/benchmarks/torso_probe.py LEGS LAYOUTS SOLVERS   e.g.  6,18 chain,package newton,cg
PROBE_N (envs, default 4096) and PROBE_WARM (least warm-up calls, default 50) size it for a CPU.
"""

import dataclasses
import json
import os
import re
import sys
import xml.etree.ElementTree as ET

import jax
import jax.numpy as jnp
import mujoco
from brax import envs as brax_envs
from mujoco import mjx

from mjx_graphrl.benchmarks.common import time_steady
from mjx_graphrl.envs.creatures import CreatureSpec, creature_xml

N_ENVS, WARM = int(os.environ.get("PROBE_N", 4096)), int(os.environ.get("PROBE_WARM", 50))
SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}


def chain_xml(spec: CreatureSpec) -> str:
  """The old rigid torso: the jointed torso's body chain with its hinges commented out."""
  xml = creature_xml(dataclasses.replace(spec, torso_joints=True)).replace('<joint name="torso', "<!-- j")
  return re.sub(r"(<!-- j[^>]*)/>", r"\1 -->", xml)


def rewrite(xml: str, layout: str, spacing: float) -> str:
  """The chain's segment bodies moved under the head (star), or merged into it (one_body)."""
  root = ET.fromstring(xml)
  head = root.find("worldbody").find("body")
  segs, body = [], head
  while body is not None:
    segs.append(body)
    body = next((c for c in body.findall("body") if c.get("name", "").startswith("seg")), None)
  for i in range(len(segs) - 1, 0, -1):
    segs[i - 1].remove(segs[i])
  for i, seg in enumerate(segs[1:], 1):
    offset = -i * spacing
    if layout == "star":
      seg.set("pos", f"{offset} 0 0")
      head.append(seg)
      continue
    for child in list(seg):  # one_body: the segment's geoms, site and legs, shifted, into the head
      if child.tag in ("geom", "site"):
        child.set("pos", f"{offset} 0 0")
      elif child.tag == "body":
        x, y, z = map(float, child.get("pos").split())
        child.set("pos", f"{x + offset} {y} {z}")
      if child.tag != "joint":
        head.append(child)
  return ET.tostring(root, encoding="unicode")


def timed(m: mujoco.MjModel, n: int = N_ENVS, steps: int = 20, frames: int = 5) -> dict:
  """Compile seconds and steady physics steps/s of `steps` env steps (x `frames`) per jitted call,
  warmed up and timed by the benchmarks' own `time_steady`."""
  mx = mjx.put_model(m)
  d = jax.vmap(lambda _: mjx.make_data(mx).replace(qpos=jnp.asarray(m.qpos0)))(jnp.arange(n))
  d = jax.jit(jax.vmap(lambda d: mjx.forward(mx, d)))(d)

  def env_step(carry, _):
    d, key = carry
    key, k = jax.random.split(key)
    d = d.replace(ctrl=jax.random.uniform(k, (n, m.nu), minval=-1, maxval=1))
    d = jax.lax.scan(lambda d, _: (jax.vmap(lambda d: mjx.step(mx, d))(d), None), d, None, length=frames)[0]
    return (d, key), None

  f = jax.jit(lambda c: jax.lax.scan(env_step, c, None, length=steps)[0])
  timing = time_steady(f, (d, jax.random.PRNGKey(0)), window=min(10, WARM), min_warmup_calls=WARM,
                       max_warmup_calls=max(WARM, 150), timed_calls=10)
  return {"compile_s": timing["compile_s"], "steps_per_s": n * steps / timing["per_call_s"]}


def main(argv: list[str]) -> None:
  legs = [int(a) for a in argv[0].split(",")] if argv else [6, 18]
  layouts = argv[1].split(",") if len(argv) > 1 else ["chain", "star", "one_body"]
  solvers = {}  # name -> (mjtSolver, iterations), parsed before anything compiles
  for solver in argv[2].split(",") if len(argv) > 2 else ["newton"]:
    match = re.fullmatch(r"(newton|cg)(\d*)", solver)
    if match is None:
      sys.exit(f"torso_probe: unknown solver '{solver}'; use newton or cg, optionally with an iteration count")
    solvers[solver] = (SOLVERS[match[1]], int(match[2] or 1))
  ant = brax_envs.get_environment("ant", backend="mjx").sys.mj_model
  ant.opt.solver, ant.opt.iterations, ant.opt.ls_iterations = mujoco.mjtSolver.mjSOL_NEWTON, 1, 4
  ant.opt.disableflags = ant.opt.disableflags | mujoco.mjtDisableBit.mjDSBL_EULERDAMP
  rows = [{"model": "ant", **timed(ant)}]
  print(rows[-1], flush=True)
  for n_legs in legs:
    spec = CreatureSpec(num_legs=n_legs)
    for layout in layouts:
      if layout == "package":
        xml = creature_xml(spec)
      elif layout == "chain":
        xml = chain_xml(spec)
      else:
        xml = rewrite(chain_xml(spec), layout, spec.segment_spacing)
      m = mujoco.MjModel.from_xml_string(xml)
      for solver, (kind, iterations) in solvers.items():
        m.opt.solver, m.opt.iterations = kind, iterations
        rows.append({"model": f"legged{n_legs}", "layout": layout, "solver": solver, "nbody": m.nbody, **timed(m)})
        rows[-1]["x_ant"] = rows[-1]["steps_per_s"] / rows[0]["steps_per_s"]
        print(rows[-1], flush=True)
  print(json.dumps(rows))


if __name__ == "__main__":
  main(sys.argv[1:])
