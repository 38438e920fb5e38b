"""The README's and docs' relative links point at files the repository holds, and their anchors at headings.

A results folder under docs/results/ is ignored by .gitignore's `results/` and must be added with
`git add -f`: a link to one that was not would work here and break on every clone.
"""
import functools
import pathlib
import re
import shutil
import subprocess

import pytest
from conftest import ROOT

LINK = re.compile(r"\]\(([^)\s]+)\)")  # [text](target) and ![alt](target)


def doc_files() -> list[pathlib.Path]:
  return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


@functools.cache  # one `git ls-files` for all the docs
def tracked_files() -> set[pathlib.Path] | None:
  """Paths git tracks (None outside a git checkout, where existence is all that can be checked)."""
  if shutil.which("git") is None or not (ROOT / ".git").exists():
    return None
  out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
  return {(ROOT / p).resolve() for p in out.decode().split("\0") if p}


def slug(heading: str) -> str:
  """GitHub's anchor for a markdown heading: lower case, punctuation dropped, spaces -> '-'."""
  return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def relative_links(path: pathlib.Path) -> list[str]:
  return [t for t in LINK.findall(path.read_text()) if not t.startswith(("http://", "https://", "mailto:"))]


def test_the_docs_have_relative_links_to_check():
  assert sum(len(relative_links(f)) for f in doc_files()) >= 10


@pytest.mark.parametrize("doc", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve_to_tracked_files_and_headings(doc):
  tracked = tracked_files()
  broken = []
  for target in relative_links(doc):
    path, _, anchor = target.partition("#")
    dest = (doc.parent / path).resolve() if path else doc.resolve()
    if not dest.exists():
      broken.append(f"{target}: no such file")
      continue
    if tracked is not None and dest.is_file() and dest not in tracked:
      broken.append(f"{target}: not tracked by git (.gitignore hides results/ and runs/: `git add -f` it)")
    elif tracked is not None and dest.is_dir() and not any(p.is_relative_to(dest) for p in tracked):
      broken.append(f"{target}: no tracked file in this folder")
    if anchor and dest.suffix == ".md":
      headings = {slug(line.lstrip("#")) for line in dest.read_text().splitlines() if line.startswith("#")}
      if anchor not in headings:
        broken.append(f"{target}: no heading with this anchor")
  assert not broken, f"{doc.relative_to(ROOT)}: " + "; ".join(broken)
