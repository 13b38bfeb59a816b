"""Models: a force law with its particles, one file per family, each a :class:`Model`
(``base.py`` states the interface). ``register`` adds one at run time: the engine,
the writers and the checkpoint need nothing else."""
from .base import Model
from .granular import Granular
from .lj import LJ
from .pair_law import PairLaw
from .sph import SPH
from .table import Table

REGISTRY = {}


def register(cls):
    """Make the model class ``cls`` the one of jobs with a ``[cls.name]`` table."""
    if not (isinstance(cls, type) and issubclass(cls, Model)) or not cls.name:
        raise TypeError(f"{cls!r} is not a Model subclass with a name")
    REGISTRY[cls.name] = cls
    return cls


for _cls in (LJ, Table, PairLaw, SPH, Granular):
    register(_cls)


def make_model(cfg):
    return REGISTRY[cfg.law](cfg)
