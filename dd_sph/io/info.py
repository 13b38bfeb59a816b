"""``dd-sph info FILE.h5``: what a trajectory segment or a checkpoint holds.

A checkpoint is verified as a restart verifies it (checksums, then every value), so
that ``info`` tells whether it can be restarted from; a damaged file of either kind
is described by a one-line :class:`UserError`.
"""
import h5py

from ..errors import UserError
from .checkpoint import H5_ERRORS, load_checkpoint, one_line
from .elements import element_data


def describe(path):
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise UserError(f"{path} does not exist") from None
    except OSError as e:
        raise UserError(f"{path} is not a readable HDF5 file ({one_line(e)})") from None
    try:
        with f:
            kind = _text(dict(f.attrs.items()).get("format"))
            if not (isinstance(kind, str) and kind.startswith("dd_sph checkpoint")):
                return _describe_trajectory(f, path)
    except H5_ERRORS as e:
        raise UserError(f"{path} is damaged, incomplete or not written by dd_sph "
                        f"({one_line(e)})") from None
    return _describe_checkpoint(path)


def _describe_checkpoint(path):
    def fields_of(law):
        from ..models import REGISTRY
        if law not in REGISTRY:
            raise UserError(f"checkpoint {path} holds a system of the unknown law {law!r}")
        return REGISTRY[law].saved_fields()

    a = load_checkpoint(path, fields_of)
    lines = [f"{path}: dd_sph checkpoint of a {a['law']} system (checksums and values verified)",
             f"  step {a['step']}, time {a['time']:.6g}, dt {a['dt']:.6g}, "
             f"{a['natoms']} particles, written on {a['nranks']} "
             f"rank{'s' if a['nranks'] != 1 else ''} as the grid "
             f"{list(a['decomposition']['grid'])}",
             f"  fields: {', '.join(sorted(a['particles']))}",
             "  configuration:", _indent(a["config"])]
    return "\n".join(lines)


def _describe_trajectory(f, path):
    if "h5md" not in f or "particles/all/position" not in f:
        raise UserError(f"{path} is neither an H5MD trajectory nor a dd_sph checkpoint")
    part = f["particles/all"]
    steps = part["position/step"][:]
    times = part["position/time"][:]
    n = part["position/value"].shape[1]
    creator = {k: _text(v) for k, v in f["h5md/creator"].attrs.items()}
    lines = [f"{path}: H5MD {'.'.join(map(str, f['h5md'].attrs['version']))} trajectory by "
             f"{creator['name']} {creator['version']}",
             f"  {len(steps)} frames, {n} particles"
             + (f", steps {steps[0]}..{steps[-1]}, time {times[0]:.6g}..{times[-1]:.6g}"
                if len(steps) else ""),
             "  particle fields: " + ", ".join(
                 f"{k}{_unit(element_data(part, k))}" for k in part if k != "box"),
             "  observables: " + ", ".join(f["observables"]),
             "  configuration:",
             _indent(_text(f["parameters/config"][()]))]
    return "\n".join(lines)


def _unit(ds):
    return f" [{_text(ds.attrs['unit'])}]" if "unit" in ds.attrs else ""


def _text(v):
    """h5py gives fixed-length strings as bytes, variable-length ones as str."""
    return v.decode("utf-8") if isinstance(v, bytes) else v


def _indent(text):
    return "\n".join("    " + line for line in str(text).splitlines())

