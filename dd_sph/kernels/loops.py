"""Loops over the locals that every step makes, compiled twice: on the calling thread
and on Numba's threads.

The integrator's halves and the step's scan touch each particle once, a few ns each.
Starting Numba's threads costs about 2 us a call even with one thread, and over 10 us
with two (measured on 2 cores; more with more threads): as much as such a loop takes
over the 1 674 grains of the granular column (3 to 7 us), and what a second thread
saves on some 5 000 rows. Below ``THREADED_ROWS`` rows the serial kernel runs; the two
do the same arithmetic on every row, so the choice changes no result (the reductions
among them are maxima and minima, which do not depend on the order).
"""
import types

from numba import njit

THREADED_ROWS = 20_000


def serial_and_threaded(py_func):
    """``(serial, threaded)``: the loop ``py_func`` (over ``prange``) compiled to run on
    this thread and on Numba's threads, each cached under its own name (Numba's cache
    tells functions apart by name and code, not by their compile options)."""
    out = []
    for parallel, suffix in ((False, "serial"), (True, "threaded")):
        fn = types.FunctionType(py_func.__code__, py_func.__globals__, py_func.__name__,
                                py_func.__defaults__, py_func.__closure__)
        fn.__qualname__ = f"{py_func.__qualname__}_{suffix}"
        fn.__doc__ = py_func.__doc__
        out.append(njit(parallel=parallel, cache=True, error_model="numpy")(fn))
    return tuple(out)


def pick(kernels, n):
    """The kernel of ``kernels`` (:func:`serial_and_threaded`) for a loop over ``n`` rows."""
    return kernels[1] if n >= THREADED_ROWS else kernels[0]
