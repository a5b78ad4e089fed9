"""Packaging (fjedr.core.resources, fjedr.core.extras, pyproject.toml): the wheel ships what a checkout has, and finds it."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fjedr.core import resources
from fjedr.cli import main
from fjedr.core.extras import EXTRAS, MissingExtra, require

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REPO = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def _tracked(folder: str) -> list[str]:
    """Files git tracks under ``folder`` of the repository (paths relative to the repository)."""
    out = subprocess.run(["git", "ls-files", folder], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return [line for line in out.splitlines() if line and (REPO / line).is_file()]


def _shipped_name(repo_path: str) -> str:
    """Where a repository file lands in the wheel: fjedr/... as is, models/ and fmu_src/ under fjedr/."""
    return repo_path if repo_path.startswith("fjedr/") else f"fjedr/{repo_path}"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel pip builds from this checkout (no dependencies)."""
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(out), str(REPO)],
                   check=True, capture_output=True, text=True)
    (whl,) = out.glob("fjedr-*.whl")
    return whl


def test_every_package_folder_is_listed_in_pyproject():
    listed = set(PYPROJECT["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.relative_to(REPO).parent.parts) for p in (REPO / "fjedr").rglob("__init__.py")}
    on_disk |= {"fjedr." + ".".join(p.relative_to(REPO).parts) for p in (REPO / "models").rglob("*")
                if p.is_dir() and p.name != "__pycache__"}
    on_disk |= {"fjedr.models", "fjedr.fmu_src"}
    assert on_disk <= listed, f"add to [tool.setuptools] packages in pyproject.toml: {sorted(on_disk - listed)}"


def test_wheel_holds_the_package_models_and_fmu_sources(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    wanted = [p for p in _tracked("fjedr") + _tracked("models") + _tracked("fmu_src") if "__pycache__" not in p]
    missing = [p for p in wanted if _shipped_name(p) not in names]
    assert not missing, f"not in {wheel.name} (check [tool.setuptools] in pyproject.toml): {missing}"
    assert not [n for n in names if n.startswith(("tests/", "docs/", "build/", "models/", "fmu_src/"))]


def test_installed_wheel_finds_its_files_inside_the_package(wheel, tmp_path):
    """The unpacked wheel on sys.path, run from a folder outside the checkout: lookups stay inside the package."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    work = tmp_path / "work"
    work.mkdir()
    code = ("import fjedr.core.resources as r, fjedr.build.fmu_build as b, fjedr.fmi.cosim as c, fjedr.core.params as p\n"
            "print(r.MODELS_DIR); print(b.FMU_SRC); print(c.DEFAULT_FMU_DIR.resolve()); print(r.checkout_dir())\n"
            "print(p.load_plant('single_link_rig').name, sorted(p.shipped_plant_models()))\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": str(site)}
    # -I would drop PYTHONPATH; -P keeps the working directory off sys.path
    out = subprocess.run([sys.executable, "-P", "-c", code], cwd=work, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    models, fmu_src, fmu_dir, checkout, loaded = out.stdout.splitlines()
    assert Path(models) == site / "fjedr" / "models" and Path(fmu_src) == site / "fjedr" / "fmu_src"
    assert Path(fmu_dir) == work / "build" / "fmu"          # written files go to the working directory
    assert checkout == "None"
    assert loaded.startswith("single_link_rig ") and "arm3" in loaded


def test_checkout_finds_the_repository_folders():
    assert resources.MODELS_DIR == REPO / "models"
    assert resources.shipped_dir("fmu_src") == REPO / "fmu_src"
    assert resources.checkout_dir() == REPO
    with pytest.raises(FileNotFoundError, match="nor next to it"):
        resources.shipped_dir("no_such_folder")


def test_without_other_copies_drops_only_entries_holding_another_copy(tmp_path):
    copy = tmp_path / "resources"
    (copy / "fjedr").mkdir(parents=True)
    (copy / "fjedr" / "__init__.py").write_text("")
    (tmp_path / "plain" / "fjedr").mkdir(parents=True)  # a folder named fjedr that is no package
    paths = [str(copy), str(REPO), str(tmp_path / "plain"), ""]
    kept = resources.without_other_copies(paths, "fjedr", resources.PACKAGE_DIR)
    assert kept == paths[1:]


def test_test_extra_pulls_the_optional_extras():
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert {e for e, _ in EXTRAS.values()} <= set(extras)
    assert any(req.replace(" ", "").startswith("fjedr[") and {"urdf", "campaign"} <= set(
        req.split("[")[1].split("]")[0].split(",")) for req in extras["test"])
    core = " ".join(PYPROJECT["project"]["dependencies"])
    assert "pin" not in core.split() and "dask" not in core    # optional, not core


@pytest.mark.parametrize("module, argv", [
    ("pinocchio", ["simulate", "--plant", "arm3", "--stop-time", "0.1"]),
    ("dask", ["campaign", "--samples", "1", "--stop-time", "1"]),
])
def test_missing_extra_is_one_line_and_exit_2(module, argv, monkeypatch, tmp_path, capsys):
    for name in [m for m in sys.modules if m == module or m.startswith(module + ".")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)        # import of it now raises ModuleNotFoundError
    assert main(argv + ["--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    extra = EXTRAS[module][0]
    assert err.count("\n") == 0 and f"install fjedr[{extra}]" in err, err


def test_require_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pinocchio", None)
    with pytest.raises(MissingExtra, match=r"install fjedr\[urdf\]"):
        require("pinocchio")
    assert require("math").sqrt(4.0) == 2.0


def test_every_test_folder_is_collected():
    """pytest skips folders matching norecursedirs (its default holds "build"): each test folder must be outside it."""
    import fnmatch

    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    root = Path(__file__).resolve().parents[1]
    opts = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    patterns = opts.get("norecursedirs", ["*.egg", ".*", "_darcs", "build", "CVS", "dist", "node_modules", "venv",
                                          "{arch}"])
    folders = {p.parent for p in (root / "tests").rglob("test_*.py")}
    skipped = [str(f.relative_to(root)) for f in folders for part in f.relative_to(root / "tests").parts
               if any(fnmatch.fnmatch(part, pat) for pat in patterns)]
    assert skipped == [], f"pytest would not collect {skipped}"
