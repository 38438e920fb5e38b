"""Procedural MJCF for centipede-like creatures: a chain of torso segments, each carrying a pair of legs.

Segment i sits `segment_spacing` * i behind the head (-x), so the creature faces +x; a site `seg{i}`
marks each segment's centre. A rigid torso (no `torso_joints`) is one body, `seg0`, holding every
segment's sphere and every leg: welding bodies together changes nothing physical, and MJX walks the
body tree level by level, so a chain of S bodies would cost S - 1 more levels per pass (legged18:
11 levels instead of 3). With `torso_joints`, segment i + 1 is a body of its own, a child of segment
i through a yaw hinge. Every leg is a chain of `joints_per_leg` hinges: joint 0 is the hip (yaw,
about z), the others pitch the leg up/down (about x). Axes are mirrored on the right side, so a
positive control means the same motion on both sides (hip: swing backward; pitch: push the foot
down). A small sphere at each leg's tip is its foot.

Physics is chosen for MJX speed, as Brax's ant does: the only collision pairs are feet (and, with
`torso_contacts`, torso spheres) against the floor, set through contype/conaffinity; Newton with one
iteration and few line-search steps; Euler damping disabled (joint damping is then explicit, which
armature keeps stable). The env (`legged.py`) can override the solver options and the frame skip.

CLI: `python -m mjx_graphrl.envs.creatures --legs 18 --joints-per-leg 2 --out assets/legged18.xml`.
"""

from __future__ import annotations

import dataclasses
import numbers
import sys
from pathlib import Path

from mjx_graphrl.config import check
from mjx_graphrl.errors import ArgumentParser, ConfigError, check_output_path


def valid_num_legs(num_legs) -> bool:
  """The creatures' rule for num_legs (CreatureSpec, LeggedConfig, the benchmarks' centipede graph): an
  even integer >= 4, for num_legs / 2 torso segments of a left and a right leg."""
  return isinstance(num_legs, numbers.Integral) and not isinstance(num_legs, bool) and num_legs >= 4 \
      and num_legs % 2 == 0


@dataclasses.dataclass(frozen=True)
class CreatureSpec:
  """Body plan of one creature (geometry in metres, angles in degrees)."""

  num_legs: int = 6
  """Total legs: even and >= 4; there are num_legs / 2 torso segments."""
  joints_per_leg: int = 2
  """Hinges per leg: 1 = hip only, 2 = hip + knee, more = the multi-joint variant."""
  torso_joints: bool = False
  """Passive yaw hinges (spring + damper) between consecutive torso segments; off: a rigid torso."""
  torso_contacts: bool = False
  """Torso spheres also collide with the floor (feet always do)."""
  segment_radius: float = 0.15
  """Radius of each torso sphere."""
  segment_spacing: float = 0.4
  """Distance between consecutive segment centres along x."""
  thigh_length: float = 0.25
  """Horizontal outward length of the first leg link (joints_per_leg >= 2)."""
  shin_reach: float = 0.15
  """Outward (y) extent of the lower leg, split evenly over the pitch links."""
  shin_drop: float = 0.35
  """Downward (z) extent of the lower leg, split evenly over the pitch links."""
  limb_radius: float = 0.05
  """Capsule radius of the leg links."""
  foot_radius: float = 0.05
  """Radius of the contact sphere at each leg's tip."""
  hip_range: float = 30.0
  """Hip yaw range is [-hip_range, hip_range]."""
  pitch_range: float = 30.0
  """Each pitch hinge's range is [-pitch_range, pitch_range]."""
  torso_joint_range: float = 20.0
  """Range of the torso yaw hinges."""
  torso_stiffness: float = 5.0
  """Spring stiffness of the torso hinges (about their zero angle)."""
  gear: float = 30.0
  """Motor gear: torque = gear * ctrl, ctrl in [-1, 1]."""
  density: float = 5.0
  """Geom density (Brax ant's value: with armature 1 the joints stay well conditioned)."""
  armature: float = 1.0
  """Joint armature of every hinge."""
  damping: float = 1.0
  """Joint damping of every hinge."""
  timestep: float = 0.01
  """Physics timestep (the env steps `frame_skip` of these per control step)."""
  iterations: int = 1
  """Newton solver iterations."""
  ls_iterations: int = 4
  """Line-search iterations per Newton iteration."""

  def __post_init__(self):
    check(valid_num_legs(self.num_legs), f"creature: num_legs must be an even integer >= 4, got {self.num_legs}")
    check(isinstance(self.joints_per_leg, int) and self.joints_per_leg >= 1,
          f"creature: joints_per_leg must be an integer >= 1, got {self.joints_per_leg}")
    for name in ("segment_radius", "segment_spacing", "shin_drop", "limb_radius", "foot_radius",
                 "gear", "density", "timestep"):
      check(getattr(self, name) > 0, f"creature: {name} must be > 0, got {getattr(self, name)}")
    for name in ("thigh_length", "shin_reach", "armature", "damping", "torso_stiffness"):
      check(getattr(self, name) >= 0, f"creature: {name} must be >= 0, got {getattr(self, name)}")
    for name in ("hip_range", "pitch_range", "torso_joint_range"):
      check(0 < getattr(self, name) < 180, f"creature: {name} must be in (0, 180), got {getattr(self, name)}")
    check(self.iterations >= 1, f"creature: iterations must be >= 1, got {self.iterations}")
    check(self.ls_iterations >= 1, f"creature: ls_iterations must be >= 1, got {self.ls_iterations}")

  @property
  def num_segments(self) -> int:
    return self.num_legs // 2

  @property
  def spawn_height(self) -> float:
    """Torso height at which the feet of the zero pose sit just above the floor."""
    return self.shin_drop + self.foot_radius + 0.05

  def leg_links(self, side: int) -> list[tuple[float, float, float]]:
    """Link vectors (in the parent frame at zero angles) of one leg; side +1 left (+y), -1 right."""
    if self.joints_per_leg == 1:
      return [(0.0, side * (self.thigh_length + self.shin_reach), -self.shin_drop)]
    n = self.joints_per_leg - 1
    lower = (0.0, side * self.shin_reach / n, -self.shin_drop / n)
    return [(0.0, side * self.thigh_length, 0.0)] + [lower] * n


def _f(x: float) -> str:
  """Deterministic short number formatting (the committed XMLs are compared as text)."""
  s = f"{x:.6g}"
  return "0" if s == "-0" else s


def _v(*xs: float) -> str:
  return " ".join(_f(x) for x in xs)


def leg_joint_name(leg: int, k: int) -> str:
  return f"leg{leg}_j{k}"


def creature_xml(spec: CreatureSpec) -> str:
  """The MJCF text of a creature. Legs are numbered 2 * segment + (0 left, 1 right)."""
  ind = "  "
  out = [
    f'<mujoco model="{model_name(spec)}">',
    f'{ind}<compiler angle="degree" autolimits="true"/>',
    (f'{ind}<option timestep="{_f(spec.timestep)}" solver="Newton" iterations="{spec.iterations}" '
     f'ls_iterations="{spec.ls_iterations}">'),
    f'{ind * 2}<flag eulerdamp="disable"/>',
    f'{ind}</option>',
    f'{ind}<default>',
    f'{ind * 2}<joint type="hinge" armature="{_f(spec.armature)}" damping="{_f(spec.damping)}"/>',
    (f'{ind * 2}<geom contype="0" conaffinity="0" condim="3" density="{_f(spec.density)}" '
     'friction="1 0.5 0.5" rgba="0.7 0.5 0.3 1"/>'),
    f'{ind * 2}<motor ctrlrange="-1 1" gear="{_f(spec.gear)}"/>',
    f'{ind}</default>',
    f'{ind}<worldbody>',
    f'{ind * 2}<light directional="true" pos="0 0 3" dir="0 0 -1"/>',
    f'{ind * 2}<geom name="floor" type="plane" size="0 0 0.05" conaffinity="1" rgba="0.8 0.9 0.8 1"/>',
  ]
  actuated: list[str] = []

  def leg(depth: int, leg_id: int, side: int, x: float) -> list[str]:
    """A leg hanging from the body open at `depth`, its hip at (x, side * segment_radius, 0) there."""
    lines, pad, pos = [], depth, (x, side * spec.segment_radius, 0.0)
    links = spec.leg_links(side)
    for k, link in enumerate(links):
      name = leg_joint_name(leg_id, k)
      actuated.append(name)
      lines.append(f'{ind * pad}<body name="{name}_body" pos="{_v(*pos)}">')
      if k == 0:
        lines.append(f'{ind * (pad + 1)}<joint name="{name}" axis="0 0 {side}" '
                     f'range="{_v(-spec.hip_range, spec.hip_range)}"/>')
      else:
        lines.append(f'{ind * (pad + 1)}<joint name="{name}" axis="{-side} 0 0" '
                     f'range="{_v(-spec.pitch_range, spec.pitch_range)}"/>')
      lines.append(f'{ind * (pad + 1)}<geom name="{name}_geom" type="capsule" '
                   f'fromto="0 0 0 {_v(*link)}" size="{_f(spec.limb_radius)}"/>')
      pos, pad = link, pad + 1
    lines.append(f'{ind * pad}<geom name="foot{leg_id}" type="sphere" pos="{_v(*pos)}" '
                 f'size="{_f(spec.foot_radius)}" contype="1"/>')
    for p in range(pad - 1, depth - 1, -1):
      lines.append(f'{ind * p}</body>')
    return lines

  def segment(depth: int, i: int, x: float) -> list[str]:
    """Segment i's sphere, site and two legs, at (x, 0, 0) in the body open at `depth`."""
    torso_contype = ' contype="1"' if spec.torso_contacts else ""
    lines = [f'{ind * depth}<geom name="seg{i}_geom" type="sphere" pos="{_v(x, 0, 0)}" '
             f'size="{_f(spec.segment_radius)}"{torso_contype}/>',
             f'{ind * depth}<site name="seg{i}" pos="{_v(x, 0, 0)}"/>']
    for side_index, side in enumerate((1, -1)):
      lines += leg(depth, 2 * i + side_index, side, x)
    return lines

  out.append(f'{ind * 2}<body name="seg0" pos="{_v(0, 0, spec.spawn_height)}">')
  out.append(f'{ind * 3}<freejoint name="root"/>')
  if not spec.torso_joints:  # one rigid body: every segment at its offset
    for i in range(spec.num_segments):
      out += segment(3, i, -i * spec.segment_spacing)
    torso_bodies = 1
  else:  # a chain of bodies, each hinged to the one in front
    out += segment(3, 0, 0.0)
    for i in range(1, spec.num_segments):
      pad = 2 + i
      out.append(f'{ind * pad}<body name="seg{i}" pos="{_v(-spec.segment_spacing, 0, 0)}">')
      out.append(f'{ind * (pad + 1)}<joint name="torso{i}" axis="0 0 1" '
                 f'range="{_v(-spec.torso_joint_range, spec.torso_joint_range)}" '
                 f'stiffness="{_f(spec.torso_stiffness)}"/>')
      out += segment(pad + 1, i, 0.0)
    torso_bodies = spec.num_segments
  for pad in range(1 + torso_bodies, 1, -1):  # close the torso bodies, innermost first
    out.append(f'{ind * pad}</body>')
  out.append(f'{ind}</worldbody>')
  out.append(f'{ind}<actuator>')
  out += [f'{ind * 2}<motor name="{name}" joint="{name}"/>' for name in actuated]
  out.append(f'{ind}</actuator>')
  out.append('</mujoco>')
  return "\n".join(out) + "\n"


def model_name(spec: CreatureSpec) -> str:
  name = f"legged{spec.num_legs}"
  return name if spec.joints_per_leg == 2 else f"{name}_j{spec.joints_per_leg}"


def main(argv: list[str]) -> int:
  parser = ArgumentParser(prog="python -m mjx_graphrl.envs.creatures", description=__doc__.split("\n")[0])
  parser.add_argument("--legs", type=int, default=6, help="even number of legs >= 4")
  parser.add_argument("--joints-per-leg", type=int, default=2, help="hinges per leg (>= 1)")
  parser.add_argument("--torso-joints", action="store_true", help="passive yaw hinges between segments")
  parser.add_argument("--torso-contacts", action="store_true", help="torso spheres collide with the floor")
  parser.add_argument("--out", type=str, default=None, help="write here (default: stdout)")
  args = parser.parse_args(argv)
  try:
    spec = CreatureSpec(num_legs=args.legs, joints_per_leg=args.joints_per_leg,
                        torso_joints=args.torso_joints, torso_contacts=args.torso_contacts)
    if args.out:
      check_output_path(args.out, "--out")
  except ConfigError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  xml = creature_xml(spec)
  if args.out:
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(xml)
    print(f"wrote {path}: {spec.num_legs} legs x {spec.joints_per_leg} joints = "
          f"{spec.num_legs * spec.joints_per_leg} actuators")
  else:
    sys.stdout.write(xml)
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
