"""Pure Numba kernels: arrays and scalars in, arrays and a status code out.

No kernel imports mpi4py, sees a Python object or knows about periodicity:
every periodic image a particle needs is a ghost made by :mod:`dd_sph.comm`.
"""
