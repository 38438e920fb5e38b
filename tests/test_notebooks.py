"""Every notebook runs top to bottom at small scale (as `SCALE = "small"` on a CPU), without an error."""

import os
from pathlib import Path

import nbformat
import pytest
from conftest import FAST_COMPILE, ROOT
from nbclient import NotebookClient

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def test_there_are_three_notebooks():
  assert [p.stem for p in NOTEBOOKS] == ["01_quickstart_locomotion", "02_swarm_consensus", "03_throughput"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_at_small_scale(path: Path, tmp_path, monkeypatch):
  # The kernel inherits this environment; it runs in tmp_path, so its runs/ land there.
  monkeypatch.setenv("MJX_GRAPHRL_SCALE", "small")
  monkeypatch.setenv("MJX_GRAPHRL_REPO", str(ROOT))
  monkeypatch.setenv("JAX_PLATFORMS", "cpu")
  monkeypatch.setenv("MUJOCO_GL", "osmesa")
  monkeypatch.setenv("PYOPENGL_PLATFORM", "osmesa")
  monkeypatch.setenv("XLA_FLAGS", FAST_COMPILE)
  monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
  book = nbformat.read(path, as_version=4)
  NotebookClient(book, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
  outputs = [o for cell in book.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
  text = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
  assert "scale small" in text
  assert any("image/png" in o.get("data", {}) for o in outputs), "no figure was drawn"
  if path.stem.startswith("01"):
    assert (tmp_path / "runs" / "quickstart-legged6-recgcn-small" / "walk.mp4").stat().st_size > 0
  if path.stem.startswith("02"):
    assert any("text/html" in o.get("data", {}) for o in outputs), "no animation"
  if path.stem.startswith("03"):
    assert (tmp_path / "runs" / "benchmarks-small.jsonl").read_text().count("\n") >= 6
