"""Where fjedr finds the files it ships: the one place for every path lookup.

The repository keeps ``models/`` (plant TOML and URDF files, controller presets,
``ssp/``, ``tuning/`` and any later subfolder) and ``fmu_src/`` (the FMU wrapper
sources) next to the package ``fjedr/``.  The wheel maps them into the package as
``fjedr/models`` and ``fjedr/fmu_src`` (``[tool.setuptools.package-dir]`` in
pyproject.toml).  :func:`shipped_dir` looks inside the installed package first,
through :mod:`importlib.resources`, and falls back to the folder next to the
package: a plain checkout, an editable install, and the copy of ``fjedr/`` and
``models/`` that every FMU carries in its resources folder.

Folders that fjedr *writes* (``build/fmu``, ``out/``) are relative to the working
directory, never inside the installed package.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["shipped_dir", "PACKAGE_DIR", "MODELS_DIR", "checkout_dir", "without_other_copies"]

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The directory of the imported ``fjedr`` package."""


def shipped_dir(name: str) -> Path:
    """The shipped folder ``name`` (``"models"``, or ``"fmu_src"`` for the FMU build).

    Inside the installed package (``fjedr/<name>``, a wheel) if it is there, else
    next to the package (checkout, editable install, FMU resources).  Raises
    ``FileNotFoundError`` naming both places when neither exists.
    """
    inside = resources.files("fjedr") / name
    if inside.is_dir():
        return Path(str(inside))
    beside = PACKAGE_DIR.parent / name
    if beside.is_dir():
        return beside
    raise FileNotFoundError(f"fjedr's {name}/ folder is neither in the package ({inside}) nor next to it "
                            f"({beside}): reinstall fjedr")


def checkout_dir() -> Path | None:
    """The repository root if fjedr runs from a checkout (pyproject.toml next to the package), else None."""
    root = PACKAGE_DIR.parent
    return root if (root / "pyproject.toml").is_file() and (root / "fjedr").resolve() == PACKAGE_DIR else None


def without_other_copies(paths, package: str, own: Path) -> list[str]:
    """``paths`` (``sys.path`` entries) without those that hold a copy of ``package`` other than ``own``.

    A pythonfmu FMU instantiated in this process (fmpy, libcosim, an FMU check) puts its extracted
    resources folder, which bundles copies of fjedr and pythonfmu, at the front of ``sys.path``;
    what imports ``package`` afterwards (a spawned worker, an FMU build) must not take that copy.
    """
    def other_copy(entry: str) -> bool:
        pkg = Path(entry or ".") / package
        return (pkg / "__init__.py").is_file() and pkg.resolve() != own

    return [p for p in paths if not other_copy(p)]


MODELS_DIR = shipped_dir("models")
"""Plant models and controller presets (TOML, URDF; ``ssp/``, ``tuning/``, ... subfolders)."""
