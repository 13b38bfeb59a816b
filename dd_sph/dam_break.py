"""The dam-break surge front against Martin & Moyce (1952).

Martin & Moyce's series give the front position x of a collapsing column of width a
and height 2a as Z = x / a against T = t sqrt(2 g / a). ``front_table`` puts the
simulated front on the same axes and interpolates it at the experimental times.
"""
import csv
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import output_error

SERIES = "a_2.25in"


def experiment(series=SERIES):
    """(T, Z) arrays of one series of the bundled Martin & Moyce data."""
    text = resources.files("dd_sph").joinpath("data/dam_break_martin_moyce.csv").read_text()
    rows = [r for r in csv.reader(line for line in text.splitlines() if not line.startswith("#"))]
    data = [(float(t), float(z)) for s, t, z in rows[1:] if s == series]
    return np.array([d[0] for d in data]), np.array([d[1] for d in data])


def front_table(times, fronts, a, g=9.81, series=SERIES):
    """Simulated (T, Z) and, at each experimental T inside the run, (T, Z_exp, Z_sim, error)."""
    T = np.asarray(times) * np.sqrt(2.0 * g / a)
    Z = np.asarray(fronts) / a
    Te, Ze = experiment(series)
    inside = (Te >= T.min()) & (Te <= T.max())
    Zs = np.interp(Te[inside], T, Z)
    return T, Z, np.column_stack([Te[inside], Ze[inside], Zs, Zs / Ze[inside] - 1.0])


def report_front(out, folder, times, fronts, a, g):
    """The front of the run (``times``, ``fronts``) against the experiment: the table
    printed to ``out``, and with a ``folder`` front.csv and front.png there."""
    if out is None and folder is None:
        return
    if folder is not None:
        try:
            table = write_front(folder, times, fronts, a, g)
        except OSError as e:
            raise output_error(Path(folder) / "front.csv, front.png", e) from None
    else:
        table = front_table(times, fronts, a, g)[2]
    if out:
        print("Surge front against Martin & Moyce (1952):  T   Z_exp   Z_sim   error", file=out)
        for T, ze, zs, err in table:
            print(f"{'':44}{T:5.3f} {ze:6.3f} {zs:6.3f} {100 * err:+6.1f}%", file=out)
        if folder is not None:
            print(f"wrote {folder}/front.csv and front.png", file=out)
        out.flush()


def write_front(folder, times, fronts, a, g=9.81):
    """front.csv (t, T, front, Z) and front.png (simulation against the experiment)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    T, Z, cmp_ = front_table(times, fronts, a, g)
    np.savetxt(folder / "front.csv", np.column_stack([times, T, fronts, Z]), delimiter=",",
               header="t,T,front,Z", comments="")
    Te, Ze = experiment()
    fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
    ax.plot(T, Z, "-", label="dd_sph")
    ax.plot(Te, Ze, "o", label=f"Martin & Moyce (1952), {SERIES.replace('a_', 'a = ')}")
    ax.set_xlabel(r"$T = t\,\sqrt{2g/a}$")
    ax.set_ylabel(r"$Z = x/a$")
    ax.set_xlim(0, max(T.max(), 1.0))
    ax.set_ylim(0, max(Z.max(), 1.0) * 1.1)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Dam break: surge front")
    fig.tight_layout()
    fig.savefig(folder / "front.png")
    plt.close(fig)
    return cmp_
