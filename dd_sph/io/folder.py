"""The output folder of a run: held by one run at a time, and never a mix of two runs.

A run takes an exclusive ``flock`` on ``DIR/.dd_sph.lock`` (rank 0, for the whole life of
the process; the kernel releases it when the process ends, however it ends), so a second
run into the same folder is refused up front instead of dying on HDF5's own file lock.
A new run removes what an earlier run left in the folder (its trajectory segments, XDMF
index, thermo rows, checkpoints, timing and front files), so that readers and
``dd-sph plot`` never mix two runs; a restart keeps them and removes only the segments
after its checkpoint's, which it is about to write again.
"""
import errno
import fcntl
import os
import re
from pathlib import Path

from ..errors import OutputError, UserError, output_error

LOCK = ".dd_sph.lock"
RUN_FILES = ("trajectory.xmf", "thermo.csv", "checkpoint.h5", "checkpoint_error.h5",
             "timing.txt", "front.csv", "front.png")
SEGMENT = re.compile(r"trajectory\.(\d{4,})\.(h5|gsd)")

_held = {}  # resolved folder -> open lock file of this process


def hold(folder):
    """Create ``folder`` and lock it for this process (again: a no-op). Raises
    :class:`OutputError` when it cannot be created or written, :class:`UserError` when
    another run holds it, or when it holds files of a run's names (``thermo.csv``,
    ``checkpoint.h5``, ...) but no lock file: no dd_sph run wrote them, and they are
    not removed."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        key = folder.resolve()
        if key in _held:
            return
        if not (folder / LOCK).exists():
            _refuse_foreign_files(folder)
        fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise output_error(folder / LOCK if folder.is_dir() else folder, e) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
        os.close(fd)
        if e.errno in (errno.EWOULDBLOCK, errno.EACCES):
            raise UserError(f"output.dir {folder} is in use by another run (process "
                            f"{holder or '?'}): wait for it to end or choose another "
                            "output.dir") from None
        raise output_error(folder / LOCK, e) from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except OSError as e:
        os.close(fd)
        raise output_error(folder / LOCK, e) from None
    _held[key] = fd


def _refuse_foreign_files(folder):
    found = [p.name for _, p in segments(folder)]
    found += [n for n in RUN_FILES if (folder / n).exists()]
    if found:
        raise UserError(f"output.dir {folder} holds {summary(found)}, which no dd_sph run "
                        "wrote there (it has no .dd_sph.lock): a run would replace them; "
                        "choose another output.dir or move them")


def segments(folder):
    """``[(index, path)]`` of the trajectory segments in ``folder`` (H5MD and GSD)."""
    found = []
    for path in Path(folder).glob("trajectory.*"):
        m = SEGMENT.fullmatch(path.name)
        if m:
            found.append((int(m.group(1)), path))
    return sorted(found)


def clear(folder, after_segment=None):
    """Remove an earlier run's files (``after_segment`` None), or for a restart only the
    segments after ``after_segment``. Returns the names removed, sorted."""
    folder = Path(folder)
    doomed = [p for k, p in segments(folder) if after_segment is None or k > after_segment]
    if after_segment is None:
        doomed += [folder / n for n in RUN_FILES]
        doomed += [folder / (n + ".tmp") for n in RUN_FILES]
    removed = []
    for path in doomed:
        try:
            path.unlink()
            removed.append(path.name)
        except FileNotFoundError:
            pass
        except OSError as e:
            raise output_error(path, e) from None
    return sorted(removed)


def summary(names):
    """'trajectory.0000.h5 .. trajectory.0003.h5, thermo.csv' for a list of file names."""
    head = []
    for ext in ("h5", "gsd"):
        segs = sorted(n for n in names if (m := SEGMENT.fullmatch(n)) and m.group(2) == ext)
        if segs:
            head.append(segs[0] if len(segs) == 1 else f"{segs[0]} .. {segs[-1]}")
    return ", ".join(head + [n for n in names if not SEGMENT.fullmatch(n)])


def write_text(path, text):
    """Replace ``path`` with ``text`` atomically (through ``path.tmp``); a file system fault
    raises an :class:`OutputError` naming the file, and the old file stays as it was."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(path)
    except OSError as e:
        try:
            tmp.unlink()
        except OSError:
            pass  # (nothing was written, or the folder is not writable at all)
        raise output_error(path, e) from None


def check_space(path, nbytes):
    """Refuse to start a write of about ``nbytes`` into ``path``'s file system when it has
    less free: HDF5 that meets a full disk in the middle of a write leaves its file in a
    state in which even closing it can crash the process, so a full disk is met here, in
    one clear message, before HDF5 writes anything. The margin covers HDF5's metadata."""
    need = int(1.1 * nbytes) + (64 << 10)
    try:
        st = os.statvfs(Path(path).parent)
    except OSError as e:
        raise output_error(path, e) from None
    free = st.f_bavail * st.f_frsize
    if free < need:
        raise OutputError(f"cannot write {path}: No space left on device (it needs about "
                          f"{need:.3g} bytes, {free:.3g} are free)")
