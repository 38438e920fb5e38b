"""Rollout videos: an untrained creature through MuJoCo's offscreen renderer (OSMesa on CPU), the swarm
through matplotlib, and a trained run's checkpoint; every video is decoded back and checked."""

import ctypes.util
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
from conftest import ROOT
from PIL import Image, ImageSequence

from mjx_graphrl import ConfigError
from mjx_graphrl.render import RenderConfig, load_run, render, untrained


def cli(*args, timeout=300):
  # A subprocess: MuJoCo picks its GL backend once, at import, and other tests import it without one.
  env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa", "JAX_PLATFORMS": "cpu",
         "PYTHONPATH": str(ROOT)}
  return subprocess.run([sys.executable, "-m", "mjx_graphrl.render", *args], capture_output=True, text=True,
                        timeout=timeout, cwd=ROOT, env=env, check=False)


# MuJoCo's offscreen rendering on a CPU machine needs Debian's libosmesa6 (.ci/run installs it).
needs_osmesa = pytest.mark.skipif(ctypes.util.find_library("OSMesa") is None,
                                  reason="libOSMesa not installed: apt-get install -y libosmesa6")


def gif_frames(path) -> np.ndarray:
  with Image.open(path) as im:
    return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)])


def assert_moving_video(frames: np.ndarray, count: int, height: int, width: int):
  assert frames.shape == (count, height, width, 3), frames.shape
  assert frames.std() > 5  # not a blank image
  assert np.abs(frames[1:].astype(int) - frames[0]).max() > 50  # something moved


@needs_osmesa
def test_untrained_creature_renders_with_mujoco_to_mp4(tmp_path):
  import imageio.v3 as iio

  out = tmp_path / "walk.mp4"
  result = cli("--untrained", "--env", "legged6", "--policy", "recgcn", "--policy-set", "k=2", "hidden_size=16",
               "--steps", "6", "--every", "1", "--width", "160", "--height", "120", "--out", str(out),
               "--env-set", "num_legs=8")
  assert result.returncode == 0, result.stderr[-3000:]
  assert f"wrote {out}: 7 frames" in result.stdout
  assert "legged6-num_legs=8 recgcn" in result.stdout  # named for the creature it drew, not legged6
  assert_moving_video(iio.imread(out), 7, 120, 160)


def test_untrained_swarm_renders_as_a_matplotlib_animation_to_gif(tmp_path):
  out = tmp_path / "swarm.gif"
  result = render(untrained("consensus", "consensus", {"num_robots": 8, "topology": "disk"}), out,
                  RenderConfig(steps=40, every=4, width=200, height=150))
  assert result["frames"] == 11 and out.stat().st_size > 0
  assert_moving_video(gif_frames(out), 11, 150, 200)


def test_a_trained_multi_seed_ppo_run_renders_from_its_checkpoint(tmp_path):
  run_dir = tmp_path / "run"
  args = ["env=consensus", "algo=ppo", "policy=gcn", "policy.hidden_size=8", "algo.num_seeds=2",
          "algo.total_timesteps=160", "algo.num_envs=8", "algo.num_unrolls=2", "algo.num_minibatches=4",
          "algo.eval_envs=2", "algo.num_evals=1", "env.episode_length=20", "env.num_robots=4", f"run_dir={run_dir}"]
  train = subprocess.run([sys.executable, str(ROOT / "train.py"), *args], capture_output=True, text=True,
                         timeout=300, cwd=ROOT, check=False)
  assert train.returncode == 0, train.stderr[-3000:]
  # Seed 0 of the vmapped state, with its observation normalizer; shapes as a fresh init's.
  loaded = load_run(run_dir)
  fresh = untrained("consensus", "gcn", {"num_robots": 4}, {"hidden_size": 8})
  assert jax.tree_util.tree_structure(loaded.params) == jax.tree_util.tree_structure(fresh.params)
  for a, b in zip(jax.tree_util.tree_leaves(loaded.params), jax.tree_util.tree_leaves(fresh.params)):
    assert a.shape == b.shape
  assert float(loaded.obs_stats["nodes"].count) > 0 and loaded.squash
  # policy/ (read above) holds what the whole-state checkpoint does, and either one alone will do:
  # results copied without checkpoints (they are the big part) still render.
  import shutil
  only_checkpoints = tmp_path / "only_checkpoints"
  shutil.copytree(run_dir, only_checkpoints, ignore=shutil.ignore_patterns("policy"))
  from_checkpoint = load_run(only_checkpoints)
  for a, b in zip(jax.tree_util.tree_leaves((loaded.params, loaded.obs_stats)),
                  jax.tree_util.tree_leaves((from_checkpoint.params, from_checkpoint.obs_stats)), strict=True):
    np.testing.assert_array_equal(a, b)
  shutil.rmtree(run_dir / "checkpoints")
  # Rendered on a bigger swarm than it trained on (graph policies run on any size), from policy/ alone.
  out = tmp_path / "swarm.mp4"
  result = cli(str(run_dir), "--out", str(out), "--steps", "30", "--every", "3", "--width", "200", "--height",
               "150", "--env-set", "num_robots=12")
  assert result.returncode == 0, result.stderr[-3000:]
  import imageio.v3 as iio
  assert_moving_video(iio.imread(out), 11, 150, 200)


def test_bad_input_is_one_line(tmp_path, capsys):
  result = cli("--untrained", "--env", "consensus", "--out", str(tmp_path / "x.avi"), timeout=120)
  assert result.returncode == 2 and result.stderr.strip() == (
    "error: render: unknown video format '.avi'; valid choices: .gif, .mp4")
  result = cli("--untrained", "--env", "consensus", "--out", str(tmp_path), timeout=120)  # not "format ''"
  assert result.returncode == 2 and result.stderr.strip() == (
    f"error: render: --out {tmp_path} is a directory; give a file such as {tmp_path / 'walk.gif'}")
  result = cli(str(tmp_path), "--out", str(tmp_path / "x.gif"), timeout=120)
  assert result.returncode == 2 and "config.yaml not found" in result.stderr
  # A run directory with the flags of an untrained policy is refused, not half-ignored (in process:
  # the check comes before anything is built).
  from mjx_graphrl.render import main
  assert main([str(tmp_path), "--untrained", "--env", "consensus", "--out", str(tmp_path / "x.gif")]) == 2
  assert "error: render: --untrained draws a fresh policy; drop it" in capsys.readouterr().err
  assert main([str(tmp_path), "--env", "legged6", "--out", str(tmp_path / "x.gif")]) == 2
  assert "error: render: --env, --policy and --policy-set go with --untrained" in capsys.readouterr().err
  with pytest.raises(ConfigError, match="steps must be an integer >= 1"):
    RenderConfig(steps=0)
  # A policy that cannot drive the env: the hint names render's flags, not train.py's overrides.
  with pytest.raises(ConfigError) as e:
    untrained("ant", "gcn")
  assert str(e.value) == ("--policy gcn needs a graph observation, and env 'ant' has a flat one only; use "
                          "--policy mlp, or a creature (legged6, legged10, legged18, ...)")
  with pytest.raises(ConfigError, match=r"^--policy consensus needs the swarm env \(--env consensus\)"):
    untrained("legged6", "consensus")
  # A broken config.yaml, and an mlp asked to drive a swarm of another size (its input has one size).
  run = tmp_path / "run"
  run.mkdir()
  for text, expected in (("{{{: bad", "config.yaml is not readable YAML"), ("", "config.yaml holds no run config")):
    (run / "config.yaml").write_text(text)
    assert main([str(run), "--out", str(tmp_path / "x.gif")]) == 2
    assert expected in capsys.readouterr().err
  (run / "config.yaml").write_text("env: {name: consensus, num_robots: 4}\npolicy: {name: mlp}\nalgo: {name: ppo}\n")
  assert main([str(run), "--out", str(tmp_path / "x.gif"), "--env-set", "num_robots=8"]) == 2
  assert "error: render: an mlp reads a flat observation of one size: this one was trained on consensus (" in (
    capsys.readouterr().err)
  assert main([str(run), "--out", str(run / "config.yaml" / "x.gif")]) == 2  # a folder that is a file
  assert "is a file, not a directory" in capsys.readouterr().err
  (run / "config.yaml").write_text("env: {name: consensus, num_robots: 4}\npolicy: {name: gcn}\nalgo: {name: ppo}\n")
  assert main([str(run), "--out", str(tmp_path / "x.gif")]) == 2
  assert f"error: render: no checkpoint under {run}/checkpoints/ or policy/" in capsys.readouterr().err


def test_a_missing_gl_library_is_named_in_the_error(monkeypatch):
  # mujoco swallows its renderer's ImportError (the GPU image here had libEGL_nvidia but no libEGL.so.1):
  # render re-imports it so that the cause and the fix show, instead of "no attribute 'Renderer'".
  import mujoco

  from mjx_graphrl import render as render_module
  from mjx_graphrl.envs import make_env

  env = make_env("legged6")
  monkeypatch.delattr(mujoco, "Renderer", raising=False)

  def no_egl(name):
    raise ImportError("Unable to load EGL library: libEGL.so.1: cannot open shared object file")

  monkeypatch.setattr(render_module.importlib, "import_module", no_egl)
  qpos, qvel = np.zeros((1, env.mj_model.nq)), np.zeros((1, env.mj_model.nv))
  with pytest.raises(RuntimeError, match=r"libEGL.so.1: cannot open shared object file.*apt-get install -y libegl1"):
    render_module.creature_frames(env, qpos, qvel, 32, 24)


def test_mp4_without_its_writer_fails_before_the_rollout(tmp_path, monkeypatch):
  """A missing imageio-ffmpeg, or an env with nothing to draw, is reported at once, not after a rollout that
  compiled for minutes."""
  from mjx_graphrl import render as render_module

  real_import = render_module.importlib.import_module

  def no_ffmpeg(name, *args):
    if name.startswith("imageio"):
      raise ImportError(f"No module named '{name}'")
    return real_import(name, *args)

  def no_rollout(*args, **kwargs):
    raise AssertionError("the rollout ran before the writer was checked")

  monkeypatch.setattr(render_module.importlib, "import_module", no_ffmpeg)
  monkeypatch.setattr(render_module, "rollout", no_rollout)
  with pytest.raises(ConfigError, match=r"\.mp4 needs imageio and imageio-ffmpeg"):
    render(untrained("consensus", "consensus", {"num_robots": 4}), tmp_path / "x.mp4")
  monkeypatch.undo()
  monkeypatch.setattr(render_module, "rollout", no_rollout)  # an env with nothing to draw: refused first too
  from mjx_graphrl.envs import make_env
  from mjx_graphrl.render import LoadedPolicy

  no_qpos = make_env("ant", backend="generalized")  # Brax's own pipeline: its states carry no qpos
  with pytest.raises(ConfigError, match="render: env 'ant' has no MuJoCo model or swarm positions to draw"):
    render(LoadedPolicy("ant", no_qpos, None, None, None, True), tmp_path / "x.gif")


@needs_osmesa
def test_brax_ant_renders_with_mujoco(tmp_path):
  """Brax's ant (mjx backend), the env of the PPO-vs-Brax benchmark, is drawn like the creatures."""
  out = tmp_path / "ant.gif"
  result = cli("--untrained", "--env", "ant", "--policy", "mlp", "--steps", "4", "--every", "1",
               "--width", "120", "--height", "90", "--out", str(out))
  assert result.returncode == 0, result.stderr[-3000:]
  assert f"wrote {out}: 5 frames" in result.stdout
  assert_moving_video(gif_frames(out), 5, 90, 120)


def test_ctrl_c_while_writing_keeps_the_old_video_and_no_partial_file(tmp_path, monkeypatch, capsys):
  from mjx_graphrl import render as render_module

  frames = np.random.default_rng(0).integers(0, 255, (3, 8, 8, 3), dtype=np.uint8)
  out = tmp_path / "walk.gif"
  render_module.write_video(frames, out, fps=10)
  assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.gif"]  # written whole, nothing beside it
  before = out.read_bytes()

  def half_then_ctrl_c(self, fp, *args, **kwargs):
    open(fp, "wb").write(b"GIF89a")  # a few bytes of the new file, then the key press
    raise KeyboardInterrupt

  monkeypatch.setattr(Image.Image, "save", half_then_ctrl_c)
  with pytest.raises(KeyboardInterrupt):
    render_module.write_video(frames[::-1], out, fps=10)
  assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["walk.gif"]
  # The CLI turns it into one line and exit 130.
  def ctrl_c(*args, **kwargs):
    raise KeyboardInterrupt

  monkeypatch.setattr(render_module, "render", ctrl_c)
  assert render_module.main(["--untrained", "--env", "consensus", "--out", str(out)]) == 130
  assert capsys.readouterr().err.strip().splitlines()[-1] == f"interrupted: {out} was not written"


def test_untrained_default_policy_is_each_envs_config_default():
  """--untrained without --policy takes the policy `python train.py env=<name>` trains (for the ant,
  whose observation is flat, recgcn failed); one test per configs/env/*.yaml so the two cannot drift."""
  import yaml

  from mjx_graphrl.render import DEFAULT_POLICY

  for path in sorted((ROOT / "configs" / "env").glob("*.yaml")):
    defaults = yaml.safe_load(path.read_text())["defaults"]
    (policy,) = [d["/policy"] for d in defaults if isinstance(d, dict) and "/policy" in d]
    assert DEFAULT_POLICY.get(path.stem, "recgcn") == policy, path.stem
