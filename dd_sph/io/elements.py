"""Reading H5MD elements (de Buyl, Colberg & Höfling 2014, H5MD 1.1): an element is a
time-dependent group ``{step, time, value[frame, ...]}`` or a time-independent dataset
``value[...]`` that holds at every frame. h5py only, so that readers need no MPI."""
import h5py


def element_data(group, name):
    """The dataset of the element ``group/name``: its ``value``, or the element itself
    when it is time-independent (indexed by particle, not by frame and particle)."""
    obj = group[name]
    return obj if isinstance(obj, h5py.Dataset) else obj["value"]


def element_frame(group, name, frame):
    """The element ``group/name`` at ``frame`` (a time-independent one at every frame)."""
    obj = group[name]
    return obj[...] if isinstance(obj, h5py.Dataset) else obj["value"][frame]
