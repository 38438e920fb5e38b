"""metrics.csv writing for run directories."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


class CsvLogger:
  """Appends rows of scalar metrics to a CSV. The columns are fixed by the first row written (or by
  the existing header when appending); keys first seen later are dropped, missing ones left empty."""

  def __init__(self, path: str | Path, append: bool = False):
    self.path = Path(path)
    self._columns: list[str] | None = None
    if append and self.path.exists():
      with self.path.open() as f:
        self._columns = next(csv.reader(f), None)

  def write(self, rows: list[dict]) -> None:
    if not rows:
      return
    if self._columns is None:
      self._columns = list(dict.fromkeys(k for row in rows for k in row))
      with self.path.open("w", newline="") as f:
        csv.writer(f).writerow(self._columns)
    with self.path.open("a", newline="") as f:
      writer = csv.writer(f)
      for row in rows:
        writer.writerow([_scalar(row.get(c)) for c in self._columns])


def evaluation_rows(metrics_csv: str | Path) -> list[dict]:
  """The rows of a run's metrics.csv that end a chunk, those with an evaluation (told by eval_length:
  a NaN return ends one too); [] where there is no such file."""
  path = Path(metrics_csv)
  if not path.is_file():
    return []
  with path.open() as f:
    return [r for r in csv.DictReader(f) if r.get("eval_length")]


def drop_rows_after(path: str | Path, column: str, last: int) -> None:
  """Drop the rows of the CSV at `path` (if any) whose integer `column` is past `last`, and a last row
  cut short by a kill."""
  path = Path(path)
  if not path.is_file():
    return
  lines = path.read_text().splitlines(keepends=True)
  header = next(csv.reader(lines[:1]), [])
  if column not in header:
    return
  i = header.index(column)

  def keep(row: list[str]) -> bool:
    return len(row) == len(header) and row[i].isdigit() and int(row[i]) <= last

  kept = [line for row, line in zip(csv.reader(lines[1:]), lines[1:]) if keep(row)]
  if len(kept) < len(lines) - 1:
    path.write_text("".join(lines[:1] + kept))


def _scalar(v):
  if v is None:
    return ""
  v = np.asarray(v)
  return v.item() if v.size == 1 else v.tolist()


def unstack(metrics: dict) -> list[dict]:
  """{name: [T] array} -> T rows of {name: scalar}."""
  arrays = {k: np.asarray(v) for k, v in metrics.items()}
  length = len(next(iter(arrays.values())))
  return [{k: v[i].item() for k, v in arrays.items()} for i in range(length)]
