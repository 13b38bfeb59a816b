"""Thermo rows as CSV, appended at every thermo step (rank 0)."""
from pathlib import Path

import numpy as np

from ..errors import output_error
from .folder import write_text


class ThermoCSV:
    """``<dir>/thermo.csv``: one line per thermo row, header first, flushed each row."""

    def __init__(self, folder, append=False):
        self.path = Path(folder) / "thermo.csv"
        self.append = append and self.path.exists()
        self.file = None

    def write(self, t):
        keys = [c.key for c in t.columns]
        try:
            if self.file is None:
                self.file = open(self.path, "a" if self.append else "w", encoding="utf-8")
                if not self.append:
                    self.file.write(",".join(keys) + "\n")
            self.file.write(",".join(_text(getattr(t, k)) for k in keys) + "\n")
            self.file.flush()
        except OSError as e:
            raise output_error(self.path, e) from None

    def truncate_after(self, step):
        """Drop the rows of steps after ``step`` (written by a run that then crashed)."""
        if not self.path.exists():
            return
        lines = self.path.read_text(encoding="utf-8").splitlines(keepends=True)
        keep = lines[:1] + [ln for ln in lines[1:] if ln.strip() and int(ln.split(",")[0]) <= step]
        write_text(self.path, "".join(keep))

    def read_columns(self, *names):
        """Columns of the whole file (header first) as float arrays."""
        if self.file is not None:
            self.file.flush()
        lines = self.path.read_text().splitlines()
        head = lines[0].split(",")
        rows = [ln.split(",") for ln in lines[1:] if ln.strip()]
        return tuple(np.array([float(r[head.index(n)]) for r in rows]) for n in names)


def _text(v):
    """Shortest round-trip text of a number (numpy scalars included)."""
    return str(int(v)) if isinstance(v, (int, np.integer)) else repr(float(v))
