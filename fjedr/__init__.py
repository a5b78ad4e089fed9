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

__version__ = "0.1.0"

__all__ = ["load_plant", "load_controller", "simulate", "cosim", "build_fmus", "analyze", "tune", "run_campaign",
           "__version__"]
_API = frozenset(__all__) - {"__version__"}
_MODULE_NAMES = frozenset({"cosim", "tune"})
"""API names that are also submodules (fjedr/cosim.py, fjedr/tune.py)."""


class _FunctionAndModule:
    """``fjedr.cosim`` / ``fjedr.tune``: the API function when called, the submodule of that name otherwise.

    Python binds a submodule to its package's attribute when it is imported, which would
    replace the API function; this object keeps both meanings (``fjedr.tune(...)`` and
    ``from fjedr import tune as T; T.evaluate``).  Attributes are those of the submodule.
    """

    __slots__ = ("_name",)

    def __init__(self, name: str):
        object.__setattr__(self, "_name", name)

    def _module(self):
        import importlib

        return importlib.import_module(f"{__name__}.{self._name}")

    def __call__(self, *args, **kwargs):
        from . import api

        return getattr(api, self._name)(*args, **kwargs)

    def __getattr__(self, attr):
        return getattr(self._module(), attr)

    def __setattr__(self, attr, value):
        setattr(self._module(), attr, value)

    def __delattr__(self, attr):
        delattr(self._module(), attr)

    def __dir__(self):
        return dir(self._module())

    def __repr__(self):
        return f"<fjedr.{self._name}: function fjedr.api.{self._name} and module fjedr.{self._name}>"


class _Package(type(_os)):
    def __setattr__(self, name, value):
        if name in _MODULE_NAMES and isinstance(value, type(_os)):
            value = _FunctionAndModule(name)     # the submodule was imported: keep the callable
        super().__setattr__(name, value)


def __getattr__(name):
    """The API functions of :mod:`fjedr.api`, imported on first use so that ``import fjedr`` stays light."""
    if name in _MODULE_NAMES:
        return _FunctionAndModule(name)
    if name in _API:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module 'fjedr' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _API)


import sys as _sys  # noqa: E402

_sys.modules[__name__].__class__ = _Package
