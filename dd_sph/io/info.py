"""``dd-sph info FILE.h5``: what a trajectory segment or a checkpoint holds."""
import h5py

from ..errors import UserError
from .checkpoint import FORMAT, _text


def describe(path):
    try:
        return _describe(path)
    except (KeyError, ValueError) as e:
        raise UserError(f"{path} is incomplete or not written by dd_sph (missing {e})") from None


def _describe(path):
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise UserError(f"{path} does not exist") from None
    except OSError as e:
        raise UserError(f"{path} is not a readable HDF5 file ({e})") from None
    with f:
        if _text(f.attrs.get("format")) == FORMAT:
            a = {k: _text(v) for k, v in f.attrs.items()}
            a.update({k: _text(f[f"text/{k}"][()]) for k in f["text"]})
            lines = [f"{path}: dd_sph checkpoint of a {a['law']} system",
                     f"  step {a['step']}, time {a['time']:.6g}, dt {a['dt']:.6g}, "
                     f"{a['natoms']} particles, written on {a['nranks']} ranks",
                     f"  fields: {', '.join(sorted(f['particles']))}",
                     "  configuration:", _indent(a["config"])]
            return "\n".join(lines)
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
                     f"{k}{_unit(part[k]['value'])}" for k in part if k != "box"),
                 "  observables: " + ", ".join(f["observables"]),
                 "  configuration:",
                 _indent(f["parameters/config"][()].decode() if isinstance(
                     f["parameters/config"][()], bytes) else f["parameters/config"][()])]
        return "\n".join(lines)


def _unit(ds):
    return f" [{_text(ds.attrs['unit'])}]" if "unit" in ds.attrs else ""


def _indent(text):
    return "\n".join("    " + line for line in str(text).splitlines())
