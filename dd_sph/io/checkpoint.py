"""Checkpoints: the whole state in one HDF5 file that is either complete or absent,
and that a restart verifies before it trusts a byte of it.

    /particles/<field>   every per-particle field, rows ordered by id
    /text/<name>         law, config (TOML), thermostat (RNG state as JSON, or empty)
    /decomposition/grid  the grid of bricks (Px, Py, Pz) it was written on
    /decomposition/cuts_x, cuts_y, cuts_z   its cut planes (P_d + 1 along each d)
    attrs                format, step, time, dt, natoms, nranks, segment (of the
                         trajectory), builds (neighbour-list builds so far, for
                         balance.every), box_lo, box_hi, periodic

Everything is under a checksum, so that a flipped bit is found instead of restarted
from: the file is in the HDF5 1.10 format (``libver=("v110", "v110")``), whose
superblock, object headers (attributes included) and chunk indexes carry checksums, and
every dataset is chunked through the ``fletcher32`` filter, one checksum per chunk.
Strings are fixed-length (variable-length ones live in the global heap, which has no
checksum); text is UTF-8. The chunks depend on the particle count alone, so the file
holds the same data whatever the number of ranks that wrote it. A restart may run on
any grid; it takes the cuts when it runs on the one they were written on. Format 2
(slabs only: ``/slabs/bounds``) is read as the grid ``(nranks, 1, 1)``.

With parallel HDF5 every rank writes its id block into ``NAME.tmp`` (filters need
collective writes there, which a rank without rows joins with an empty selection);
otherwise rank 0 gathers everything and writes the file. Rank 0 syncs it and renames
it onto ``NAME`` only after every rank has closed it, so the previous checkpoint
survives a crash at any moment (``os.replace`` is atomic on POSIX file systems).
Reading checks the checksums, then every value, and names what is wrong.
"""
import io
import json
import math
import os
import tomllib
from pathlib import Path

import h5py
import numpy as np

from ..comm import gather_by_id, to_id_blocks
from ..errors import OutputError, UserError, output_error
from ..particles import BASE_FIELDS
from .folder import check_space
from .h5md import parallel_hdf5

FORMAT = "dd_sph checkpoint 4"
BRICK_FORMAT = "dd_sph checkpoint 3"  # without /particles/image (read as no image crossed)
SLAB_FORMAT = "dd_sph checkpoint 2"  # the cuts of slabs alone, /slabs/bounds, no images
OLD_FORMATS = ("dd_sph checkpoint 1",)  # written without checksums
LIBVER = ("v110", "v110")  # checksummed metadata, readable by every HDF5 since 1.10
CHUNK_ROWS = 1 << 16  # particles per chunk, each under its own checksum
TEXTS = ("law", "config", "thermostat")
# attribute -> (dtype written, shape, what it must be, the test of its values)
ATTRIBUTES = {
    "step": (np.int64, (), "an integer >= 0", lambda a: a >= 0),
    "natoms": (np.int64, (), "an integer >= 0", lambda a: a >= 0),
    "segment": (np.int64, (), "an integer >= 0", lambda a: a >= 0),
    "builds": (np.int64, (), "an integer >= 0", lambda a: a >= 0),
    "nranks": (np.int64, (), "an integer >= 1", lambda a: a >= 1),
    "time": (np.float64, (), "a finite number >= 0", lambda a: np.isfinite(a) & (a >= 0)),
    "dt": (np.float64, (), "a finite number > 0", lambda a: np.isfinite(a) & (a > 0)),
    "box_lo": (np.float64, (3,), "3 finite numbers", np.isfinite),
    "box_hi": (np.float64, (3,), "3 finite numbers", np.isfinite),
    "periodic": (np.int8, (3,), "3 flags (0 or 1)", lambda a: (a == 0) | (a == 1)),
}
# what h5py raises when HDF5 fails: on reading a damaged file (checksums, heaps,
# messages), and on writing (the error stack's class picks the exception)
H5_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError)


# ---------------------------------------------------------------------------- writing
def write_checkpoint(comm, path, fields, natoms, attrs, decomposition):
    """Collective: write the state to ``path`` atomically.

    ``attrs`` holds the keys of :data:`ATTRIBUTES` and the texts of :data:`TEXTS`. A file
    system fault (no space, no permission) removes ``NAME.tmp``, keeps the previous
    checkpoint and raises an :class:`OutputError` naming ``path``, the same on every rank
    (for the parallel writer, see :func:`_write_parallel` for when it cannot).
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    if parallel_hdf5() and comm.size > 1:
        problem = _write_parallel(comm, path, tmp, fields, natoms, attrs, decomposition)
    else:
        problem = _write_gathered(comm, path, tmp, fields, natoms, attrs, decomposition)
    if comm.rank == 0:
        if problem is None:
            problem = _attempt(path, os.replace, tmp, path)
        if problem is not None:
            tmp.unlink(missing_ok=True)
    problem = comm.bcast(problem)
    if problem is not None:
        raise problem


def _attempt(path, call, *args):
    """The :class:`OutputError` of the ``OSError`` that ``call(*args)`` raised, or None."""
    try:
        call(*args)
    except OSError as e:
        return output_error(path, e)
    return None


def _write_gathered(comm, path, tmp, fields, natoms, attrs, decomposition):
    """Rank 0 gathers the particles and makes the whole file in memory, then writes its
    bytes with plain file I/O: a fault is then an ordinary ``OSError``, and HDF5 never
    meets it (HDF5 1.10 cannot close a file whose write failed, and crashes when it
    tries again, at the latest at exit). Rank 0's problem, or None."""
    block = gather_by_id(comm, fields)
    if comm.rank != 0:
        return None
    return _attempt(path, _write_image, tmp, block, natoms, attrs, decomposition)


def _write_image(tmp, block, natoms, attrs, decomposition):
    memory = io.BytesIO()
    with h5py.File(memory, "w", libver=LIBVER) as f:
        _write_content(f, block, 0, natoms, attrs, decomposition, None)
    with open(tmp, "wb") as out:
        out.write(memory.getbuffer())
        out.flush()
        os.fsync(out.fileno())  # on the disk before the rename makes it the checkpoint


def _write_parallel(comm, path, tmp, fields, natoms, attrs, decomposition):
    """Every rank writes its id block with parallel HDF5; the problem, the same on every
    rank, or None.

    HDF5 cannot recover from a fault inside MPI-IO (it may reach some ranks only, hold
    the others inside a collective call, and a file whose close failed crashes the
    process), so rank 0 first checks that the file system has room for it, the usual
    fault, which every rank then raises alike. A fault that HDF5 still meets is agreed
    on after each call (:func:`_in_step`); where the ranks cannot agree, the ranks that
    met it raise it at once, as the run's own timed agreement on errors expects.
    """
    block, first = to_id_blocks(comm, fields, natoms)
    problem = None
    if comm.rank == 0:
        try:
            check_space(path, _size(block, natoms, attrs))
        except OutputError as e:
            problem = e
    problem = comm.bcast(problem)
    if problem is not None:
        return problem
    try:
        _write_file(tmp, block, first, natoms, attrs, decomposition, comm)
    except _Alone as e:  # the other ranks may be held inside HDF5: no collective call
        if comm.rank == 0:
            tmp.unlink(missing_ok=True)
        raise output_error(path, e) from None
    except OSError as e:
        problem = output_error(path, e)
    # (also the barrier after which every rank has closed the file)
    problem = comm.first_given(problem)
    if problem is None and comm.rank == 0:
        problem = _attempt(path, _sync, tmp)
    return problem


def _size(block, natoms, attrs):
    """The bytes of the file: the particle rows and the texts (check_space adds HDF5's
    metadata)."""
    row = sum(a.dtype.itemsize * math.prod(a.shape[1:]) for a in block.values())
    text = sum(len(attrs[k].encode("utf-8")) for k in TEXTS)
    return natoms * row + text


def _sync(tmp):
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)  # on the disk before the rename makes it the checkpoint
    finally:
        os.close(fd)


def _write_file(tmp, block, first, natoms, attrs, decomposition, comm):
    """Write and close ``tmp`` with parallel HDF5. A fault is raised as an ``OSError``
    once every rank has tried to close the file, or at once as :class:`_Alone` when the
    ranks did not agree on it."""
    f = _in_step(comm, lambda: h5py.File(tmp, "w", driver="mpio", comm=comm.mpi, libver=LIBVER))
    try:
        _write_content(f, block, first, natoms, attrs, decomposition, comm)
    except _Alone:
        raise
    except OSError:
        try:
            f.close()
        except H5_ERRORS:
            pass  # the first fault is the one to report
        raise
    _in_step(comm, f.close)


def _write_content(f, block, first, natoms, attrs, decomposition, comm):
    """This rank's id ``block`` (rows from id ``first``), and from rank 0 the grid, cuts and
    the texts. The datasets and the attributes are made by every rank alike (parallel
    HDF5 wants that of metadata)."""
    shared = comm is None or comm.rank == 0
    _in_step(comm, f.attrs.create, "format", np.bytes_(FORMAT))
    for k, v in attrs.items():
        if k in TEXTS:
            data = v.encode("utf-8")
            rows = np.array([data] if shared else [], dtype=f"S{max(len(data), 1)}")
            _write_dataset(f, f"text/{k}", (1,), h5py.string_dtype("utf-8", rows.itemsize),
                           0, rows, comm)
        else:
            dtype, shape, _, _ = ATTRIBUTES[k]
            _in_step(comm, f.attrs.create, k, np.asarray(v, dtype=dtype).reshape(shape))
    for k, a in block.items():
        _write_dataset(f, f"particles/{k}", (natoms,) + a.shape[1:], a.dtype, first, a, comm)
    arrays = {"grid": np.asarray(decomposition["grid"], dtype=np.int64)}
    arrays.update({f"cuts_{'xyz'[d]}": np.asarray(c, dtype=np.float64)
                   for d, c in enumerate(decomposition["cuts"])})
    for k, a in arrays.items():
        _write_dataset(f, f"decomposition/{k}", a.shape, a.dtype, 0, a if shared else a[:0],
                       comm)


def _write_dataset(f, name, shape, dtype, first, rows, comm):
    ds = _in_step(comm, _dataset, f, name, shape, dtype)
    _in_step(comm, _write_rows, ds, first, rows, comm is not None)


def _in_step(comm, call, *args):
    """``call(*args)``, an HDF5 call that every rank makes; its faults raised as
    ``OSError``.

    In parallel HDF5 a file system fault may reach some ranks only: rank 0 alone writes
    the metadata, and MPI-IO only the ranks it has write the bytes. With ``comm`` the
    ranks therefore agree on the faults after each call (:meth:`Comm.agree_on_fault`), and
    every rank raises the first rank's.
    """
    fault = None
    try:
        result = call(*args)
    except H5_ERRORS as e:
        fault = (getattr(e, "errno", None), getattr(e, "strerror", None) or one_line(e))
    if comm is not None:
        fault, alone = comm.agree_on_fault(fault)
        if alone:
            raise _Alone(*fault)
    if fault is not None:
        raise OSError(*fault)
    return result


class _Alone(OSError):
    """A fault that the other ranks did not come to agree on within ``AGREE_SECONDS``."""


def _dataset(f, name, shape, dtype):
    """A dataset in chunks of :data:`CHUNK_ROWS` rows, each under a fletcher32 checksum
    (an empty one has no data to protect, and HDF5 no chunk that fits it)."""
    if shape[0] == 0:
        return f.create_dataset(name, shape, dtype=dtype)
    chunks = (min(shape[0], CHUNK_ROWS),) + tuple(shape[1:])
    # fill_time="never": every row is written, so filling the chunks first is wasted
    return f.create_dataset(name, shape, dtype=dtype, chunks=chunks, fletcher32=True,
                            fill_time="never")


def _write_rows(ds, first, rows, collective):
    """Write ``rows`` into ``ds`` from row ``first``. A ``collective`` write (parallel
    HDF5 filters need one) is joined by a rank without rows with an empty selection:
    h5py's ``ds[...] = rows`` would skip the call and leave the others waiting."""
    rows = np.ascontiguousarray(rows, dtype=ds.dtype)
    if ds.shape[0] == 0:
        return
    file_space = ds.id.get_space()
    if len(rows):
        file_space.select_hyperslab((first,) + (0,) * (ds.ndim - 1), rows.shape)
        memory_space = h5py.h5s.create_simple(rows.shape)
    else:
        file_space.select_none()
        rows = np.zeros((1,) + ds.shape[1:], dtype=ds.dtype)
        memory_space = h5py.h5s.create_simple(rows.shape)
        memory_space.select_none()
    dxpl = None
    if collective:
        dxpl = h5py.h5p.create(h5py.h5p.DATASET_XFER)
        dxpl.set_dxpl_mpio(h5py.h5fd.MPIO_COLLECTIVE)
    ds.id.write(memory_space, file_space, rows, mtype=ds.id.get_type(), dxpl=dxpl)


# ---------------------------------------------------------------------------- reading
def read_checkpoint(path, law, extra_fields):
    """The state of the checkpoint ``path`` for a job of ``law``, whose particles carry
    ``extra_fields`` (the law's ``{name: (dtype, trailing shape)}``), verified whole:
    any damage or inconsistency raises a one-line :class:`UserError` naming the file."""
    def fields_of(held):
        if held != law:
            raise UserError(f"checkpoint {path} holds a {held} system, but this job is {law}")
        return extra_fields
    return load_checkpoint(path, fields_of)


def read_restart(comm, path, model, natoms, box):
    """The state of the checkpoint ``path`` for a job of ``model`` (its particles in
    ``state["particles"]``), read and checked on rank 0 alone, then broadcast: a file
    that only rank 0 can see (a node-local path) restarts, and a damaged one stops every
    rank at once with the same message. Its box and particle count must be the job's."""
    def read():
        state = read_checkpoint(path, model.name, model.saved_fields())
        check_matches(state, path, natoms, box)
        return state

    state = comm.on_rank0(read)
    particles = comm.bcast_arrays(state.pop("particles") if state else {})
    state = comm.bcast(state)
    state["particles"] = particles
    return state


def restart_arrays(state, model, path):
    """``(x, v, type, mass, the model's fields and the image flags)`` of a restart's
    particles, which the model first checks it can continue."""
    arrays = state["particles"]
    model.check_restart(arrays, path)
    return (arrays["x"], arrays["v"], arrays["type"], arrays["mass"],
            {k: arrays[k] for k in [*model.saved_fields(), "image"]})


def check_matches(state, path, natoms, box):
    """Refuse a checkpoint whose particle count or box is not this job's."""
    if int(state["natoms"]) != natoms:
        raise UserError(f"checkpoint {path} holds {int(state['natoms'])} particles but "
                        f"this job makes {natoms}: restart with the job that wrote it")
    lo, hi = np.asarray(state["box_lo"]), np.asarray(state["box_hi"])
    tol = 1e-12 * box.edges.max()
    same = (np.allclose(lo, box.lo, rtol=1e-12, atol=tol)
            and np.allclose(hi, box.hi, rtol=1e-12, atol=tol)
            and tuple(bool(b) for b in state["periodic"]) == box.periodic)
    if not same:
        raise UserError(f"checkpoint {path} was written for the box {lo.tolist()}.."
                        f"{hi.tolist()} (periodic {[bool(b) for b in state['periodic']]}), "
                        f"but this job's box is {box.lo.tolist()}..{box.hi.tolist()}"
                        f" (periodic {list(box.periodic)}): restart with the job that "
                        "wrote it")


def load_checkpoint(path, fields_of):
    """The verified state of ``path``; ``fields_of(law)`` gives the extra particle fields
    of the law the file names (or raises the :class:`UserError` that refuses it).

    The checksums are verified as HDF5 reads: a flipped bit surfaces as one of h5py's
    exceptions, turned here into a :class:`UserError`. Then every value is checked, so
    that a file that HDF5 reads well but that no run wrote is refused as well.
    """
    path = Path(path)
    if path.is_dir():
        raise UserError(f"checkpoint {path} is a directory: give its checkpoint.h5")
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise UserError(f"checkpoint {path} does not exist") from None
    except OSError as e:
        raise UserError(f"checkpoint {path} is not a readable HDF5 file ({one_line(e)}): "
                        "it may be truncated or damaged; use an earlier checkpoint") from None
    try:
        with f:
            return _read(f, path, fields_of)
    except H5_ERRORS as e:
        raise UserError(f"checkpoint {path} is damaged ({one_line(e)}): "
                        "use an earlier checkpoint") from None


def _read(f, path, fields_of):
    """The state, checked field by field in the order of :data:`ATTRIBUTES`, texts,
    particles and decomposition (the first problem is the one named)."""
    # every attribute and object header read first: a damaged one raises here, where
    # h5py's ``in`` and ``get`` would take it for an absent one
    attrs = dict(f.attrs.items())
    datasets = {}
    f.visititems(lambda name, obj: _add_dataset(datasets, name, obj))
    _check_format(attrs, path)
    state = {"format": _decoded(attrs.get("format"))}
    for k in ATTRIBUTES:
        state[k] = _attribute(attrs, path, k)
    if not np.all(state["box_lo"] < state["box_hi"]):
        _refuse(path, f"box_lo {state['box_lo'].tolist()} is not below box_hi "
                      f"{state['box_hi'].tolist()} in every direction")
    text = {k: _text(datasets, path, k) for k in TEXTS}
    extra_fields = fields_of(text["law"])
    state["law"] = text["law"]
    state["config"] = _toml(path, text["config"])
    state["thermostat"] = _rng_state(path, text["thermostat"])
    state["particles"] = _particles(datasets, path, state["natoms"], extra_fields,
                                    images=state["format"] == FORMAT)
    state["decomposition"] = (_slabs(datasets, path, state) if state["format"] == SLAB_FORMAT
                              else _bricks(datasets, path, state))
    return state


def _add_dataset(datasets, name, obj):
    if isinstance(obj, h5py.Dataset):
        datasets[name] = obj  # (returns None: visititems goes on)


def _check_format(attrs, path):
    held = _decoded(attrs.get("format"))
    if held in (FORMAT, BRICK_FORMAT, SLAB_FORMAT):
        return
    if held in OLD_FORMATS:
        raise UserError(f"checkpoint {path} was written by an older dd_sph ({held!r}, without "
                        "checksums) and cannot be verified: restart it with that version, or "
                        "rerun the job with this one")
    if isinstance(held, str) and held.startswith("dd_sph checkpoint"):
        raise UserError(f"checkpoint {path} has the format {held!r}, but this dd_sph "
                        f"reads {FORMAT!r}")
    raise UserError(f"{path} is not a dd_sph checkpoint (no format attribute {FORMAT!r})")


def _attribute(attrs, path, key):
    """The attribute ``key`` as :data:`ATTRIBUTES` wants it: a Python int or float, or
    an array of 3."""
    if key not in attrs:
        _refuse(path, f"attribute {key!r} is missing")
    dtype, shape, what, test = ATTRIBUTES[key]
    a = np.asarray(attrs[key])
    integer = np.dtype(dtype).kind in "iu"
    kinds = ("iub" if key == "periodic" else "iu") if integer else "iuf"
    if a.shape != shape or a.dtype.kind not in kinds or not np.all(test(a)):
        _refuse(path, f"attribute {key!r} = {_shown(a)} is not {what}")
    if shape:
        return a.astype(dtype)
    return int(a) if integer else float(a)


def _text(datasets, path, key):
    """The UTF-8 text ``/text/key``: one fixed-length string."""
    name = f"text/{key}"
    if name not in datasets:
        _refuse(path, f"/{name} is missing")
    ds = datasets[name]
    if ds.shape != (1,) or ds.dtype.kind != "S":
        _refuse(path, f"/{name} is not a text of one fixed-length string")
    try:
        return ds[0].decode("utf-8")
    except UnicodeDecodeError as e:
        _refuse(path, f"/{name} is not UTF-8 text ({e})")


def _toml(path, text):
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        _refuse(path, f"/text/config is not valid TOML ({one_line(e)})")
    return text


def _rng_state(path, text):
    """The thermostat's random generator state (a numpy ``bit_generator.state`` dict),
    None when the run had no thermostat (empty text). Valid when a fresh bit generator
    of its kind accepts it."""
    if not text:
        return None
    try:
        state = json.loads(text)
    except json.JSONDecodeError as e:
        _refuse(path, f"/text/thermostat is not valid JSON ({e})")
    name = state.get("bit_generator") if isinstance(state, dict) else None
    kind = getattr(np.random, name, None) if isinstance(name, str) else None
    if not (isinstance(kind, type) and issubclass(kind, np.random.BitGenerator)):
        _refuse(path, "/text/thermostat is not the state of a numpy random generator")
    try:
        kind().state = state
    except (TypeError, ValueError, KeyError, OverflowError) as e:
        _refuse(path, f"/text/thermostat is not a valid {name} state ({one_line(e)})")
    return state


def _particles(datasets, path, natoms, extra_fields, images=True):
    """Every particle field, rows by id: shapes, kinds and values checked. Without
    ``images`` (a format before image flags) the image flags are zero: the images are
    counted from the restart on."""
    arrays = {}
    for k, (dtype, trailing) in {**BASE_FIELDS, **extra_fields}.items():
        if k == "image" and not images:
            arrays[k] = np.zeros((natoms,) + tuple(trailing), dtype=dtype)
            continue
        name = f"particles/{k}"
        if name not in datasets:
            _refuse(path, f"/{name} is missing")
        ds = datasets[name]
        shape = (natoms,) + tuple(trailing)
        if ds.shape != shape:
            _refuse(path, f"/{name} has the shape {ds.shape}, not {shape}")
        kinds = "iu" if np.dtype(dtype).kind in "iu" else "f"
        if ds.dtype.kind not in kinds:
            _refuse(path, f"/{name} holds {ds.dtype} values, not {np.dtype(dtype)}")
        arrays[k] = ds[...]
    if not np.array_equal(arrays["id"], np.arange(natoms)):
        _refuse(path, f"the ids are not 0 .. {natoms - 1}")
    for k, a in arrays.items():
        if a.dtype.kind == "f":
            bad = np.flatnonzero(~np.isfinite(a.reshape(natoms, -1)).all(axis=1))
            if len(bad):
                raise UserError(f"checkpoint {path} holds a non-finite {k} of particle {bad[0]}: "
                                "it was written when the run failed; restart from an earlier one")
    bad = np.flatnonzero(arrays["mass"] <= 0)
    if len(bad):
        _refuse(path, f"particle {bad[0]} has the mass {arrays['mass'][bad[0]]:g}, not > 0")
    return arrays


def _bricks(datasets, path, state):
    """The grid (integers >= 1 whose product is nranks) and along each dimension its
    P_d + 1 increasing cut planes from box_lo to box_hi."""
    ds = datasets.get("decomposition/grid")
    if ds is None:
        _refuse(path, "/decomposition/grid is missing")
    grid = ds[...] if ds.shape == (3,) and ds.dtype.kind in "iu" else None
    if grid is None or np.any(grid < 1) or int(np.prod(grid)) != state["nranks"]:
        _refuse(path, f"/decomposition/grid {_shown(ds[...])} is not 3 counts >= 1 whose "
                      f"product is nranks = {state['nranks']}")
    grid = tuple(int(g) for g in grid)
    return {"grid": grid, "cuts": [_cuts(datasets, path, state, d,
                                         f"decomposition/cuts_{'xyz'[d]}", grid[d])
                                   for d in range(3)]}


def _slabs(datasets, path, state):
    """Format 2: the slab bounds along x, the grid (nranks, 1, 1)."""
    n = int(state["nranks"])
    cuts = [_cuts(datasets, path, state, 0, "slabs/bounds", n)]
    cuts += [np.array([state["box_lo"][d], state["box_hi"][d]]) for d in (1, 2)]
    return {"grid": (n, 1, 1), "cuts": cuts}


def _cuts(datasets, path, state, d, name, parts):
    """``parts + 1`` increasing numbers from box_lo to box_hi along ``d``."""
    if name not in datasets:
        _refuse(path, f"/{name} is missing")
    ds = datasets[name]
    if ds.shape != (parts + 1,) or ds.dtype.kind not in "iuf":
        _refuse(path, f"/{name} has the shape {ds.shape}, not {(parts + 1,)} "
                      f"numbers (one more than the {parts} regions along {'xyz'[d]})")
    b = ds[...].astype(np.float64)
    lo, hi = state["box_lo"][d], state["box_hi"][d]
    if not (np.all(np.isfinite(b)) and np.all(np.diff(b) > 0) and lo <= b[0] and b[-1] <= hi):
        _refuse(path, f"/{name} {_shown(b)} are not increasing from box_lo to box_hi "
                      f"along {'xyz'[d]} ({lo:g} .. {hi:g})")
    return b


def _refuse(path, problem):
    raise UserError(f"checkpoint {path} is corrupt: {problem}")


def _decoded(v):
    """An attribute's text (h5py gives fixed-length strings as bytes); None when absent,
    not text, or not UTF-8."""
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v[()]
    if isinstance(v, bytes):
        try:
            return v.decode("utf-8")
        except UnicodeDecodeError:
            return None
    return v if isinstance(v, str) else None


def _shown(a):
    """A value for a one-line message, cut short."""
    a = np.asarray(a)
    text = repr(a.item()) if a.shape == () else " ".join(np.array2string(a, threshold=6).split())
    return text if len(text) <= 60 else text[:57] + "..."


def one_line(e):
    """An exception's message on one line (a KeyError's without its quotes)."""
    text = e.args[0] if isinstance(e, KeyError) and e.args else e
    return " ".join(str(text).split())
