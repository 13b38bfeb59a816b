"""Trajectory frames in HOOMD-blue's GSD format (``gsd.hoomd``, the HOOMD schema), for
OVITO, HOOMD-blue, MDAnalysis and freud, beside the H5MD trajectory (``output.gsd``).

A GSD segment ``trajectory.NNNN.gsd`` holds the same frames as the H5MD segment of the
same number and ends with it at each checkpoint, so a restart rewrites both. Rank 0
writes the rows gathered by id (``gsd`` has no parallel writer).

Per frame, in the schema's conventions (HOOMD-blue documentation, "GSD file format"):

    configuration/step        the step
    configuration/box         [Lx, Ly, Lz, 0, 0, 0]: the box centred on the origin, so
                              position = x - (lo + edges / 2), wrapped into the box with
                              the images counted in particles/image
    particles/types, typeid   the types by number ("0", "1", ...)
    particles/position, velocity, mass, image
    particles/diameter        twice the radius (granular grains)
    log/particles/<name>      the model's other written fields (density, pressure, rank)
    log/time                  the simulated time

Positions and velocities are single precision, as HOOMD-blue writes them.
"""
import numpy as np

from ..errors import UserError, output_error
from .folder import check_space

# the particle fields the schema names (the model's H5MD element names -> GSD chunk)
SCHEMA = {"velocity": "velocity", "mass": "mass"}


def gsd_name(k):
    return f"trajectory.{k:04d}.gsd"


def require_gsd():
    """The ``gsd.hoomd`` module, or a UserError naming the package to install."""
    try:
        import gsd.hoomd
    except ImportError:
        raise UserError("output.gsd = true needs the gsd package (HOOMD-blue's format): "
                        "pip install gsd") from None
    return gsd.hoomd


class GSDWriter:
    """Frames of gathered rows (rank 0) into the segment the H5MD writer is at;
    ``close_segment`` ends it. ``elements`` maps particle fields to their H5MD element
    names."""

    def __init__(self, folder, elements, box):
        self.hoomd = require_gsd()
        self.folder = folder
        self.elements = dict(elements)
        self.box = box
        self.file = None
        self.path = None

    def write(self, segment, step, time, rows):
        """One frame of ``rows`` (every field of every particle, by id) into segment
        ``segment``."""
        frame = self.frame(step, time, rows)
        path = self.folder / gsd_name(segment)
        if path != self.path:
            self.close_segment()
            self.path = path
        row = sum(a.dtype.itemsize * int(np.prod(a.shape[1:])) for a in rows.values())
        check_space(path, len(rows["x"]) * row + (64 << 10))
        try:
            if self.file is None:
                self.file = self.hoomd.open(path, mode="w")
            self.file.append(frame)
            self.file.flush()
        except OSError as e:
            raise output_error(path, e) from None

    def frame(self, step, time, rows):
        """The :class:`gsd.hoomd.Frame` of ``rows`` at ``step`` and ``time``."""
        f = self.hoomd.Frame()
        box = self.box
        x = np.array(rows["x"], dtype=np.float64)
        image = np.array(rows["image"], dtype=np.int32)
        box.wrap(x, image)  # (between list builds a position may be up to skin/2 outside)
        f.configuration.step = int(step)
        f.configuration.dimensions = 3
        f.configuration.box = [*box.edges.tolist(), 0.0, 0.0, 0.0]
        typeid = np.asarray(rows["type"], dtype=np.uint32)
        f.particles.N = len(x)
        f.particles.types = [str(t) for t in range(int(typeid.max(initial=0)) + 1)]
        f.particles.typeid = typeid
        f.particles.position = (x - (box.lo + 0.5 * box.edges)).astype(np.float32)
        f.particles.image = image
        log = {"time": np.array([time], dtype=np.float64)}
        for k, name in self.elements.items():
            if name in SCHEMA:
                setattr(f.particles, SCHEMA[name], np.asarray(rows[k], dtype=np.float32))
            elif name == "radius":
                f.particles.diameter = (2.0 * np.asarray(rows[k])).astype(np.float32)
            elif name not in ("id", "species", "position", "image"):
                log[f"particles/{name}"] = np.ascontiguousarray(rows[k])
        f.log = log
        return f

    def close_segment(self):
        """End the current segment (a no-op without one)."""
        file, self.file = self.file, None
        if file is not None:
            try:
                file.close()
            except OSError as e:
                raise output_error(self.path, e) from None
