"""The last rank crashes in native code (a read of address 0) once dd_sph is imported; the
others wait for it in a barrier."""
import ctypes

from dd_sph.comm import MPI

world = MPI.COMM_WORLD
if world.rank == world.size - 1:
    ctypes.string_at(0)
world.Barrier()
