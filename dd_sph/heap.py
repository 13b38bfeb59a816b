"""Freed memory handed back to the system at the few moments a job frees a lot.

glibc's allocator serves every array below its mmap threshold from its heap, and that
threshold rises (up to 32 MiB on 64-bit Linux) each time a larger mapped block is freed,
so after the first large free most arrays of a big job come from the heap. Pages freed in
the middle of the heap then stay resident until ``malloc_trim`` returns them (glibc
manual, "Memory Allocation Tunables"; malloc_trim(3)). A job frees much at two moments:
the end of the set-up (the lattice, the ids and every array it was dealt out from) and a
growth of the particle arrays (the old rows); it trims then. Elsewhere (another C
library) :func:`release_freed` does nothing.
"""
import ctypes


def _malloc_trim():
    try:
        return ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None


_TRIM = _malloc_trim()


def release_freed():
    """Return the heap's free pages to the system (glibc's ``malloc_trim(0)``)."""
    if _TRIM is not None:
        _TRIM(0)
