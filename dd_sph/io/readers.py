"""Particles read from a file: a LAMMPS data file, an extended XYZ file, or a frame of a
dd_sph H5MD trajectory or checkpoint (``[system] read``).

Every reader returns a :class:`Snapshot`, plain numpy arrays whose row ``k`` is the
particle dd_sph numbers ``k``, and raises a one-line :class:`UserError` naming the file,
and the line where there is one, on any problem. Nothing here knows of ranks: every rank
reads the file, as every rank makes a lattice.

``lammps-data``
    The file of LAMMPS' ``read_data`` and ``write_data``
    (https://docs.lammps.org/read_data.html), atom style ``atomic``: a title line, then a
    header (``N atoms``, ``M atom types``, ``xlo xhi``, ``ylo yhi``, ``zlo zhi``; a
    triclinic ``xy xz yz`` is refused, as are bonds and their kin), then the sections
    ``Masses`` (type mass), ``Atoms`` (``id type x y z`` and optionally the image flags
    ``ix iy iz``, which dd_sph keeps: the unwrapped positions go on) and ``Velocities``
    (``id vx vy vz``); ``Pair Coeffs`` and ``PairIJ Coeffs`` are skipped (the job's
    ``[lj]`` gives the force law). ``#`` starts a comment. The atoms are numbered 0..N-1
    in ascending LAMMPS id, whatever their order in the file; LAMMPS type ``t`` is
    dd_sph type ``t - 1``. A data file does not say which axes are periodic (LAMMPS'
    ``boundary`` command does): the job's ``box.periodic`` does.
``extxyz``
    The extended XYZ convention of ASE and OVITO
    (https://github.com/libAtoms/extxyz): per frame a line with the count, a comment line
    of ``key=value`` pairs with ``Lattice="ax ay az bx by bz cx cy cz"`` (the three cell
    vectors; only an orthorhombic cell is read), ``Properties=species:S:1:pos:R:3...``
    (the columns: name, type S/R/I/L, count) and ``pbc="T T T"`` (default: all periodic),
    OVITO's ``Origin="x y z"`` if given, then one line per particle. ``pos`` is required;
    ``velo`` (velocities) and ``masses`` or ``mass`` are read when present, other columns
    skipped. Types: a ``species`` column of integers (I, or strings that are all
    integers) gives them as they are; of names (``Ar``, ``Kr``), the sorted distinct
    names are types 0, 1, ... (``Ar`` 0, ``Kr`` 1; the snapshot keeps the names); without
    one every particle is type 0. Particles are numbered in file order. ``radius`` (or
    OVITO's ``Radius``) is read when present. Where the job gives the box (SPH, granular),
    the ``Lattice`` may be left out, and so may the whole comment line's keys: a plain XYZ
    file (count, comment, ``name x y z`` lines) is read as it is.
``h5md``
    A frame of a dd_sph trajectory segment (H5MD 1.1, https://www.nongnu.org/h5md/):
    ``/particles/all/{position, velocity, species, mass, id, radius}``, each either an element
    ``{step, time, value}`` (``value[frame]``) or a time-independent dataset, ``image``
    when the file has it, and the box
    from ``box/edges`` and ``box/offset`` and the ``boundary`` attribute; rows are put in
    ascending id. The step and time are those of the frame. A dd_sph checkpoint (see
    ``checkpoint.py``) is one frame, read and verified by its own reader (a granular
    one's radii too).
"""
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError

FORMATS = ("lammps-data", "extxyz", "h5md")
# suffix -> format; LAMMPS' own examples also name their files data.NAME
SUFFIXES = {".data": "lammps-data", ".lmp": "lammps-data", ".lammps": "lammps-data",
            ".xyz": "extxyz", ".extxyz": "extxyz",
            ".h5": "h5md", ".h5md": "h5md", ".hdf5": "h5md"}
MULTI_FRAME = ("extxyz", "h5md")  # the formats whose files may hold several frames


@dataclass
class Snapshot:
    """Particles read from ``path``: row ``k`` is dd_sph's particle ``k``. ``v`` and
    ``mass`` are None where the file has none, ``periodic`` where it does not say;
    ``lines`` the line of each particle in the file (None for a binary file)."""

    path: str
    x: np.ndarray
    v: np.ndarray | None
    types: np.ndarray
    mass: np.ndarray | None
    ids: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    periodic: tuple | None
    step: int = 0
    time: float = 0.0
    lines: np.ndarray | None = None
    image: np.ndarray | None = None  # periodic images crossed, where the file has them
    radius: np.ndarray | None = None  # grain radii, where the file has them
    names: tuple | None = None  # the species names of types 0, 1, ..., where they were names

    def wrapped(self, box, rows=None):
        """``(x, image, outside)`` of the particles ``rows`` (default: all): the positions
        wrapped into ``box`` along its periodic axes, the file's image flags plus the
        images crossed, and the indices (into ``rows``) of those outside ``box`` (along
        another axis, or not finite)."""
        pick = slice(None) if rows is None else rows
        x = self.x[pick].copy()
        image = np.zeros(x.shape, np.int32) if self.image is None else self.image[pick].copy()
        box.wrap(x, image)
        return x, image, np.flatnonzero(~np.all((x >= box.lo) & (x < box.hi), axis=1))

    def where(self, k):
        """Where particle ``k`` is in the file, for a message."""
        if self.lines is not None:
            return f"{self.path} line {int(self.lines[k])}"
        return f"{self.path}, particle id {int(self.ids[k])}"


def format_of(path, given="auto"):
    """The format ``given``, or for ``"auto"`` the one of the suffix of ``path``; None
    when the suffix names none."""
    if given != "auto":
        return given
    name = Path(path).name.lower()
    if name.startswith("data."):
        return "lammps-data"
    return SUFFIXES.get(Path(name).suffix)


_cache = {}
KEPT = 2  # the files kept read (an SPH job may read its fluid and its walls)


def read(path, fmt="auto", frame=-1, key="system", box=True):
    """The :class:`Snapshot` of ``path`` in the format ``fmt`` (``"auto"``: from the
    suffix), ``frame`` of a file of several (negative: from the end); ``key`` is the
    table whose ``read``, ``format`` and ``frame`` messages name. With ``box`` False the
    job gives the box, and an extended XYZ file need not (``lo``, ``hi`` are then None
    where it does not). The last files read are kept, so that counting the particles
    before set-up costs no second read."""
    fmt = format_of(path, fmt)
    if fmt not in FORMATS:
        raise UserError(f"{path}: cannot tell its format from the suffix; give {key}.format "
                        f"= {', '.join(map(repr, FORMATS))}")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise UserError(f"{path} does not exist") from None
    except OSError as e:
        raise UserError(f"{path} cannot be read: {e.strerror or e}") from None
    held = (os.path.abspath(path), fmt, frame, key, box, st.st_mtime_ns, st.st_size)
    if held not in _cache:
        if fmt == "lammps-data":
            snap = read_lammps_data(path)
        elif fmt == "extxyz":
            snap = read_extxyz(path, frame, key, box)
        else:
            snap = read_h5md(path, frame, key)
        while len(_cache) >= KEPT:
            _cache.pop(next(iter(_cache)))
        _cache[held] = snap
    return _cache[held]


def _lines(path):
    """The file's lines; an unreadable or non-text file is a UserError."""
    if Path(path).is_dir():
        raise UserError(f"{path} is a directory, not a particle file")
    try:
        with open(path, encoding="utf-8") as f:
            return f.read().splitlines()
    except FileNotFoundError:
        raise UserError(f"{path} does not exist") from None
    except UnicodeDecodeError as e:
        raise UserError(f"{path} is not text (byte 0x{e.object[e.start]:02x} at offset "
                        f"{e.start})") from None
    except OSError as e:
        raise UserError(f"{path} cannot be read: {e.strerror or e}") from None


def _frame_index(path, frame, count, key="system"):
    """``frame`` of ``count`` frames as an index from the start."""
    k = frame + count if frame < 0 else frame
    if not 0 <= k < count:
        raise UserError(f"{path} holds {count} frame{'s' * (count != 1)} (0 .. {count - 1}, "
                        f"or -1 .. -{count} from the end): there is no {key}.frame = {frame}")
    return k


# ------------------------------------------------------------------------------ LAMMPS
HEADER = {"atoms": 1, "atom types": 1, "xlo xhi": 2, "ylo yhi": 2, "zlo zhi": 2}
MOLECULAR = ("bonds", "angles", "dihedrals", "impropers", "bond types", "angle types",
             "dihedral types", "improper types", "ellipsoids", "lines", "triangles", "bodies")
SECTIONS = ("Masses", "Atoms", "Velocities", "Pair Coeffs", "PairIJ Coeffs")


def read_lammps_data(path):
    """A LAMMPS data file of atom style atomic (module docstring)."""
    lines = _lines(path)
    rows = [(n + 1, line.split("#", 1)[0].split(), line) for n, line in enumerate(lines)]
    rows = [r for r in rows[1:] if r[1]]  # (line 1 is the title)
    header, k = {}, 0
    while k < len(rows) and _is_number(rows[k][1][0]):
        number, words, _ = rows[k]
        _header_line(path, number, words, header)
        k += 1
    for key in HEADER:
        if key not in header:
            raise UserError(f"{path}: the header has no '{key}' line")
    natoms, ntypes = header["atoms"], header["atom types"]
    lo = np.array([header[f"{d}lo {d}hi"][0] for d in "xyz"])
    hi = np.array([header[f"{d}lo {d}hi"][1] for d in "xyz"])
    for d in range(3):
        if not lo[d] < hi[d]:
            raise UserError(f"{path}: {'xyz'[d]}lo {lo[d]:g} is not below {'xyz'[d]}hi {hi[d]:g}")
    sections = {}
    while k < len(rows):
        number, words, line = rows[k]
        name = line.split("#", 1)[0].strip()
        if name not in SECTIONS:
            more = (" (more atoms than the header's "
                    f"{natoms}?)" if _is_number(words[0]) else "")
            raise UserError(f"{path} line {number}: expected a section ({', '.join(SECTIONS)}), "
                            f"found {line.strip()!r}{more}")
        if name in sections:
            raise UserError(f"{path} line {number}: a second {name} section")
        size, what = {"Masses": (ntypes, "atom types"), "Atoms": (natoms, "atoms"),
                      "Velocities": (natoms, "atoms"), "Pair Coeffs": (ntypes, "atom types"),
                      "PairIJ Coeffs": (ntypes * (ntypes + 1) // 2, "atom type pairs")}[name]
        body = rows[k + 1:k + 1 + size]
        short = next((r for r in body if not _is_number(r[1][0])), None)
        if len(body) < size or short is not None:
            got = body.index(short) if short else len(body)
            end = f"at line {short[0]}" if short else "at the end of the file"
            raise UserError(f"{path} line {number}: the {name} section ends {end} after {got} "
                            f"lines, but the header's {what} make it {size}")
        if name == "Atoms":
            style = line.split("#", 1)[1].strip() if "#" in line else "atomic"
            if style != "atomic":
                raise UserError(f"{path} line {number}: atom style {style!r}: only atom_style "
                                "atomic files are read (id type x y z)")
        sections[name] = (number, body)
        k += 1 + size
    if "Atoms" not in sections:
        raise UserError(f"{path}: no Atoms section")
    ids, types, x, image, where = _atoms(path, sections["Atoms"][1], ntypes)
    order = np.argsort(ids, kind="stable")
    ids, types, x, where = ids[order], types[order], x[order], where[order]
    image = None if image is None else image[order]
    dup = np.flatnonzero(np.diff(ids) == 0)
    if len(dup):
        raise UserError(f"{path} line {where[dup[0] + 1]}: atom id {ids[dup[0]]} is given twice "
                        f"(also on line {where[dup[0]]})")
    mass = None
    if "Masses" in sections:
        mass = _masses(path, sections["Masses"][1], ntypes)[types]
    v = None
    if "Velocities" in sections:
        v = _velocities(path, sections["Velocities"][1], ids)
    return Snapshot(str(path), x, v, types, mass, ids, lo, hi, None, lines=where, image=image)


def _is_number(word):
    try:
        float(word)
        return True
    except ValueError:
        return False


def _header_line(path, number, words, header):
    """One header line ``values keyword...`` into ``header``."""
    text = " ".join(w for w in words if not _is_number(w))
    values = [w for w in words if _is_number(w)]
    if text == "xy xz yz":
        raise UserError(f"{path} line {number}: a triclinic box (xy xz yz): only orthogonal "
                        "boxes are read")
    if text in MOLECULAR:
        if float(values[0]) != 0:
            raise UserError(f"{path} line {number}: the file holds {text}: only atom_style "
                            "atomic files are read")
        return
    if text not in HEADER:
        raise UserError(f"{path} line {number}: unknown header line {' '.join(words)!r}")
    if len(values) != HEADER[text] or words[-len(text.split()):] != text.split():
        raise UserError(f"{path} line {number}: expected {HEADER[text]} number"
                        f"{'s' * (HEADER[text] > 1)} before '{text}'")
    if HEADER[text] == 1:
        count = _integer(path, number, values[0], text)
        if count < (1 if text == "atom types" else 0):
            raise UserError(f"{path} line {number}: {count} {text}")
        header[text] = count
    else:
        header[text] = tuple(_float(path, number, w, text) for w in values)


def _integer(path, number, word, what):
    try:
        return int(word)
    except ValueError:
        raise UserError(f"{path} line {number}: {what} {word!r} is not an integer") from None


def _float(path, number, word, what):
    value = float(word)
    if not np.isfinite(value):
        raise UserError(f"{path} line {number}: {what} {word!r} is not a finite number")
    return value


def _table(path, body, widths, what):
    """The rows ``body`` (line, words, text) as a float array; each must have one of the
    column counts ``widths``."""
    for number, words, _ in body:
        if len(words) not in widths:
            raise UserError(f"{path} line {number}: {what} has "
                            f"{' or '.join(map(str, widths))} columns, this line {len(words)}")
    width = min(widths)
    try:
        table = np.array([words[:width] for _, words, _ in body], dtype=np.float64)
    except ValueError:
        bad = next(r for r in body if not all(_is_number(w) for w in r[1][:width]))
        raise UserError(f"{path} line {bad[0]}: {what}: {' '.join(bad[1])!r} is not "
                        "numbers") from None
    finite = np.isfinite(table).all(axis=1)
    if not finite.all():
        raise UserError(f"{path} line {body[int(np.argmin(finite))][0]}: {what}: not finite")
    return table, np.array([r[0] for r in body])


def _ids(path, column, where, what):
    ids = column.astype(np.int64)
    bad = np.flatnonzero((ids != column) | (ids < 1))
    if len(bad):
        raise UserError(f"{path} line {where[bad[0]]}: {what} {column[bad[0]]:g} is not an "
                        "integer >= 1")
    return ids


def _atoms(path, body, ntypes):
    table, where = _table(path, body, (5, 8), "an Atoms row (atomic: id type x y z [ix iy iz])")
    ids = _ids(path, table[:, 0], where, "atom id")
    types = _ids(path, table[:, 1], where, "atom type")
    bad = np.flatnonzero(types > ntypes)
    if len(bad):
        raise UserError(f"{path} line {where[bad[0]]}: atom type {types[bad[0]]}, but the "
                        f"header declares {ntypes} atom types")
    image = None  # (a row without image flags has none crossed)
    if any(len(words) == 8 for _, words, _ in body):
        image = np.zeros((len(body), 3), dtype=np.int32)
        for k, (number, words, _) in enumerate(body):
            if len(words) == 8:
                try:
                    image[k] = [int(w) for w in words[5:8]]
                except ValueError:
                    raise UserError(f"{path} line {number}: the image flags "
                                    f"{' '.join(words[5:8])!r} are not integers") from None
    return ids, (types - 1).astype(np.int32), table[:, 2:5].copy(), image, where


def _masses(path, body, ntypes):
    table, where = _table(path, body, (2,), "a Masses row (type mass)")
    types = _ids(path, table[:, 0], where, "atom type")
    mass = np.full(ntypes, np.nan)
    for t, m, number in zip(types, table[:, 1], where):
        if t > ntypes or not np.isnan(mass[t - 1]):
            raise UserError(f"{path} line {number}: atom type {t} is "
                            f"{'given twice' if t <= ntypes else f'beyond the {ntypes} types'}")
        if not m > 0:
            raise UserError(f"{path} line {number}: the mass {m:g} of type {t} is not > 0")
        mass[t - 1] = m
    return mass


def _velocities(path, body, ids):
    table, where = _table(path, body, (4,), "a Velocities row (id vx vy vz)")
    vid = _ids(path, table[:, 0], where, "atom id")
    rows = np.searchsorted(ids, vid)
    unknown = np.flatnonzero((rows >= len(ids)) | (ids[np.minimum(rows, len(ids) - 1)] != vid))
    if len(unknown):
        raise UserError(f"{path} line {where[unknown[0]]}: atom id {vid[unknown[0]]} is not "
                        "in the Atoms section")
    seen = np.zeros(len(ids), dtype=bool)
    v = np.empty((len(ids), 3))
    for k, (r, number) in enumerate(zip(rows, where)):
        if seen[r]:
            raise UserError(f"{path} line {number}: atom id {vid[k]} has a second velocity")
        seen[r] = True
    v[rows] = table[:, 1:4]
    return v


# ------------------------------------------------------------------------------ extended XYZ
_PAIR = re.compile(r'(\w+)\s*=\s*(?:"([^"]*)"|(\S+))')


def read_extxyz(path, frame=-1, key="system", box=True):
    """A frame of an extended XYZ file (module docstring)."""
    lines = _lines(path)
    starts, k = [], 0
    while k < len(lines):
        if not lines[k].strip():  # (blank lines after the last frame)
            k += 1
            continue
        try:
            n = int(lines[k].split()[0])
        except ValueError:
            raise UserError(f"{path} line {k + 1}: expected the particle count of a frame, "
                            f"found {lines[k].strip()!r}") from None
        if n < 0 or k + 2 + n > len(lines):
            raise UserError(f"{path} line {k + 1}: the frame declares {n} particles but the "
                            f"file ends after {max(len(lines) - k - 2, 0)} more lines")
        starts.append((k, n))
        k += 2 + n
    if not starts:
        raise UserError(f"{path}: no frame (an extended XYZ file starts with the particle count)")
    first, n = starts[_frame_index(path, frame, len(starts), key)]
    info = {m.group(1).lower(): m.group(2) if m.group(2) is not None else m.group(3)
            for m in _PAIR.finditer(lines[first + 1])}
    comment = first + 2  # (the comment line's number, from 1)
    lo, hi = _lattice(path, comment, info) if box or "lattice" in info else (None, None)
    periodic = _pbc(path, comment, info)
    columns = _properties(path, comment, info)
    body = [(first + 3 + j, lines[first + 2 + j].split()) for j in range(n)]
    width = sum(c for _, _, c in columns.values())
    for number, words in body:
        if len(words) != width:
            raise UserError(f"{path} line {number}: Properties gives {width} columns, this line "
                            f"{len(words)}")
    where = np.array([number for number, _ in body], dtype=np.int64)

    def column(name, kind=np.float64):
        start, _, count = columns[name]
        try:
            return np.array([w[start:start + count] for _, w in body], dtype=kind).reshape(n, count)
        except ValueError:
            bad = next(r for r in body if not all(_is_number(w) for w in r[1][start:start + count]))
            raise UserError(f"{path} line {bad[0]}: the {name} column is not numbers") from None

    x = column("pos")
    bad = np.flatnonzero(~np.isfinite(x).all(axis=1))
    if len(bad):
        raise UserError(f"{path} line {where[bad[0]]}: a position that is not finite")
    v = column("velo") if "velo" in columns else None
    mass_name = next((m for m in ("masses", "mass") if m in columns), None)
    mass = column(mass_name)[:, 0] if mass_name else None
    if mass is not None and not np.all(mass > 0):
        k = int(np.argmin(mass > 0))
        raise UserError(f"{path} line {where[k]}: the mass {mass[k]:g} is not > 0")
    types, names = _species(path, [w[columns["species"][0]] for _, w in body], where) \
        if "species" in columns else (np.zeros(n, dtype=np.int32), None)
    radius = column("radius")[:, 0] if "radius" in columns else None
    if radius is not None and not np.all(radius > 0):
        k = int(np.argmin(radius > 0))
        raise UserError(f"{path} line {where[k]}: the radius {radius[k]:g} is not > 0")
    return Snapshot(str(path), x, v, types, mass, np.arange(n), lo, hi, periodic, lines=where,
                    radius=radius, names=names)


def _numbers(path, number, info, key, count):
    words = info[key].split()
    if len(words) != count or not all(_is_number(w) for w in words):
        raise UserError(f"{path} line {number}: {key}=\"{info[key]}\" is not {count} numbers")
    return np.array(words, dtype=np.float64)


def _lattice(path, number, info):
    if "lattice" not in info:
        raise UserError(f"{path} line {number}: no Lattice=\"...\": the box must be given")
    cell = _numbers(path, number, info, "lattice", 9).reshape(3, 3)
    off = cell - np.diag(np.diag(cell))
    if np.any(np.abs(off) > 1e-12 * np.abs(cell).max()):
        raise UserError(f"{path} line {number}: Lattice=\"{info['lattice']}\" is not "
                        "orthorhombic (the cell vectors must be along x, y and z)")
    if not np.all(np.diag(cell) > 0):
        raise UserError(f"{path} line {number}: Lattice=\"{info['lattice']}\" has an edge <= 0")
    lo = _numbers(path, number, info, "origin", 3) if "origin" in info else np.zeros(3)
    return lo, lo + np.diag(cell)


def _pbc(path, number, info):
    if "pbc" not in info:
        return (True, True, True)
    flags = info["pbc"].split()
    truth = {"t": True, "true": True, "1": True, "f": False, "false": False, "0": False}
    if len(flags) != 3 or any(f.lower() not in truth for f in flags):
        raise UserError(f"{path} line {number}: pbc=\"{info['pbc']}\" is not three flags T or F")
    return tuple(truth[f.lower()] for f in flags)


def _properties(path, number, info):
    """``{name: (first column, type, count)}`` of ``Properties=``."""
    spec = info.get("properties", "species:S:1:pos:R:3")
    parts = spec.split(":")
    if len(parts) % 3:
        raise UserError(f"{path} line {number}: Properties={spec} is not name:type:count triples")
    columns, start = {}, 0
    for name, kind, count in zip(parts[::3], parts[1::3], parts[2::3]):
        if kind not in ("S", "R", "I", "L") or not count.isdigit() or int(count) < 1:
            raise UserError(f"{path} line {number}: Properties entry {name}:{kind}:{count} "
                            "(type S, R, I or L and a count >= 1)")
        columns[name.lower()] = (start, kind, int(count))
        start += int(count)
    for name, count in (("pos", 3), ("velo", 3), ("species", 1), ("masses", 1), ("mass", 1),
                        ("radius", 1)):
        if name in columns and columns[name][2] != count:
            raise UserError(f"{path} line {number}: Properties gives {name} {columns[name][2]} "
                            f"columns, not {count}")
    if "pos" not in columns:
        raise UserError(f"{path} line {number}: Properties={spec} has no pos:R:3")
    return columns


def _species(path, names, where):
    """Types from the species column: integers as they are, else the sorted names 0, 1, ...;
    and the names of those types (None for integers)."""
    if all(re.fullmatch(r"[+-]?\d+", s) for s in names):
        types = np.array(names, dtype=np.int64)
        if len(types) and types.min() < 0:
            k = int(np.argmin(types))
            raise UserError(f"{path} line {where[k]}: species {types[k]}: types are >= 0")
        return types.astype(np.int32), None
    distinct, types = np.unique(np.array(names), return_inverse=True)
    return types.astype(np.int32), tuple(str(s) for s in distinct)


# ------------------------------------------------------------------------------ H5MD
def read_h5md(path, frame=-1, key="system"):
    """A frame of a dd_sph trajectory segment, or a dd_sph checkpoint (module docstring)."""
    import h5py  # (only the jobs that read HDF5 load it)

    if Path(path).is_dir():
        raise UserError(f"{path} is a directory, not a trajectory or checkpoint file")
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise UserError(f"{path} does not exist") from None
    except OSError as e:
        raise UserError(f"{path} is not a readable HDF5 file ({' '.join(str(e).split())})") from None
    with f:
        held = f.attrs.get("format")
        if held is not None and np.asarray(held).tobytes().startswith(b"dd_sph checkpoint"):
            f.close()
            return _checkpoint(path, frame, key)
        try:
            return _trajectory(path, f, frame, h5py, key)
        except (KeyError, ValueError, TypeError, OSError) as e:
            raise UserError(f"{path} is not a dd_sph H5MD trajectory ({' '.join(str(e).split())})"
                            ) from None


def _checkpoint(path, frame, key):
    from .checkpoint import load_checkpoint

    _frame_index(path, frame, 1, key)
    # (the base fields of any law, and a granular one's radii)
    state = load_checkpoint(path, lambda law: {"radius": (np.float64, ())} if law == "granular"
                            else {})
    p = state["particles"]
    return Snapshot(str(path), p["x"], p["v"], p["type"].astype(np.int32), p["mass"],
                    p["id"], state["box_lo"], state["box_hi"],
                    tuple(bool(b) for b in state["periodic"]), state["step"], state["time"],
                    image=p["image"], radius=p.get("radius"))


def _trajectory(path, f, frame, h5py, key):
    group = f.get("particles/all")
    if group is None or "position" not in group:
        raise UserError(f"{path} has no /particles/all/position: not an H5MD trajectory")
    pos = group["position"]
    k = _frame_index(path, frame, pos["value"].shape[0], key)

    def element(name, parent=group):
        """The frame's value of the element ``name`` (None when absent): an element
        {step, time, value} or a time-independent dataset."""
        obj = parent.get(name)
        if obj is None:
            return None
        return obj[...] if isinstance(obj, h5py.Dataset) else obj["value"][k]

    x = np.asarray(element("position"), dtype=np.float64)
    n = len(x)
    ids = element("id")
    ids = np.arange(n) if ids is None else np.asarray(ids, dtype=np.int64)
    order = np.argsort(ids, kind="stable")
    v, types, mass, image, radius = (element(name) for name in
                                     ("velocity", "species", "mass", "image", "radius"))
    types = np.zeros(n, dtype=np.int32) if types is None else np.asarray(types, dtype=np.int32)
    box = group["box"]
    edges = np.asarray(element("edges", box), dtype=np.float64)
    lo = element("offset", box)
    lo = np.zeros(3) if lo is None else np.asarray(lo, dtype=np.float64)
    boundary = box.attrs.get("boundary")
    periodic = None if boundary is None else tuple(
        (b.decode() if isinstance(b, bytes) else str(b)) == "periodic" for b in boundary)
    bad = np.flatnonzero(~np.isfinite(x).all(axis=1))
    if len(bad):
        raise UserError(f"{path} frame {k}: the position of particle id {int(ids[bad[0]])} "
                        "is not finite")
    step = int(pos["step"][k]) if "step" in pos else 0
    time = float(pos["time"][k]) if "time" in pos else 0.0
    return Snapshot(str(path), x[order], None if v is None else np.asarray(v, np.float64)[order],
                    types[order], None if mass is None else np.asarray(mass, np.float64)[order],
                    ids[order], lo, lo + edges, periodic, step, time,
                    image=None if image is None else np.asarray(image, np.int32)[order],
                    radius=None if radius is None else np.asarray(radius, np.float64)[order])
