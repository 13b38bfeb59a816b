"""Trajectory in the H5MD 1.1 layout, written by all ranks together (h5py ``mpio``).

    /h5md                  version [1, 1]; author/name (``output.author``, else the login
                           name); creator/name, creator/version; modules/units (version
                           [1, 0]) when the model writes SI units
    /particles/all/box     dimension, boundary; edges and offset as {step, time, value}
    /particles/all/<name>  {step, time, value[frame, particle, ...]} for position,
                           velocity, image (periodic images crossed since the start,
                           LAMMPS' image flags), the model's fields (density, pressure)
                           and rank (the owner when written); every particle element's
                           and the box's step and time are hard links to the position's
    /particles/all/<name>  value[particle] for id, species and mass, which never change:
                           time-independent elements (a dataset, H5MD 1.1 sec. "time-
                           independent data"); rows ordered by particle id throughout
    /observables/<name>    {step, time, value[frame]}
    /parameters/config     the job's configuration as TOML text

Rows are ordered by id: before each frame the particles are redistributed into
contiguous id blocks (one all-to-all) and each rank writes its block with one
collective write, so the file does not depend on the number of ranks. Without a
parallel HDF5 the blocks are gathered on rank 0, which writes the same layout.

A trajectory is a sequence of segment files ``trajectory.NNNN.h5``: a segment is
closed at every checkpoint, so a crash can only ever damage the segment written
since the last checkpoint, and a restart rewrites exactly that one.
"""
import getpass
import os

import h5py
import numpy as np

from ..comm import IdBlocks, gather_by_id
from ..errors import output_error
from .folder import check_space

# base particle field -> H5MD element name (a model names its own fields)
BASE_ELEMENTS = {"id": "id", "type": "species", "x": "position", "v": "velocity", "mass": "mass",
                 "image": "image"}
# elements that never change: written once per segment, as time-independent datasets
FIXED_ELEMENTS = ("id", "species", "mass")
VERSION = "0.1.0"
abandoned = []  # files whose writes failed, kept open until the process ends


def parallel_hdf5():
    """True when h5py can write with MPI-IO; ``DD_SPH_SERIAL_IO=1`` forces the
    gather-on-rank-0 path (for file systems where MPI-IO misbehaves)."""
    return bool(h5py.get_config().mpi) and os.environ.get("DD_SPH_SERIAL_IO", "0") != "1"


def segment_name(k):
    return f"trajectory.{k:04d}.h5"


def login_name():
    """The user's login name, for ``h5md/author`` when the job names no author."""
    try:
        return getpass.getuser()
    except (OSError, KeyError):  # (no LOGNAME/USER and no password-database entry)
        return "unknown"


def utf8_text(text):
    """``text`` as a scalar fixed-length UTF-8 string that MPI-IO can write (h5py reads
    it back as bytes, to be decoded as UTF-8)."""
    data = text.encode("utf-8")
    return np.array(data, dtype=h5py.string_dtype("utf-8", max(len(data), 1)))


class TrajectoryWriter:
    """Appends frames to the current segment; ``close_segment`` ends it (at checkpoints).

    ``elements`` maps the particle fields to write to their H5MD element names (each
    frame passes those fields); ``units`` maps element and observable names to units
    (empty: reduced units, none written); ``author`` is written as ``h5md/author/name``."""

    def __init__(self, comm, folder, elements, natoms, box, config_text, units, author,
                 segment=0):
        self.comm = comm
        self.folder = folder
        self.elements = dict(elements)
        self.natoms = natoms
        self.box = box
        self.config_text = config_text
        self.units = units
        self.author = author
        self.segment = segment
        self.file = None
        self._opened = False
        self.failed = False  # a write failed: the segment is abandoned, not closed
        self.parallel = parallel_hdf5() and comm.size > 1
        # h5py skips zero-length writes, which hangs a collective one (h5py bug 965):
        # collective only when every id block holds particles
        self.collective = natoms >= comm.size

    # --------------------------------------------------------------- file handling
    def _open(self, local_fields):
        path = self.path
        if self.parallel:
            self.file = h5py.File(path, "w", driver="mpio", comm=self.comm.mpi)
        elif self.comm.rank == 0:
            self.file = h5py.File(path, "w", rdcc_nbytes=0)
        if self.file is not None:
            self._layout(local_fields)

    def _layout(self, local_fields):
        f = self.file
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], dtype=np.int32)
        # strings: variable-length UTF-8 attributes (metadata, which MPI-IO does not write);
        # the configuration, which may exceed an attribute's 64 KiB, as a fixed-length
        # UTF-8 dataset
        h.create_group("author").attrs["name"] = self.author
        c = h.create_group("creator")
        c.attrs["name"] = "dd_sph"
        c.attrs["version"] = VERSION
        if self.units:  # the unit attributes follow H5MD's units module
            h.create_group("modules/units").attrs["version"] = np.array([1, 0], dtype=np.int32)
        group = f.create_group("particles/all")
        # the position's step and time are every particle element's and the box's: the
        # frames of all of them are the same
        names = sorted(self.elements.items(), key=lambda kv: kv[1] != "position")
        clock = None
        for k, name in names:
            a = local_fields[k]  # (every rank's arrays have the same dtype and row shape)
            shape = (self.natoms,) + a.shape[1:]
            if name in FIXED_ELEMENTS:
                ds = group.create_dataset(name, shape, dtype=a.dtype, fill_time="never")
                if name in self.units:
                    ds.attrs["unit"] = self.units[name]
                continue
            g = self._element(group, name, shape, a.dtype, clock)
            clock = clock or g
        box = group.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        box.attrs["boundary"] = np.array(["periodic" if p else "none" for p in self.box.periodic],
                                         dtype=h5py.string_dtype())
        for name in ("edges", "offset"):
            self._element(box, name, (3,), np.float64, clock)
        f.create_group("observables")
        f.create_dataset("parameters/config", data=utf8_text(self.config_text))

    def _element(self, parent, name, shape, dtype, clock=None):
        """An H5MD element {step, time, value}; with ``clock`` (an element) its step and
        time are hard links to the clock's."""
        g = parent.create_group(name)
        if clock is not None:
            g["step"], g["time"] = clock["step"], clock["time"]
        else:
            g.create_dataset("step", (0,), maxshape=(None,), dtype=np.int64, chunks=(256,))
            t = g.create_dataset("time", (0,), maxshape=(None,), dtype=np.float64, chunks=(256,))
            if self.units:
                t.attrs["unit"] = self.units["time"]
        # one chunk per frame and field (up to 2^22 rows): few, large MPI-IO writes
        chunk = (1,) + tuple(min(s, 1 << 22) if i == 0 else s for i, s in enumerate(shape))
        # fill_time="never": parallel HDF5 allocates chunks early and would first write
        # fill values over every frame, doubling the bytes written
        v = g.create_dataset("value", (0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                             chunks=chunk, fill_time="never")
        if name in self.units:
            v.attrs["unit"] = self.units[name]
        return g

    @property
    def path(self):
        return self.folder / segment_name(self.segment)

    def close_segment(self):
        """Close the current segment; the next frame opens the following one (collective).
        A segment whose write failed is not closed but abandoned as it is: HDF5 cannot
        close a file whose writes failed without crashing (it frees the file while h5py
        still holds ids of it), and the segment after the last checkpoint is rewritten
        by a restart anyway."""
        file, self.file = self.file, None
        opened, self._opened = self._opened, False
        if opened:
            self.segment += 1
        if file is None:
            return
        if self.failed:
            abandoned.append(file)
            return
        try:
            file.close()
            return
        except (OSError, RuntimeError) as e:
            fault = output_error(self.folder / segment_name(self.segment - 1), e)
        abandoned.append(file)
        raise fault

    # --------------------------------------------------------------- frames
    def write(self, step, time, local_fields, observables):
        """One frame: every rank passes its locals' fields; collective. A file system
        fault (no space, no permission) raises an :class:`OutputError` naming the segment."""
        self._check_space(local_fields, len(observables))
        try:
            self._write(step, time, local_fields, observables)
            return
        except (OSError, RuntimeError) as e:  # (h5py raises either for HDF5's failures)
            self.failed = True
            fault = output_error(self.path, e)
        # raised outside the handler: no traceback keeps the failed call's h5py objects
        # alive, whose late release after the file's close crashes HDF5
        raise fault

    def _check_space(self, local_fields, n_observables):
        """Rank 0 checks that the frame fits on the disk; every rank learns the answer.
        A new segment also lays out every element: measured about 13 KiB of HDF5
        metadata and step/time chunks per element beyond the frame's own bytes."""
        row = sum(a.dtype.itemsize * int(np.prod(a.shape[1:])) for a in local_fields.values())
        layout = 0 if self._opened else (16 << 10) * (len(self.elements) + 2 + n_observables)
        self.comm.on_rank0(lambda: check_space(self.path, self.natoms * row + layout))

    def _write(self, step, time, local_fields, observables):
        opening = not self._opened
        if opening:
            self._open(local_fields)
            self._opened = True
        if self.parallel or self.comm.size == 1:
            block = IdBlocks(self.comm, local_fields, self.natoms)  # (a field when written)
            first = block.first
        else:
            block, first = gather_by_id(self.comm, local_fields), 0
        if self.file is None:
            return
        f = self.file
        if opening:  # the time-independent elements, once per segment
            for k, name in self.elements.items():
                if name in FIXED_ELEMENTS:
                    self._put(f["particles/all"][name], (), block[k], first)
        frame = f["particles/all/box/edges/step"].shape[0]
        root = self.comm.rank == 0 or not self.parallel
        box = f["particles/all/box"]
        for name, value in (("edges", self.box.edges), ("offset", self.box.lo)):
            self._append(box[name], frame, step, time, root, whole=np.asarray(value))
        for k, name in self.elements.items():
            if name not in FIXED_ELEMENTS:
                self._append(f["particles/all"][name], frame, step, time, root,
                             part=(block[k], first))
        obs = f["observables"]
        for name, value in observables.items():
            if name not in obs:  # collective: every rank creates the same element
                self._element(obs, name, (), np.float64)
            self._append(obs[name], frame, step, time, root, whole=np.float64(value))
        f.flush()  # (a fault such as a full disk shows here, not later in a cache eviction)

    def _append(self, g, frame, step, time, root, whole=None, part=None):
        for ds in (g["step"], g["time"], g["value"]):
            ds.resize(frame + 1, axis=0)
        if root:
            g["step"][frame] = step
            g["time"][frame] = time
        value = g["value"]
        if whole is not None:
            if root:
                value[frame] = whole
        else:
            self._put(value, (frame,), *part)

    def _put(self, ds, index, data, first):
        """This rank's id block ``data`` (rows ``first ..``) into ``ds[index]``: one
        collective write, or independent ones when some block is empty, or rank 0's
        whole gathered rows."""
        if self.parallel and self.collective:
            with ds.collective:
                ds[index + (slice(first, first + len(data)),)] = data
        elif self.parallel:
            if len(data):
                ds[index + (slice(first, first + len(data)),)] = data
        else:
            ds[index] = data

