"""Throwaway probe (not in the package): what the CG solver, cheaper per step on MJX, does to the
creatures' contacts, measured with MuJoCo's C engine (the same solver options as MJX's).

Steps legged18 (assets/legged18.xml) with smooth random controls under each solver setting, 5 seeds of
up to 1000 steps, each ending as an episode does when the head leaves the healthy band (z < 0.2 or
> 1.0), and reports the steps survived and the mean and largest penetration of the feet into the
floor, against Newton with 100 iterations (a converged reference).

  python docs/benchmarks/solver_quality.py [ASSET]
"""

import sys

import mujoco
import numpy as np

NEWTON, CG = mujoco.mjtSolver.mjSOL_NEWTON, mujoco.mjtSolver.mjSOL_CG
SETTINGS = [("newton 1/4 (the creatures')", NEWTON, 1, 4), ("cg 1/4", CG, 1, 4), ("cg 2/4", CG, 2, 4),
            ("cg 3/4", CG, 3, 4), ("newton 100/50 (reference)", NEWTON, 100, 50)]


def rollout(xml: str, solver, iterations: int, ls_iterations: int, steps: int = 1000, seed: int = 0):
  """Per-step mean penetration over contacts [T] (m), T <= steps the steps before the head left the
  healthy band."""
  m = mujoco.MjModel.from_xml_string(xml)
  m.opt.solver, m.opt.iterations, m.opt.ls_iterations = solver, iterations, ls_iterations
  d, rng = mujoco.MjData(m), np.random.default_rng(seed)
  u, pen = np.zeros(m.nu), []
  for _ in range(steps):
    u = 0.9 * u + 0.3 * rng.uniform(-1, 1, m.nu)  # low-pass noise: a gait-like, not jittery, control
    d.ctrl[:] = np.clip(u, -1, 1)
    mujoco.mj_step(m, d)
    dist = d.contact.dist[:d.ncon]
    pen.append(-dist[dist < 0].sum() / max(1, d.ncon))
    if not 0.2 <= d.qpos[2] <= 1.0:
      break
  return np.array(pen)


def main(argv: list[str]) -> None:
  xml = open(argv[0] if argv else "assets/legged18.xml").read()
  print("| solver iterations/ls | mean steps survived (of 1000) | mean penetration mm | max penetration mm |")
  print("|---|---|---|---|")
  for name, solver, it, ls in SETTINGS:
    pens = [rollout(xml, solver, it, ls, seed=seed) for seed in range(5)]
    pen = np.concatenate(pens)
    print(f"| {name} | {np.mean([len(p) for p in pens]):.0f} | {pen.mean() * 1e3:.2f} | {pen.max() * 1e3:.2f} |")


if __name__ == "__main__":
  main(sys.argv[1:])
