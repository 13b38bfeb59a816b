"""Thermo rows as CSV, appended at every thermo step (rank 0)."""
from pathlib import Path

from ..thermo import COLUMNS


class ThermoCSV:
    """``<dir>/thermo.csv``: one line per thermo row, header first, flushed each row."""

    def __init__(self, folder, append=False):
        self.path = Path(folder) / "thermo.csv"
        self.append = append and self.path.exists()
        self.file = None

    def write(self, t):
        keys = [k for k, _, _ in COLUMNS[t.law]]
        if self.file is None:
            self.file = open(self.path, "a" if self.append else "w")
            if not self.append:
                self.file.write(",".join(keys) + "\n")
        self.file.write(",".join(repr(getattr(t, k)) for k in keys) + "\n")
        self.file.flush()
