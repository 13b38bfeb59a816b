"""Reading the tables of LAMMPS' ``pair_style table`` and the cubic spline through them.

A table file (LAMMPS documentation, ``pair_style table``) holds sections, each

    # comment lines, anywhere before a section
    KEYWORD                      (the section's name; the rest of the line is ignored)
    N n [R rlo rhi | RSQ rlo rhi] [FPRIME fplo fphi]
                                 (a blank line)
    1 r_1 E_1 F_1                (n lines: index, distance, energy, force)
    ...
    n r_n E_n F_n

with F = -dE/dr the force's magnitude along r (positive: repulsive). With ``R`` the
distances are r_i = rlo + (rhi - rlo)(i - 1)/(n - 1), with ``RSQ`` r_i^2 = rlo^2 +
(rhi^2 - rlo^2)(i - 1)/(n - 1), in place of the file's column (as LAMMPS does);
``FPRIME`` gives dF/dr at r_1 and r_n for the spline of the forces (else the end
secants). ``BITMAP`` tables are not read.

The spline through points (x_i, y_i) with end slopes y'_1, y'_n is the clamped cubic
spline (Press et al., Numerical Recipes, sec. 3.3, LAMMPS' ``spline``/``splint``):
second derivatives M_i solve

    h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1}
        = 6 [(y_{i+1} - y_i)/h_i - (y_i - y_{i-1})/h_{i-1}],    h_i = x_{i+1} - x_i,

closed by 2 h_1 M_1 + h_1 M_2 = 6 [(y_2 - y_1)/h_1 - y'_1] and its mirror at x_n; between
x_i and x_{i+1}, with b = (x - x_i)/h_i and a = 1 - b,

    y(x) = a y_i + b y_{i+1} + [(a^3 - a) M_i + (b^3 - b) M_{i+1}] h_i^2 / 6.
"""
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, UserError


@dataclass(frozen=True)
class Section:
    """One section of a table file: distances, energies, forces and the end slopes of F."""

    path: str
    keyword: str
    r: np.ndarray
    e: np.ndarray
    f: np.ndarray
    fplo: float | None
    fphi: float | None


def read_section(path, keyword, key):
    """The section ``keyword`` of the table file ``path`` (``key`` names the job's entry in
    messages); a missing file or section is a :class:`ConfigError`, a malformed one a
    :class:`UserError` naming the file and the line."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise ConfigError(f"{key}.file = {str(path)!r}: no such table file (relative paths are "
                          f"read from the current directory, {Path.cwd()})") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{key}.file = {str(path)!r} cannot be read: "
                          f"{getattr(e, 'strerror', None) or e}") from None
    found = []
    k = 0
    while k < len(lines):
        words = lines[k].split()
        if not words or words[0].startswith("#"):
            k += 1
            continue
        if _is_number(words[0]):
            raise UserError(f"table file {path} line {k + 1}: a data line outside a section "
                            f"(expected a keyword line, got {lines[k].strip()!r})")
        found.append(words[0])
        section, k = _read_body(path, lines, k, words[0])
        if words[0] == keyword:
            return section
    raise ConfigError(f"{key}.keyword = {keyword!r}: table file {path} has no such section "
                      f"(its sections: {', '.join(found) or 'none'})")


def _read_body(path, lines, k, keyword):
    """The section whose keyword is on line ``k``; returns it and the line after it."""
    where = f"table file {path} line"
    k += 1
    while k < len(lines) and not lines[k].split():
        k += 1
    if k == len(lines):
        raise UserError(f"{where} {k}: section {keyword} ends before its line 'N n ...'")
    n, spacing, fprime = _parameters(lines[k].split(), f"{where} {k + 1}")
    declared = k + 1
    rows, numbers = [], []
    k += 1
    while len(rows) < n and k < len(lines):
        words = lines[k].split("#")[0].split()
        if words and not _is_number(words[0]):
            break  # the next section's keyword
        k += 1
        if not words:
            continue
        try:
            if len(words) < 4:
                raise ValueError
            int(words[0])
            values = [float(w) for w in words[1:4]]
        except ValueError:
            raise UserError(f"{where} {k}: expected 'index r energy force', got "
                            f"{lines[k - 1].strip()!r}") from None
        if not all(np.isfinite(values)):
            raise UserError(f"{where} {k}: r, energy and force must be finite numbers, got "
                            f"{lines[k - 1].strip()!r}")
        rows.append(values)
        numbers.append(k)
    if len(rows) < n:
        raise UserError(f"{where} {declared}: section {keyword} declares N {n} but holds "
                        f"{len(rows)} data lines")
    while k < len(lines) and not lines[k].split("#")[0].split():
        k += 1
    if k < len(lines) and _is_number(lines[k].split()[0]):
        raise UserError(f"{where} {declared}: section {keyword} declares N {n} but holds more "
                        f"data lines (line {k + 1} is the {n + 1}th)")
    data = np.array(rows)
    r = data[:, 0]
    for i in range(1, n):
        if not r[i] > r[i - 1]:
            raise UserError(f"{where} {numbers[i]}: r = {r[i]:g} does not exceed r = "
                            f"{r[i - 1]:g} of line {numbers[i - 1]}: the distances must "
                            "increase strictly")
    if r[0] <= 0:
        raise UserError(f"{where} {numbers[0]}: r = {r[0]:g}: distances must be > 0")
    if spacing is not None:
        kind, lo, hi = spacing
        t = np.linspace(0.0, 1.0, n)
        r = lo + (hi - lo) * t if kind == "R" else np.sqrt(lo * lo + (hi * hi - lo * lo) * t)
    section = Section(str(path), keyword, r, data[:, 1].copy(), data[:, 2].copy(), *fprime)
    return section, k


def _parameters(words, where):
    """``N n [R|RSQ lo hi] [FPRIME lo hi]`` -> (n, (kind, lo, hi) or None, (fplo, fphi))."""
    n, spacing, fprime = None, None, (None, None)
    k = 0
    try:
        while k < len(words):
            word = words[k].upper()
            if word == "N":
                n = int(words[k + 1])
                k += 2
            elif word in ("R", "RSQ"):
                lo, hi = float(words[k + 1]), float(words[k + 2])
                if not 0 < lo < hi:
                    raise UserError(f"{where}: {word} {lo:g} {hi:g}: need 0 < rlo < rhi")
                spacing = (word, lo, hi)
                k += 3
            elif word == "FPRIME":
                fprime = (float(words[k + 1]), float(words[k + 2]))
                k += 3
            elif word == "BITMAP":
                raise UserError(f"{where}: BITMAP tables are not supported; write the table "
                                "with N n [R rlo rhi | RSQ rlo rhi]")
            else:
                raise ValueError
    except (ValueError, IndexError):
        raise UserError(f"{where}: expected 'N n [R rlo rhi | RSQ rlo rhi] [FPRIME fplo "
                        f"fphi]', got {' '.join(words)!r}") from None
    if n is None:
        raise UserError(f"{where}: the line after the keyword must give 'N n', got "
                        f"{' '.join(words)!r}")
    if n < 2:
        raise UserError(f"{where}: N {n}: a table needs at least 2 points")
    return n, spacing, fprime


def _is_number(word):
    try:
        float(word)
    except ValueError:
        return False
    return True


def spline(x, y, yp1, ypn):
    """Second derivatives M_i of the clamped cubic spline through (x, y) with end slopes
    ``yp1``, ``ypn`` (the module's tridiagonal system, by the Thomas algorithm)."""
    n = len(x)
    h = np.diff(x)
    slope = np.diff(y) / h
    diag = np.empty(n)
    rhs = np.empty(n)
    diag[0], rhs[0] = 2.0 * h[0], 6.0 * (slope[0] - yp1)
    diag[-1], rhs[-1] = 2.0 * h[-1], 6.0 * (ypn - slope[-1])
    diag[1:-1] = 2.0 * (h[:-1] + h[1:])
    rhs[1:-1] = 6.0 * np.diff(slope)
    upper = np.append(h, 0.0)  # row i: h_{i-1} M_{i-1} + diag_i M_i + h_i M_{i+1}
    lower = np.insert(h, 0, 0.0)
    for i in range(1, n):
        w = lower[i] / diag[i - 1]
        diag[i] -= w * upper[i - 1]
        rhs[i] -= w * rhs[i - 1]
    m = np.empty(n)
    m[-1] = rhs[-1] / diag[-1]
    for i in range(n - 2, -1, -1):
        m[i] = (rhs[i] - upper[i] * m[i + 1]) / diag[i]
    return m


def splint(x, y, m, t, derivative=False):
    """The spline (x, y, M) at the points ``t`` inside [x_1, x_n], or its first derivative."""
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(x) - 2)
    h = x[i + 1] - x[i]
    b = (t - x[i]) / h
    a = 1.0 - b
    if derivative:
        return ((y[i + 1] - y[i]) / h
                + ((1.0 - 3.0 * a * a) * m[i] + (3.0 * b * b - 1.0) * m[i + 1]) * h / 6.0)
    return a * y[i] + b * y[i + 1] + ((a ** 3 - a) * m[i] + (b ** 3 - b) * m[i + 1]) * h * h / 6.0
