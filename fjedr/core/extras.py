"""Optional dependencies (pip extras) and the one-line error when one is missing.

``pip install fjedr`` gives simulation, FMUs, co-simulation and the linear analysis;
``fjedr[urdf]`` adds Pinocchio for the URDF arms, ``fjedr[campaign]`` adds dask for
campaigns.  The command line turns a missing extra into one line and exit 2
(:func:`fjedr.cli.main`); the Python API raises :class:`MissingExtra`.
"""
from __future__ import annotations

import importlib

from ..errors import InputError

__all__ = ["EXTRAS", "MissingExtra", "missing_extra_message", "require"]

EXTRAS = {
    "pinocchio": ("urdf", "URDF arms (rigid-body terms from Pinocchio)"),
    "dask": ("campaign", "campaigns on dask.distributed"),
    "distributed": ("campaign", "campaigns on dask.distributed"),
}
"""Top-level module -> (pip extra, what needs it)."""


class MissingExtra(InputError, ModuleNotFoundError):
    """An optional dependency of fjedr is not installed; the message names the extra to install."""


def missing_extra_message(exc: ModuleNotFoundError) -> str | None:
    """The one-line "install fjedr[...]" message for a missing optional module, None for any other module."""
    top = (exc.name or "").split(".")[0]
    if top not in EXTRAS:
        return None
    extra, what = EXTRAS[top]
    return f"{what} need the module {top!r}: install fjedr[{extra}] (pip install 'fjedr[{extra}]')"


def require(module: str):
    """Import ``module``, an optional dependency listed in :data:`EXTRAS`, or raise :class:`MissingExtra`."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        msg = missing_extra_message(exc)
        if msg is None:
            raise
        raise MissingExtra(msg, name=exc.name) from None
