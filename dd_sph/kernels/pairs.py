"""The separation of a pair, shared by every pair loop."""
from numba import njit


@njit(inline="always")
def separation(x, i, j):
    """``x_i - x_j`` as three components and its squared length."""
    dx = x[i, 0] - x[j, 0]
    dy = x[i, 1] - x[j, 1]
    dz = x[i, 2] - x[j, 2]
    return dx, dy, dz, dx * dx + dy * dy + dz * dz
