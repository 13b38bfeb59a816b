"""The halo's row copies (``dd_sph.kernels.rows``) for the field tuples the models forward:
``python benchmarks/row_copies.py [--rows 1000] [--calls 2000]``.

For each tuple of field widths (rho, p: 1 and 1; x, v: 3 and 3; the SPH correction's L:
6; ...) it times, in one process, the gather of ``--rows`` scattered rows into a message
(``gather_rows``), the scatter of a message into consecutive ghost rows
(``scatter_rows``), and the copy and the sum of as many rows within the rank
(``COPY_ROWS``, ``ADD_OWN_ROWS``, serial), and prints the median of 5 rounds of
``--calls`` calls each, in microseconds per call.
"""
import argparse
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import numpy as np  # noqa: E402

from dd_sph.kernels.rows import ADD_OWN_ROWS, COPY_ROWS, gather_rows, scatter_rows  # noqa: E402

TUPLES = ((1,), (1, 1), (3,), (3, 3), (6,), (1, 1, 3), (3, 3, 3))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=1000)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args(argv)
    n, total = args.rows, 30 * args.rows
    rng = np.random.default_rng(1)
    rows = np.sort(rng.choice(total // 2, n, replace=False)).astype(np.int64)
    start, ends, shifts = total // 2, np.array([n // 2, n], dtype=np.int64), np.zeros((2, 3))
    print(f"{n} rows, median of 5 x {args.calls} calls, us per call")
    print(f"{'widths':12s} {'gather':>8s} {'scatter':>8s} {'copy':>8s} {'add':>8s}")
    for widths in TUPLES:
        arrays = tuple(rng.random((total, w)) for w in widths)
        xslot = widths.index(3) if 3 in widths else -1
        out = np.empty((n, sum(widths)))
        calls = (lambda: gather_rows(arrays, rows, rows, out, shifts[0], xslot),
                 lambda: scatter_rows(arrays, start, out),
                 lambda: COPY_ROWS[0](arrays, rows, start, shifts, ends, xslot),
                 lambda: ADD_OWN_ROWS[0](arrays, rows, start, ends))
        times = []
        for call in calls:
            call()  # (compiled)
            times.append(statistics.median(timeit.repeat(call, number=args.calls, repeat=5))
                         / args.calls * 1e6)
        print(f"{str(widths):12s} " + " ".join(f"{t:8.1f}" for t in times))


if __name__ == "__main__":
    main()
