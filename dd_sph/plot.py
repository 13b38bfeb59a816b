"""``dd-sph plot PATH``: pictures of a trajectory, drawn with Matplotlib's Agg backend.

``PATH`` is a trajectory segment (``trajectory.NNNN.h5``) or an output folder, whose
segments are then read in order. Into ``--out`` (default ``<folder>/plots``) go:

* ``snapshot_<step>.png`` for the chosen frames: the particles coloured by speed,
  density, pressure, owning rank or species, with the box drawn; SPH walls are grey,
  closed faces of a granular box are thick lines. The picture plane holds the two
  longest box edges (gravity pointing down); a box deeper than a third of its picture's
  smaller edge is cut to a slice a tenth of its depth thick about its middle, a thinner
  (quasi-2D) one is shown whole;
* ``observables.png``: every observable against time;
* ``front.png`` and ``front.csv`` for a dam break (``dam_break.column_width > 0``):
  the surge front against Martin & Moyce (1952);
* with ``--movie``, ``movie.mp4`` when Matplotlib finds ffmpeg, else ``movie.gif``.
"""
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np

from .errors import UserError
from .io.elements import element_data, element_frame

COLORS = ("speed", "density", "pressure", "rank", "species")
SNAPSHOT_PX = (1000, 600)
SERIES_PX = (1000, 750)
DPI = 100


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _text(v):
    """A string attribute or dataset as str (fixed-length ones arrive as UTF-8 bytes)."""
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


class Trajectory:
    """The frames of one or more segments, read lazily: ``frame(k)`` gives a dict of
    arrays; ``steps``, ``times``; the box; the job's configuration."""

    def __init__(self, path):
        path = Path(path)
        if path.is_dir():
            self.files = sorted(path.glob("trajectory.*.h5"))
            self.folder = path
        elif path.exists():
            self.files, self.folder = [path], path.parent
        else:
            raise UserError(f"{path} does not exist: give a trajectory.NNNN.h5 or an output folder")
        if not self.files:
            raise UserError(f"{path} holds no trajectory.NNNN.h5 segments")
        self.index, steps, times, readable = [], [], [], []
        for name in self.files:
            try:
                with h5py.File(name, "r") as f:
                    pos = f["particles/all/position"]
                    s, t = pos["step"][:], pos["time"][:]
                    if not steps:
                        self._read_header(f)
            except (OSError, RuntimeError, KeyError, ValueError, tomllib.TOMLDecodeError) as e:
                if len(self.files) == 1:
                    raise UserError(f"{name} is not a readable dd_sph trajectory ({e})") from None
                print(f"WARNING: skipped {name}: not a readable dd_sph trajectory ({e})",
                      file=sys.stderr, flush=True)
                continue
            readable.append(name)
            for k in range(len(s)):
                self.index.append((name, k))
            steps += s.tolist()
            times += t.tolist()
        self.files = readable
        if not steps:
            raise UserError(f"{path} holds no frames")
        self.series_units = {}
        self.steps, self.times = np.array(steps), np.array(times)

    def _read_header(self, f):
        box = f["particles/all/box"]
        self.lo = box["offset/value"][0]
        self.edges = box["edges/value"][0]
        self.periodic = [_text(b) == "periodic" for b in box.attrs["boundary"]]
        self.config = tomllib.loads(_text(f["parameters/config"][()]))
        part = f["particles/all"]
        self.fields = [k for k in part if k != "box"]
        self.natoms = part["position/value"].shape[1]
        self.units = {k: _text(element_data(part, k).attrs["unit"]) for k in self.fields
                      if "unit" in element_data(part, k).attrs}
        self.position_unit = self.units.get("position")

    @property
    def spacing(self):
        """Mean particle spacing, (V / N)^(1/3)."""
        return float((np.prod(self.edges) / max(self.natoms, 1)) ** (1.0 / 3.0))

    @property
    def law(self):
        """The name of the model whose table the configuration gives ("lj" by default)."""
        from .models import REGISTRY
        return next((k for k in REGISTRY if k in self.config), "lj")

    @property
    def model(self):
        """The class of its model (the base class' drawing defaults for an unknown one)."""
        from .models import REGISTRY, Model
        return REGISTRY.get(self.law, Model)

    @property
    def gravity(self):
        g = self.config.get(self.law, {}).get("gravity")
        return np.asarray(g if g is not None else (0.0, 0.0, 0.0), dtype=np.float64)

    def frame(self, k):
        name, j = self.index[k]
        with h5py.File(name, "r") as f:
            part = f["particles/all"]
            return {n: element_frame(part, n, j) for n in self.fields}

    def observables(self):
        """name -> (time, value) over all segments (a step seen twice keeps its last row)."""
        rows = {}  # name -> {step: (time, value)}
        for name in self.files:
            with h5py.File(name, "r") as f:
                for key, g in f.get("observables", {}).items():
                    for k, ds in (("time", g["time"]), (key, g["value"])):
                        if "unit" in ds.attrs:
                            self.series_units[k] = _text(ds.attrs["unit"])
                    seen = rows.setdefault(key, {})
                    for step, time, value in zip(g["step"][:], g["time"][:], g["value"][:]):
                        seen[int(step)] = (float(time), float(value))
        return {key: tuple(np.array(c) for c in zip(*(seen[s] for s in sorted(seen))))
                for key, seen in rows.items() if seen}


def plane_axes(traj):
    """(horizontal, vertical, depth) axes: the picture holds the two longest edges, the
    vertical one against gravity when gravity lies in the picture."""
    order = list(np.argsort(-traj.edges, kind="stable"))
    a, b, depth = sorted(order[:2]) + [order[2]]
    g = np.abs(traj.gravity)
    if g[a] > g[b]:
        a, b = b, a
    return int(a), int(b), int(depth)


def _values(data, color):
    if color == "speed":
        return np.linalg.norm(data["velocity"], axis=1)
    if color not in data:
        raise UserError(f"--color {color}: this trajectory has no {color} "
                        f"(it holds {', '.join(sorted(data))})")
    return data[color].astype(np.float64)


def _color_limits(traj, frames, color):
    """One colour scale over the frames (walls left out), read one frame at a time."""
    lo, hi = np.inf, -np.inf
    for k in frames:
        data = traj.frame(k)
        vals = _values(data, color)[~_walls(traj, data)]
        if len(vals):
            lo, hi = min(lo, float(vals.min())), max(hi, float(vals.max()))
    return (lo, hi) if lo <= hi else (0.0, 1.0)


def snapshots(traj, frames, color, out):
    """One PNG per frame; returns the paths."""
    plt = _pyplot()
    h, v, depth = plane_axes(traj)
    limits = _color_limits(traj, frames, color)
    paths = []
    for k in frames:
        data = traj.frame(k)
        fig, ax = _figure(plt, SNAPSHOT_PX)
        _draw_frame(ax, traj, data, _walls(traj, data), color, limits, (h, v, depth), fig)
        ax.set_title(f"{_title(traj)}: step {traj.steps[k]}, t = {traj.times[k]:.4g}"
                     f"{_slice_note(traj, depth)}")
        path = Path(out) / f"snapshot_{int(traj.steps[k]):09d}.png"
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        paths.append(path)
    return paths


def _figure(plt, px):
    """A snapshot's figure: the picture centred in a fixed frame, the colour bar right."""
    fig = plt.figure(figsize=(px[0] / DPI, px[1] / DPI), dpi=DPI)
    ax = fig.add_axes((0.08, 0.1, 0.76, 0.8))
    ax.set_anchor("C")
    return fig, ax


def _title(traj):
    return traj.model.title or traj.law


def _walls(traj, data):
    """The model's wall particles (its ``wall_species``): drawn grey, not coloured."""
    species = traj.model.wall_species
    if species is not None and "species" in data:
        return data["species"] == species
    return np.zeros(len(data["position"]), dtype=bool)


def _thin(traj, depth):
    """A box at most a third as deep as its picture is wide or high: shown whole."""
    return traj.edges[depth] <= min(traj.edges[d] for d in range(3) if d != depth) / 3.0


def _half_slice(traj, depth):
    """Half the slice's thickness: a twentieth of the depth, and at least the mean
    particle spacing, so that a lattice plane always falls inside."""
    return max(0.05 * traj.edges[depth], traj.spacing)


def _slice(traj, depth):
    """``(middle, half thickness)`` of the slice drawn along ``depth``; None for a thin
    box, which is drawn whole."""
    if _thin(traj, depth):
        return None
    return traj.lo[depth] + 0.5 * traj.edges[depth], _half_slice(traj, depth)


def _in_slice(traj, x, depth):
    """Particles drawn: all in a thin box, else a slice about the middle of the depth."""
    cut = _slice(traj, depth)
    if cut is None:
        return np.ones(len(x), dtype=bool)
    return np.abs(x[:, depth] - cut[0]) <= cut[1]


def _slice_note(traj, depth):
    cut = _slice(traj, depth)
    return "" if cut is None else f" (slice {'xyz'[depth]} = {cut[0]:.3g} ± {cut[1]:.3g})"


def _sizes(traj, data, per_unit):
    """Marker areas (points^2): a grain's diameter, else the mean particle spacing."""
    if "radius" in data:
        return (2.0 * data["radius"] * per_unit) ** 2
    return np.full(len(data["position"]), (traj.spacing * per_unit) ** 2)


def _draw_frame(ax, traj, data, wall, color, limits, axes, fig):
    h, v, depth = axes
    x = data["position"]
    show = _in_slice(traj, x, depth)
    pad = 0.06 * max(traj.edges[h], traj.edges[v])
    ax.set_xlim(traj.lo[h] - pad, traj.lo[h] + traj.edges[h] + pad)
    ax.set_ylim(traj.lo[v] - pad, traj.lo[v] + traj.edges[v] + pad)
    ax.set_aspect("equal")
    unit = f" ({traj.position_unit})" if traj.position_unit else ""
    ax.set_xlabel("xyz"[h] + unit)
    ax.set_ylabel("xyz"[v] + unit)
    fig.canvas.draw()  # the axes' size in points sets the marker size in data units
    per_unit = ax.get_window_extent().width * 72.0 / DPI / np.diff(ax.get_xlim())[0]
    size = _sizes(traj, data, per_unit)
    w = show & wall
    if w.any():
        ax.scatter(x[w, h], x[w, v], s=size[w], c="0.7", marker="s", linewidths=0)
    m = show & ~wall
    vals = _values(data, color)[m]
    cmap, (vmin, vmax), ticks = "viridis", limits, None
    if color in ("rank", "species"):  # one colour per value 0 .. n - 1
        from matplotlib import colormaps
        from matplotlib.colors import ListedColormap

        n = int(round(limits[1])) + 1
        tab = colormaps["tab10"].colors
        cmap = ListedColormap([tab[k % len(tab)] for k in range(n)])
        vmin, vmax, ticks = -0.5, n - 0.5, range(n)
    sc = ax.scatter(x[m, h], x[m, v], s=size[m], c=vals, cmap=cmap, vmin=vmin, vmax=vmax,
                    linewidths=0)
    unit = {"speed": traj.units.get("velocity"), "density": traj.units.get("density"),
            "pressure": traj.units.get("pressure")}.get(color)
    fig.colorbar(sc, cax=fig.add_axes((0.88, 0.15, 0.02, 0.7)), ticks=ticks,
                 label=color + (f" ({unit})" if unit else ""))
    _draw_box(ax, traj, h, v)
    return sc, per_unit


def _draw_box(ax, traj, h, v):
    """The box outline; closed (non-periodic) faces of a granular box are walls."""
    x0, y0 = traj.lo[h], traj.lo[v]
    x1, y1 = x0 + traj.edges[h], y0 + traj.edges[v]
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="0.4", lw=0.8, ls="--")
    if traj.model.face_walls:
        for d, (a, b) in ((h, ((x0, x0), (x1, x1))), (v, ((y0, y0), (y1, y1)))):
            if traj.periodic[d]:
                continue
            for face in (a, b):
                if d == h:
                    ax.plot(face, (y0, y1), color="k", lw=3)
                else:
                    ax.plot((x0, x1), face, color="k", lw=3)


def observables_plot(traj, series, out):
    """observables.png from ``series`` (:meth:`Trajectory.observables`); None without any."""
    plt = _pyplot()
    if not series:
        return None
    names = sorted(series)
    cols = 2 if len(names) > 1 else 1
    rows = (len(names) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(SERIES_PX[0] / DPI, SERIES_PX[1] / DPI),
                             dpi=DPI, layout="constrained", squeeze=False)
    for ax, name in zip(axes.flat, names):
        t, val = series[name]
        ax.plot(t, val, "-", lw=1.2)
        unit = traj.series_units.get(name)
        ax.set_title(name.replace("_", " ") + (f" ({unit})" if unit else ""), fontsize=10)
        time_unit = traj.series_units.get("time")
        ax.set_xlabel("time" + (f" ({time_unit})" if time_unit else ""))
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    path = Path(out) / "observables.png"
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def front_plot(traj, series, out):
    """front.png / front.csv of a dam break from ``series`` (None for other jobs)."""
    # (the key's place in the files of earlier versions: output.front_column_width)
    a = (traj.config.get("dam_break", {}).get("column_width")
         or traj.config.get("output", {}).get("front_column_width", 0.0))
    if not a or "surge_front" not in series:
        return None
    from .dam_break import write_front

    t, x = series["surge_front"]
    write_front(out, t, x, a, float(np.linalg.norm(traj.gravity)) or 9.81)
    return Path(out) / "front.png"


def movie(traj, frames, color, out):
    """An animation of ``frames``: MP4 when Matplotlib finds ffmpeg, else a GIF."""
    plt = _pyplot()
    from matplotlib import animation

    h, v, depth = plane_axes(traj)
    limits = _color_limits(traj, frames, color)
    first = traj.frame(frames[0])
    fig, ax = _figure(plt, SNAPSHOT_PX)
    ax.set_title(f"{_title(traj)}{_slice_note(traj, depth)}")
    sc, per_unit = _draw_frame(ax, traj, first, _walls(traj, first), color, limits,
                               (h, v, depth), fig)
    label = ax.text(0.01, 0.98, "", transform=ax.transAxes, va="top")

    def update(i):
        data = traj.frame(frames[i])
        x = data["position"]
        m = _in_slice(traj, x, depth) & ~_walls(traj, data)
        sc.set_offsets(np.column_stack([x[m, h], x[m, v]]))
        sc.set_sizes(_sizes(traj, data, per_unit)[m])
        sc.set_array(_values(data, color)[m])
        label.set_text(f"step {traj.steps[frames[i]]}, t = {traj.times[frames[i]]:.4g}")
        return sc, label

    anim = animation.FuncAnimation(fig, update, frames=len(frames), blit=False)
    if animation.writers.is_available("ffmpeg"):
        path, writer = Path(out) / "movie.mp4", animation.FFMpegWriter(fps=10)
    else:
        path, writer = Path(out) / "movie.gif", animation.PillowWriter(fps=10)
    anim.save(path, writer=writer, dpi=DPI)
    plt.close(fig)
    return path


def chosen_frames(n, given):
    """Frame indices: the given ones (negative count from the end), else four spread
    from the first to the last."""
    if given:
        out = []
        for k in given:
            if not -n <= k < n:
                raise UserError(f"--frames {k}: the trajectory has {n} frames (0 .. {n - 1})")
            out.append(k % n)
        return out
    return sorted(set(np.linspace(0, n - 1, min(n, 4)).round().astype(int).tolist()))


def plot(path, frames=None, color="speed", out=None, make_movie=False):
    """Every picture of ``path`` into ``out``; returns the paths written."""
    traj = Trajectory(path)
    out = Path(out) if out is not None else traj.folder / "plots"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {out} cannot be used: {e}") from None
    picked = chosen_frames(len(traj.steps), frames)
    written = snapshots(traj, picked, color, out)
    series = traj.observables()  # every segment read once, for both plots
    for extra in (observables_plot(traj, series, out), front_plot(traj, series, out)):
        if extra is not None:
            written.append(extra)
    if make_movie:
        written.append(movie(traj, list(range(len(traj.steps))), color, out))
    return written
