"""MDAnalysis run as a program of its own, from the venv ``.venv-readers`` that
``scripts/setup.sh`` makes for it: MDAnalysis needs scipy, and Numba loads scipy's BLAS
whenever it starts its compiler when scipy is installed (``numba/np/arraymath.py``), a
quarter of a second on every start of dd_sph. So dd_sph's own venv keeps no scipy, and
the trajectory is read here as a user's MDAnalysis reads it, in another process."""
import subprocess
from pathlib import Path

import numpy as np
import pytest

READERS = Path(__file__).resolve().parents[1] / ".venv-readers" / "bin" / "python"

# run by the readers' python: every frame of the H5MD segments into an .npz
MDANALYSIS_FRAMES = """
import sys
import numpy as np
import MDAnalysis as mda
out, n, paths = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
u = mda.Universe.empty(n, trajectory=True)
# (convert_units=False: reduced LJ units declare none, and MDAnalysis knows no metre)
u.load_new(paths if len(paths) > 1 else paths[0], format="H5MD", convert_units=False)
rows = [(ts.data["step"], ts.time, ts.positions.copy(), ts.velocities.copy(),
         ts.dimensions.copy(), ts.data.get("temperature", np.nan)) for ts in u.trajectory]
np.savez(out, **{k: np.array([r[i] for r in rows])
                 for i, k in enumerate(("step", "time", "positions", "velocities",
                                        "dimensions", "temperature"))})
"""


def mdanalysis_frames(paths, natoms, scratch):
    """What MDAnalysis reads from the H5MD ``paths`` (one trajectory, in order) with
    ``natoms`` particles: a dict of per-frame arrays (step, time, positions, velocities,
    dimensions, temperature: NaN where the file has none)."""
    if not READERS.exists():
        pytest.skip(f"no {READERS}: scripts/setup.sh makes .venv-readers with MDAnalysis")
    out = Path(scratch) / "mdanalysis_frames.npz"
    r = subprocess.run([str(READERS), "-c", MDANALYSIS_FRAMES, str(out), str(natoms),
                        *map(str, paths)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    with np.load(out) as f:
        return {k: f[k] for k in f.files}
