"""Wall-clock timers around calls, for the benchmark scripts: :func:`timed` replaces
``owner.name`` by a wrapper that adds each call's wall time to ``spent[label]`` (and one
to ``calls[label]``, where given)."""
import time


def wrapped(f, label, spent, calls=None):
    """``f`` with its wall time added to ``spent[label]`` (and a call to ``calls``)."""

    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            spent[label] += time.perf_counter() - t
            if calls is not None:
                calls[label] += 1

    return wrapper


def timed(owner, name, label, spent, calls=None):
    """Replace ``owner.name`` by :func:`wrapped` of it."""
    setattr(owner, name, wrapped(getattr(owner, name), label, spent, calls))
