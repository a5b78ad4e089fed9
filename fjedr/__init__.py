"""fjedr: robust adaptive (FAT) control of voltage-saturated flexible-joint electrically driven robots.

The Python API (:mod:`fjedr.api`): ``load_plant``, ``load_controller``, ``simulate``, ``cosim``,
``build_fmus``, ``analyze``, ``tune``, ``run_campaign``, each taking a model or preset name, a
path, or the object.  They are imported on first use: ``import fjedr`` loads no numpy.
"""
import os as _os

# One BLAS thread.  fjedr's matrices are a few entries wide (threads only cost), and with
# OpenBLAS worker threads alive a process that has loaded PythonFMU FMUs aborted at exit in
# about one run in ten ("corrupted double-linked list" in OpenBLAS's thread shutdown; 6 of 50
# runs of `fjedr reproduce`, 0 of 60 with one thread).  Must be set before numpy is imported;
# a value the user set is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from ._version import __version__  # noqa: E402  (after the BLAS setting, as numpy would be)

__all__ = ["load_plant", "load_controller", "simulate", "cosim", "build_fmus", "analyze", "tune", "run_campaign",
           "__version__"]
_API = frozenset(__all__) - {"__version__"}


def __getattr__(name):
    """The API functions of :mod:`fjedr.api`, imported on first use so that ``import fjedr`` stays light."""
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'fjedr' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _API)
