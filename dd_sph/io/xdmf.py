"""XDMF 3 sidecar that lets ParaView open the H5MD segments as one time series.

Each frame is a Polyvertex grid whose geometry and attributes are hyperslabs
(frame k) of the segments' ``/particles/all/<name>/value`` datasets; a time-independent
element (id, species, mass) is its dataset ``/particles/all/<name>`` whole.
"""
from pathlib import Path

import h5py

from .folder import write_text
from .h5md import segment_name


def write_xdmf(folder, nsegments, out_name="trajectory.xmf"):
    """Index every frame of segments 0 .. nsegments - 1 (rank 0, after a segment or frame)."""
    folder = Path(folder)
    grids = []
    for k in range(nsegments):
        path = folder / segment_name(k)
        try:
            f = h5py.File(path, "r")
        except OSError:
            continue  # a segment damaged by a crash: its frames come again from the restart
        with f:
            grids += _grids(f, path.name)
    text = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>",
            '<Grid Name="trajectory" GridType="Collection" CollectionType="Temporal">',
            *grids, "</Grid>", "</Domain>", "</Xdmf>", ""]
    write_text(folder / out_name, "\n".join(text))


def _grids(f, fname):
    part = f["particles/all"]
    if "position" not in part:
        return []
    nframes, n, _ = part["position/value"].shape
    times = part["position/time"][:]
    steps = part["position/step"][:]
    out = []
    for k in range(nframes):
        items = [f'<Grid Name="step {steps[k]}" GridType="Uniform">',
                 f'<Time Value="{float(times[k])!r}"/>',
                 f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>',
                 '<Geometry GeometryType="XYZ">', _slab(fname, "position", k, nframes, n, 3, 8),
                 "</Geometry>"]
        for name in part:
            if name in ("box", "position"):
                continue
            fixed = isinstance(part[name], h5py.Dataset)
            ds = part[name] if fixed else part[name]["value"]
            width = ds.shape[-1] if ds.ndim == (2 if fixed else 3) else 1
            kind = "Vector" if width == 3 else "Scalar"
            num = "Int" if ds.dtype.kind == "i" else "Float"
            item = (_whole(fname, name, n, width, ds.dtype.itemsize, num) if fixed
                    else _slab(fname, name, k, nframes, n, width, ds.dtype.itemsize, num))
            items += [f'<Attribute Name="{name}" AttributeType="{kind}" Center="Node">',
                      item, "</Attribute>"]
        items.append("</Grid>")
        out.append("\n".join(items))
    return out


def _whole(fname, name, n, width, size, num):
    dims = f"{n} {width}" if width > 1 else f"{n}"
    return (f'<DataItem Dimensions="{dims}" NumberType="{num}" Precision="{size}" Format="HDF">'
            f"{fname}:/particles/all/{name}</DataItem>")


def _slab(fname, name, k, nframes, n, width, size, num="Float"):
    dims = f"{n} {width}" if width > 1 else f"{n}"
    sel = f"1 {n} {width}" if width > 1 else f"1 {n}"
    full = f"{nframes} {n} {width}" if width > 1 else f"{nframes} {n}"
    rank = 3 if width > 1 else 2
    start = " ".join([str(k)] + ["0"] * (rank - 1))
    stride = " ".join(["1"] * rank)
    count = sel
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 {rank}" Format="XML">{start} {stride} {count}</DataItem>'
            f'<DataItem Dimensions="{full}" NumberType="{num}" Precision="{size}" Format="HDF">'
            f"{fname}:/particles/all/{name}/value</DataItem></DataItem>")
