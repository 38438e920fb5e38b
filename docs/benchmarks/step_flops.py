"""Throwaway probe (not in the package): where a physics step of the creatures goes, by XLA's own
count of the compiled `mjx.step`'s floating-point operations and bytes, against Brax's ant.

XLA's cost analysis counts a while loop's body once, so the counts hold one Newton iteration and one
line-search step; the creatures and the ant both run 1 Newton iteration, so the comparison is fair up
to the line search. The ant gets the options Brax's ant env sets on its mjx model (Newton, 1 iteration,
4 line-search steps, eulerdamp off), which its `mj_model` does not carry. It says what the GPU has
to do, not how fast it does it (that is `python -m mjx_graphrl.benchmarks envs`): the operations hardly
depend on the backend, the bytes follow the compiler's fusions and so only roughly.

  python docs/benchmarks/step_flops.py [BATCH]
"""

import contextlib
import io
import re
import sys

import jax
import jax.numpy as jnp
import mujoco

with contextlib.redirect_stdout(io.StringIO()):
  from mujoco import mjx

import brax.envs

from mjx_graphrl.envs import make_env


def cost(m: mujoco.MjModel, batch: int) -> tuple[float, float, int]:
  """(flops, bytes) per env of one vmapped `mjx.step` at `batch` envs, and the constraint rows MJX
  allocates (every limited joint and every possible contact, always)."""
  mx = mjx.put_model(m)
  d0 = mjx.make_data(mx)
  d = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), d0)
  c = jax.jit(jax.vmap(lambda d: mjx.step(mx, d))).lower(d).compile().cost_analysis()
  c = c[0] if isinstance(c, list) else c
  return c["flops"] / batch, c.get("bytes accessed", 0.0) / batch, d0.efc_J.shape[0]


def variants(m0: mujoco.MjModel, xml: str | None):
  yield ("as registered" if xml is not None else "as Brax runs it"), m0
  m = m0.__copy__()
  m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
  yield "no constraints (no contacts, no limits)", m
  if xml is not None:  # the creature with its leg joints' ranges dropped
    yield "no joint limits", mujoco.MjModel.from_xml_string(
      re.sub(r'(<joint name="leg[^>]*?) range="[^"]*"', r'\1 limited="false"', xml))
  m = m0.__copy__()
  m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
  yield "elliptic friction cones", m


def brax_ant() -> mujoco.MjModel:
  m = brax.envs.get_environment("ant", backend="mjx").sys.mj_model.__copy__()
  m.opt.solver, m.opt.iterations, m.opt.ls_iterations = mujoco.mjtSolver.mjSOL_NEWTON, 1, 4
  m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
  return m


def main(batch: int = 64) -> None:
  models = [("ant", brax_ant(), None)]
  for name in ("legged6", "legged10", "legged18"):
    env = make_env(name)
    models.append((name, env.mj_model, env.xml))
  ant_flops = None
  print(f"jax {jax.__version__}, mujoco {mujoco.__version__}, {batch} envs; per env and physics step")
  print("| model | variant | nv | constraint rows | MFLOP | x ant | MB accessed |")
  print("|---|---|---|---|---|---|---|")
  for name, m0, xml in models:
    for label, m in variants(m0, xml):
      flops, nbytes, rows = cost(m, batch)
      ant_flops = ant_flops or flops
      print(f"| {name} | {label} | {m.nv} | {rows} | {flops / 1e6:.3f} | {flops / ant_flops:.2f} | "
            f"{nbytes / 1e6:.3f} |", flush=True)


if __name__ == "__main__":
  main(*(int(a) for a in sys.argv[1:]))
