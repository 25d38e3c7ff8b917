"""Reading a record of trolley motion and sway for ``cfstream identify``: cfstream's own
``run --log`` CSV (streamer/loop/cycle_log.py: ``t``, ``position``, ``velocity``,
``deflection``, prefixed ``axis.`` with several axes) or any CSV naming its columns.

Checked before anything is fitted, each refusal an InputError (exit 2) naming the column and
the row (1 is the header): a missing column, an empty or non-numeric cell (NaN included), a
time that does not increase, a sway column with no value at all (a run without a sway sensor).
Samples that are not evenly spaced (a real-time run that skipped ticks) are interpolated onto
an even grid at the median spacing: the fit advances its modes one fixed period at a time.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cfstream.errors import InputError
from cfstream.textfile import read_text

#: Largest record read (a 60 s record at 35 ms is about 200 kB).
MAX_RECORD_BYTES = 64 * 1024 * 1024
#: Spacing of the samples may vary by this fraction of the median before they are resampled.
EVEN_SPACING = 1e-6


@dataclass(frozen=True)
class Record:
    """Evenly spaced samples: time (s), trolley position (m), sway (m), and the trolley's
    measured velocity (m/s) where the record has it."""

    t: np.ndarray
    position: np.ndarray
    sway: np.ndarray
    velocity: np.ndarray | None
    source: str

    @property
    def period(self) -> float:
        return float(self.t[1] - self.t[0])


@dataclass(frozen=True)
class Columns:
    """Which columns hold what; ``velocity`` None: none (derived from the position), and used
    only when the file has it unless ``velocity_required``."""

    time: str = "t"
    motion: str = "position"
    sway: str = "deflection"
    velocity: str | None = "velocity"
    velocity_required: bool = False

    def of_axis(self, axis: str | None, header: Sequence[str]) -> Columns:
        """The columns of axis ``axis`` in a several-axis cfstream log (``axis.position``),
        where the header has them and not the plain names."""
        if axis is None or self.motion in header or f"{axis}.{self.motion}" not in header:
            return self
        return Columns(self.time, f"{axis}.{self.motion}", f"{axis}.{self.sway}",
                       None if self.velocity is None else f"{axis}.{self.velocity}",
                       self.velocity_required)


def read_record(path: str, columns: Columns = Columns(), axis: str | None = None) -> Record:
    """Read and check the CSV at ``path`` (module docstring); ``axis`` picks that axis's
    columns of a several-axis cfstream log."""
    text = read_text(path, "record", limit=MAX_RECORD_BYTES)
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise InputError(path, "is empty: a CSV with a header row is needed")
    header = [name.strip() for name in rows[0]]
    columns = columns.of_axis(axis, header)
    wanted = {"time": columns.time, "motion": columns.motion, "sway": columns.sway}
    velocity = columns.velocity if columns.velocity in header or columns.velocity_required \
        else None
    if velocity is not None:
        wanted["velocity"] = velocity
    index = {}
    for role, name in wanted.items():
        if name not in header:
            raise InputError(name, f"no such column in {path} (its columns: "
                                   f"{', '.join(header) or 'none'})")
        index[role] = header.index(name)
    if len(rows) < 3:
        raise InputError(path, f"has {len(rows) - 1} data rows; a record needs many")
    values = {role: _column(rows, i, wanted[role], path, role == "sway")
              for role, i in index.items()}
    t = values["time"]
    for row, (before, after) in enumerate(itertools.pairwise(t), start=3):
        if not after > before:
            raise InputError(columns.time, f"row {row} of {path}: {after!r} s does not come "
                                           f"after {before!r} s (time must increase)")
    return evenly_spaced(t, values["motion"], values["sway"], values.get("velocity"), path)


def _column(rows: list[list[str]], i: int, name: str, path: str, sway: bool) -> np.ndarray:
    """Column ``i`` as numbers; an empty, non-numeric or NaN cell is refused by row."""
    out = np.empty(len(rows) - 1)
    for row, cells in enumerate(rows[1:], start=2):
        cell = cells[i].strip() if i < len(cells) else ""
        try:
            value = float(cell)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise InputError(name, f"row {row} of {path}: {cell!r} is not a finite number"
                                   + (" (empty: a run without a sway sensor logs none)"
                                      if sway and cell == "" else ""))
        out[row - 2] = value
    return out


def evenly_spaced(t: np.ndarray, position: np.ndarray, sway: np.ndarray,
                   velocity: np.ndarray | None, path: str) -> Record:
    """The samples on an even grid at their median spacing (linear interpolation; as they
    are when already even)."""
    steps = np.diff(t)
    period = float(np.median(steps))
    if np.max(np.abs(steps - period)) <= EVEN_SPACING * period:
        return Record(t, position, sway, velocity, path)
    grid = t[0] + period * np.arange(math.floor((t[-1] - t[0]) / period + 1e-9) + 1)
    return Record(grid, np.interp(grid, t, position), np.interp(grid, t, sway),
                  None if velocity is None else np.interp(grid, t, velocity), path)
