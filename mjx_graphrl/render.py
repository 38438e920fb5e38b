"""Rollout videos of a trained (or untrained) policy: `python -m mjx_graphrl.render <run_dir> --out walk.mp4`.

Creatures are drawn by MuJoCo's offscreen renderer from the env's MjModel (the mjx rollout's qpos/qvel
copied into an `mujoco.MjData` per frame); the swarm is a matplotlib animation of the robots and the
edges of their communication graph. `.gif` is written with Pillow (always there), `.mp4` with
imageio-ffmpeg (`pip install -e ".[render]"`).

Offscreen GL: MuJoCo picks its backend from MUJOCO_GL when it is first imported. Unset, this module
sets `egl` where an NVIDIA device is visible and `osmesa` elsewhere (Debian: `apt-get install -y
libosmesa6`); set MUJOCO_GL yourself before importing anything else to choose.

  python -m mjx_graphrl.render runs/legged6-recgcn-ppo-... --out walk.mp4
  python -m mjx_graphrl.render runs/consensus-consensus-dagger-... --out swarm.gif --env-set num_robots=20
  python -m mjx_graphrl.render --untrained --env legged6 --policy recgcn --out random.gif --steps 50
"""

from __future__ import annotations

import os
import sys


def _default_gl() -> str:
  return "egl" if os.path.exists("/dev/nvidia0") or os.path.exists("/dev/nvidiactl") else "osmesa"


# Must happen before mujoco is imported (it reads MUJOCO_GL once); PyOpenGL needs the same platform.
if "mujoco" not in sys.modules:
  os.environ.setdefault("MUJOCO_GL", _default_gl())
  if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import dataclasses
import importlib
import re
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_graphrl.config import build_config, check, parse_assignments
from mjx_graphrl.errors import ArgumentParser, ConfigError, check_output_path
from mjx_graphrl.interrupt import run_command

VIDEO_SUFFIXES = (".gif", ".mp4")
# The policy an env trains by default (configs/env/*.yaml, whose /policy default a test compares), for
# --untrained without --policy; the creatures' is recgcn.
DEFAULT_POLICY = {"consensus": "consensus", "ant": "mlp"}


@dataclasses.dataclass(frozen=True)
class RenderConfig:
  """Settings of one video."""

  steps: int = 300
  """Env steps rolled out."""
  fps: int = 20
  """Frames per second of the video."""
  every: int = 0
  """Env steps per frame; 0 = real time at `fps` (max(1, round(1 / (fps * env.dt))))."""
  width: int = 480
  """Frame width in pixels (rounded down to even: H.264 needs it)."""
  height: int = 360
  """Frame height in pixels (rounded down to even)."""
  seed: int = 0
  """Key of the episode's reset (initial state, random graph)."""

  def __post_init__(self):
    for name in ("steps", "fps", "width", "height"):
      value = getattr(self, name)
      check(isinstance(value, int) and value >= 1, f"render: {name} must be an integer >= 1, got {value}")
    check(isinstance(self.every, int) and self.every >= 0, f"render: every must be an integer >= 0, got {self.every}")
    check(self.width >= 16 and self.height >= 16, "render: width and height must be >= 16 pixels")


class LoadedPolicy(NamedTuple):
  """Everything a deterministic rollout needs. obs_stats is None where observations are not normalized."""

  env_name: str
  env: Any
  policy: Any
  params: Any
  obs_stats: Any
  squash: bool  # the env receives tanh(mean) (PPO's tanh_normal) instead of the mean
  label: str = ""  # how messages name the env: env_label's `legged6-num_legs=8` (empty: env_name)


# -- loading -------------------------------------------------------------------------------------------

def read_run_config(run_dir: str | Path) -> dict:
  """The resolved config a run wrote (`config.yaml`: env, policy, algo, seed keys) as plain dicts."""
  import yaml

  path = Path(run_dir) / "config.yaml"
  if not path.is_file():
    raise ConfigError(f"render: {path} not found (is {run_dir} a run directory?)")
  try:
    raw = yaml.safe_load(path.read_text())
  except yaml.YAMLError as e:
    raise ConfigError(f"render: {path} is not readable YAML ({str(e).splitlines()[0]})") from None
  if not isinstance(raw, dict):
    raise ConfigError(f"render: {path} holds no run config (a train.py run writes env, policy and algo sections)")
  for key in ("env", "policy", "algo"):
    if not isinstance(raw.get(key), dict) or "name" not in raw[key]:
      raise ConfigError(f"render: {path} has no '{key}' section with a name")
  return raw


def _split(section: dict) -> tuple[str, dict]:
  rest = dict(section)
  return rest.pop("name"), rest


def load_run(run_dir: str | Path, env_overrides: dict | None = None) -> LoadedPolicy:
  """Rebuild a run's env and policy and read its latest checkpoint (seed 0 of a multi-seed PPO run; a
  PPO run's policy/ alone will do).

  env_overrides replace fields of the run's env config (e.g. num_robots to show a swarm of another size;
  graph policies run on any size). The checkpoint's `like` state is built from shapes only (eval_shape).
  """
  from mjx_graphrl import checkpoint
  from mjx_graphrl.envs import env_label, make_env
  from mjx_graphrl.policies import SIZE_TIED_POLICIES, make_policy

  raw = read_run_config(run_dir)
  env_name, env_cfg = _split(raw["env"])
  policy_name, policy_cfg = _split(raw["policy"])
  algo_name, algo_cfg = _split(raw["algo"])
  train_env = make_env(env_name, **env_cfg)
  env = make_env(env_name, **{**env_cfg, **(env_overrides or {})}) if env_overrides else train_env
  label = env_label(env_name, {**env_cfg, **(env_overrides or {})})
  # Graph policies fit any size.
  if policy_name in SIZE_TIED_POLICIES and env.observation_size != train_env.observation_size:
    raise ConfigError(f"render: an mlp reads a flat observation of one size: this one was trained on "
                      f"{env_label(env_name, env_cfg)} ({train_env.observation_size}), {label} has "
                      f"{env.observation_size}; only graph policies (gcn, recgcn, consensus) run on another size")
  if algo_name == "ppo":
    from mjx_graphrl.algos.ppo_run import latest_policy, load_policy

    path = latest_policy(run_dir)
  else:
    path = checkpoint.latest(Path(run_dir) / "checkpoints")
  if path is None:
    where = "checkpoints/ or policy/" if algo_name == "ppo" else "checkpoints/"
    raise ConfigError(f"render: no checkpoint under {Path(run_dir)}/{where}")
  policy = make_policy(policy_name, train_env, **policy_cfg)
  if algo_name == "ppo":
    from mjx_graphrl.algos.ppo import PPOConfig

    config = build_config(PPOConfig, algo_cfg, "ppo algo")
    params, stats = load_policy(path, config, train_env, policy)
    first = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)
    params = first(params)
    stats = first(stats) if config.normalize_observations else None
    squash = config.distribution == "tanh_normal"
  elif algo_name == "imitation":
    from mjx_graphrl.algos.imitation import ImitationConfig, make_imitation

    config = build_config(ImitationConfig, algo_cfg, "imitation algo")
    init = make_imitation(config, train_env, policy)[0]
    state = checkpoint.restore(path, jax.eval_shape(init, jax.random.PRNGKey(0)))
    params, stats, squash = state.params, None, False
  else:
    raise ConfigError(f"render: unknown algorithm '{algo_name}' in {run_dir}/config.yaml")
  policy = make_policy(policy_name, env, **policy_cfg) if env_overrides else policy
  if stats is not None and "state" in stats and stats["state"].mean.shape[-1] != env.observation_size:
    stats = {k: v for k, v in stats.items() if k != "state"}  # flat-obs stats of another size
  return LoadedPolicy(env_name, env, policy, params, stats, squash, label)


def untrained(env_name: str, policy_name: str | None = None, env_overrides: dict | None = None,
              policy_overrides: dict | None = None, seed: int = 0) -> LoadedPolicy:
  """A freshly initialized policy (no checkpoint): what a run starts from. Creatures get PPO's
  tanh-squashed actions, the swarm the raw mean (as imitation trains it)."""
  from mjx_graphrl.envs import env_label, make_env
  from mjx_graphrl.policies import make_policy

  env = make_env(env_name, **(env_overrides or {}))
  policy_name = policy_name or DEFAULT_POLICY.get(env_name, "recgcn")
  try:
    policy = make_policy(policy_name, env, **(policy_overrides or {}))
  except ConfigError as e:  # its hints name train.py's overrides: say them as this command's flags
    raise ConfigError(re.sub(r"\b(policy|env)=", r"--\1 ", str(e))) from None
  # Jitted: run op by op, Brax's ant reset took 37 s on a 2-core CPU (legged18's 15 s), 5 s compiled.
  params = jax.jit(lambda k_env, k_params: policy.init(k_params, env.reset(k_env).obs))(
    jax.random.PRNGKey(seed), jax.random.PRNGKey(seed + 1))
  return LoadedPolicy(env_name, env, policy, params, None, not _is_swarm(env), env_label(env_name, env_overrides or {}))


def _is_swarm(env) -> bool:
  return hasattr(env, "num_robots") and hasattr(env, "positions")


# -- rollout -------------------------------------------------------------------------------------------

def rollout(loaded: LoadedPolicy, steps: int, key: jax.Array) -> dict[str, np.ndarray]:
  """One deterministic (mean-action) episode of `steps` steps from `env.reset(key)`, no auto-reset;
  recurrent policies carry their hidden state. Returns numpy arrays with a leading [steps + 1]
  (index 0 = the reset state): creatures `qpos` [T+1, nq], `qvel` [T+1, nv]; the swarm `positions`
  [T+1, N, 2], `adjacency` [T+1, N, N], `disagreement` [T+1]; both `reward` and `done` [T+1]."""
  from mjx_graphrl.algos import normalization as norm
  from mjx_graphrl.algos.losses import postprocess

  env, policy = loaded.env, loaded.policy
  swarm = _is_swarm(env)

  def record(s):
    if swarm:
      return {"positions": env.positions(s), "adjacency": s.obs["adjacency"],
              "disagreement": s.metrics["disagreement"], "reward": s.reward, "done": s.done}
    return {"qpos": s.pipeline_state.qpos, "qvel": s.pipeline_state.qvel, "reward": s.reward, "done": s.done}

  def run(params, stats, key):
    s0 = env.reset(key)

    def step(carry, _):
      s, h = carry
      obs = norm.normalize(stats, s.obs) if stats is not None else s.obs
      h, out = policy.apply(params, obs, h)
      s = env.step(s, postprocess(out.mean, loaded.squash))
      return (s, h), record(s)

    _, traj = jax.lax.scan(step, (s0, policy.initial_hidden()), None, length=steps)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), record(s0), traj)

  return jax.device_get(jax.jit(run)(loaded.params, loaded.obs_stats, key))


# -- frames --------------------------------------------------------------------------------------------

_FLOOR_ASSETS = """<asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.75 0.82 0.75" rgb2="0.62 0.70 0.62"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1"
             width="256" height="256"/>
  </asset>
  <worldbody>"""


def _render_model(env):
  """The creature's MjModel with a checkered floor and a sky, so that walking shows (same qpos layout);
  the env's own model where its XML has no plain `floor` to dress."""
  import mujoco

  xml = getattr(env, "xml", "")
  if xml.count("<worldbody>") != 1 or xml.count('name="floor"') != 1:
    return env.mj_model
  xml = xml.replace("<worldbody>", _FLOOR_ASSETS).replace('name="floor"', 'name="floor" material="grid"')
  model = mujoco.MjModel.from_xml_string(xml)
  return model if (model.nq, model.nv) == (env.mj_model.nq, env.mj_model.nv) else env.mj_model


def _renderer_class(mujoco):
  """mujoco.Renderer; where `import mujoco` left it out, because mujoco swallows its renderer's
  ImportError (e.g. no libEGL.so.1 under MUJOCO_GL=egl), import it again so that the error shows."""
  if hasattr(mujoco, "Renderer"):
    return mujoco.Renderer
  for name in ("mujoco.rendering.classic.renderer", "mujoco.renderer"):  # new, then older mujoco layout
    try:
      return importlib.import_module(name).Renderer
    except ModuleNotFoundError as e:
      if e.name != name:
        raise
  raise ImportError("this mujoco has no Renderer")


def _frame_bar(n: int):
  """range(n) with a progress bar on a terminal (drawing hundreds of frames takes a while on a CPU)."""
  from tqdm.auto import tqdm

  return tqdm(range(n), desc="drawing frames", unit="frame", leave=False, disable=None)


def creature_frames(env, qpos: np.ndarray, qvel: np.ndarray, width: int, height: int) -> np.ndarray:
  """MuJoCo renders of a creature: qpos [T, nq], qvel [T, nv] -> frames [T, height, width, 3] uint8,
  from a camera tracking the creature's centre of mass (its root body's subtree), at azimuth 120 degrees
  and 20 degrees above. Brax's ant (mjx backend) is drawn the same way."""
  import mujoco

  model = _render_model(env)
  model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
  model.vis.global_.offheight = max(model.vis.global_.offheight, height)
  try:
    renderer = _renderer_class(mujoco)(model, height, width)
  except Exception as e:  # no GL context: say what to install instead of PyOpenGL's traceback
    raise RuntimeError(
      f"render: MuJoCo could not open an offscreen GL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): "
      f"{str(e).rstrip('.')}. "
      "On a CPU machine: apt-get install -y libosmesa6 and MUJOCO_GL=osmesa; on an NVIDIA GPU: MUJOCO_GL=egl "
      "and GLVND's loaders libEGL.so.1 and libOpenGL.so.0 (apt-get install -y libegl1 libopengl0; the driver "
      "brings only libEGL_nvidia; the README's 'Notebooks, studies and videos' says how without root); "
      "set MUJOCO_GL before anything imports mujoco") from e
  camera = mujoco.MjvCamera()
  camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
  if hasattr(env, "spec"):  # a creature: its head body is the root of the whole creature
    camera.trackbodyid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "seg0")
    camera.distance = 1.6 + 0.45 * env.spec.num_segments
  else:  # a Brax env (the ant): its torso, else its first body, is the robot's root; ~1 m across
    camera.trackbodyid = max(1, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso"))
    camera.distance = 3.0
  camera.azimuth, camera.elevation = 120.0, -20.0
  data = mujoco.MjData(model)
  frames = np.empty((len(qpos), height, width, 3), np.uint8)
  try:
    for t in _frame_bar(len(qpos)):
      data.qpos[:], data.qvel[:] = qpos[t], qvel[t]
      mujoco.mj_forward(model, data)
      renderer.update_scene(data, camera)
      frames[t] = renderer.render()
  finally:
    renderer.close()
  return frames


def swarm_figure(positions: np.ndarray, adjacency: np.ndarray, times: np.ndarray | None = None,
                 disagreement: np.ndarray | None = None, title: str = "", size: tuple[int, int] = (480, 360)):
  """The swarm's figure and its `draw(t)`: positions [T, N, 2], adjacency [T, N, N] (edges drawn where
  > 0, so disk graphs change with the robots), optional times [T] and disagreement [T] in the caption."""
  import matplotlib.pyplot as plt
  from matplotlib.collections import LineCollection

  dpi = 100
  fig, ax = plt.subplots(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
  lo, hi = positions.min(axis=(0, 1)), positions.max(axis=(0, 1))
  pad = 0.1 * max(float(np.max(hi - lo)), 1e-3)
  ax.set_xlim(lo[0] - pad, hi[0] + pad)
  ax.set_ylim(lo[1] - pad, hi[1] + pad)
  ax.set_aspect("equal", adjustable="box")
  ax.grid(True, alpha=0.3)
  edges = LineCollection([], colors="0.6", linewidths=0.8, zorder=1)
  ax.add_collection(edges)
  ax.plot(positions[0, :, 0], positions[0, :, 1], "x", color="0.4", ms=4, zorder=2, label="start")
  dots = ax.scatter(positions[0, :, 0], positions[0, :, 1], s=30, c="C0", zorder=3, label="robots")
  caption = ax.set_title(title, fontsize=9)
  ax.legend(loc="upper right", fontsize=7)
  fig.tight_layout()

  def draw(t: int):
    p, a = positions[t], adjacency[t]
    i, j = np.nonzero(np.triu(a, 1))
    edges.set_segments(np.stack([p[i], p[j]], axis=1))
    dots.set_offsets(p)
    parts = [title] if title else []
    if times is not None:
      parts.append(f"t = {times[t]:.2f} s")
    if disagreement is not None:
      parts.append(f"disagreement {disagreement[t]:.2e}")
    caption.set_text("   ".join(parts))
    return edges, dots, caption

  return fig, draw


def swarm_animation(positions: np.ndarray, adjacency: np.ndarray, times: np.ndarray | None = None,
                    disagreement: np.ndarray | None = None, title: str = "", size: tuple[int, int] = (480, 360),
                    interval_ms: int = 50):
  """A matplotlib FuncAnimation of the swarm (arguments as `swarm_figure`). In a notebook:
  `IPython.display.HTML(anim.to_jshtml())` (needs no ffmpeg)."""
  from matplotlib.animation import FuncAnimation

  fig, draw = swarm_figure(positions, adjacency, times, disagreement, title, size)
  return FuncAnimation(fig, draw, frames=len(positions), interval=interval_ms, blit=False)


def swarm_frames(positions: np.ndarray, adjacency: np.ndarray, times: np.ndarray | None = None,
                 disagreement: np.ndarray | None = None, title: str = "",
                 size: tuple[int, int] = (480, 360)) -> np.ndarray:
  """Every frame of the swarm's figure as an array [T, H, W, 3] uint8 (rendered by Agg)."""
  import matplotlib.pyplot as plt
  from matplotlib.backends.backend_agg import FigureCanvasAgg

  fig, draw = swarm_figure(positions, adjacency, times, disagreement, title, size)
  canvas = FigureCanvasAgg(fig)  # offscreen whatever the notebook's backend
  frames = []
  for t in _frame_bar(len(positions)):
    draw(t)
    canvas.draw()
    frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
  plt.close(fig)
  return np.stack(frames)


# -- writing -------------------------------------------------------------------------------------------

def video_suffix(path: str | Path) -> str:
  """The video format of `path` (.gif or .mp4, lower case); ConfigError for any other."""
  suffix = Path(path).suffix
  check(not Path(path).is_dir(), f"render: --out {path} is a directory; give a file such as {Path(path) / 'walk.gif'}")
  check(suffix.lower() in VIDEO_SUFFIXES,
        f"render: unknown video format '{suffix}'; valid choices: {', '.join(VIDEO_SUFFIXES)}")
  return suffix.lower()


def _mp4_writer():
  """imageio (with its ffmpeg plugin), or a ConfigError that says what to install."""
  try:
    importlib.import_module("imageio_ffmpeg")
    return importlib.import_module("imageio.v2")
  except ImportError as e:
    raise ConfigError('render: .mp4 needs imageio and imageio-ffmpeg (pip install -e ".[render]"); '
                      "or write a .gif") from e


def check_writable(path: str | Path) -> str:
  """video_suffix(path), and for .mp4 that its writer is installed: checked before the rollout compiles."""
  suffix = video_suffix(path)
  check_output_path(path, "render")
  if suffix == ".mp4":
    _mp4_writer()
  return suffix


def write_video(frames: np.ndarray, path: str | Path, fps: int) -> Path:
  """Write frames [T, H, W, 3] uint8 as .gif (Pillow) or .mp4 (H.264 through imageio-ffmpeg). The file
  is written beside `path` and moved there when whole, so Ctrl-C never leaves half a video (nor
  removes one that was there)."""
  path = Path(path)
  suffix = video_suffix(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  partial = path.with_name(f".{path.stem}.partial{suffix}")  # ffmpeg picks the container by the suffix
  frames = np.asarray(frames, np.uint8)
  try:
    if suffix == ".gif":
      from PIL import Image

      images = [Image.fromarray(f) for f in frames]
      images[0].save(partial, save_all=True, append_images=images[1:], duration=max(1, round(1000 / fps)),
                     loop=0)
    else:
      imageio = _mp4_writer()
      h, w = frames.shape[1] // 2 * 2, frames.shape[2] // 2 * 2  # yuv420p needs even sizes
      with warnings.catch_warnings():  # JAX warns about any fork; ffmpeg is exec'd at once
        warnings.simplefilter("ignore", RuntimeWarning)
        writer = imageio.get_writer(partial, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    macro_block_size=2, pixelformat="yuv420p", ffmpeg_log_level="error")
        with writer:
          for f in frames[:, :h, :w]:
            writer.append_data(f)
    partial.replace(path)
  finally:
    partial.unlink(missing_ok=True)
  return path


def render(loaded: LoadedPolicy, out: str | Path, config: RenderConfig = RenderConfig()) -> dict:
  """Roll out `loaded` and write the video `out`. Returns {"path", "frames", "return", "every"}."""
  out = Path(out)
  check_writable(out)  # before the rollout compiles
  env = loaded.env
  if not (_is_swarm(env) or hasattr(env, "mj_model")):  # likewise (a Brax env once rolled out first)
    raise ConfigError(f"render: env '{loaded.env_name}' has no MuJoCo model or swarm positions to draw")
  every = config.every or max(1, round(1.0 / (config.fps * env.dt)))
  traj = rollout(loaded, config.steps, jax.random.PRNGKey(config.seed))
  w, h = config.width // 2 * 2, config.height // 2 * 2
  if _is_swarm(env):
    times = np.arange(config.steps + 1) * env.dt
    frames = swarm_frames(traj["positions"][::every], traj["adjacency"][::every], times[::every],
                          traj["disagreement"][::every], f"{loaded.policy.name}, N={env.num_robots}", (w, h))
  else:
    frames = creature_frames(env, traj["qpos"][::every], traj["qvel"][::every], w, h)
  write_video(frames, out, config.fps)
  # The episode's return: rewards up to and including the step that ended it (the rollout goes on).
  done = np.asarray(traj["done"][1:])
  alive = np.concatenate([[1.0], 1.0 - np.minimum(np.cumsum(done)[:-1], 1.0)])
  return {"path": out, "frames": len(frames), "return": float(np.sum(np.asarray(traj["reward"][1:]) * alive)),
          "every": every}


# -- CLI -----------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
  parser = ArgumentParser(prog="python -m mjx_graphrl.render", description=__doc__)
  parser.add_argument("run_dir", nargs="?", help="a run directory (config.yaml + checkpoints/, or policy/ for PPO)")
  parser.add_argument("--out", required=True, help="video file: .mp4 or .gif")
  defaults = RenderConfig()
  parser.add_argument("--steps", type=int, default=defaults.steps,
                      help=f"env steps to roll out (default {defaults.steps})")
  parser.add_argument("--fps", type=int, default=defaults.fps, help="frames per second (default: %(default)s)")
  parser.add_argument("--every", type=int, default=defaults.every, help="env steps per frame (0 = real time)")
  parser.add_argument("--width", type=int, default=defaults.width, help="pixels (default: %(default)s)")
  parser.add_argument("--height", type=int, default=defaults.height, help="pixels (default: %(default)s)")
  parser.add_argument("--seed", type=int, default=defaults.seed, help="key of the episode's reset")
  parser.add_argument("--env-set", nargs="+", default=[], metavar="KEY=VALUE",
                      help="override env options, e.g. num_robots=20 topology=disk")
  parser.add_argument("--untrained", action="store_true", help="a freshly initialized policy, no run dir")
  parser.add_argument("--env", help="with --untrained: env name (e.g. legged6, consensus)")
  parser.add_argument("--policy", help="with --untrained: policy name (default: the env's)")
  parser.add_argument("--policy-set", nargs="+", default=[], metavar="KEY=VALUE",
                      help="with --untrained: override policy options")
  args = parser.parse_args(argv)
  try:
    config = build_config(RenderConfig, {k: getattr(args, k) for k in
                                         ("steps", "fps", "every", "width", "height", "seed")}, "render")
    check_writable(args.out)
    env_set = parse_assignments(args.env_set, "render: --env-set")
    if args.untrained and args.run_dir:
      raise ConfigError(f"render: --untrained draws a fresh policy; drop it to render the run {args.run_dir}, "
                        "or drop the run directory")
    if not args.untrained and (args.env or args.policy or args.policy_set):
      raise ConfigError("render: --env, --policy and --policy-set go with --untrained (a run directory names its own)")
    if args.untrained:
      if not args.env:
        raise ConfigError("render: --untrained needs --env NAME")
      policy_set = parse_assignments(args.policy_set, "render: --policy-set")
      loaded = untrained(args.env, args.policy, env_set, policy_set, args.seed)
    else:
      if not args.run_dir:
        raise ConfigError("render: give a run directory, or --untrained --env NAME")
      loaded = load_run(args.run_dir, env_set)
    name = loaded.label or loaded.env_name
    print(f"rendering {config.steps} steps of {name} {loaded.policy.name} to {args.out} (the rollout "
          "compiles first)", file=sys.stderr, flush=True)
    result = render(loaded, args.out, config)
  except ConfigError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:  # Ctrl-C: a line, not a traceback
    print(f"interrupted: {args.out} was not written", file=sys.stderr)
    return 130
  print(f"wrote {result['path']}: {result['frames']} frames ({config.steps} steps, every {result['every']}), "
        f"{name} {loaded.policy.name}, return {result['return']:.4g}")
  return 0


if __name__ == "__main__":
  run_command(main)
