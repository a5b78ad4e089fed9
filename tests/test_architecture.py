"""The layers of fjedr hold: no import cycle, no upward import, no internal import hidden in a function.

Two independent checks.  ``lint-imports`` runs the import-linter contracts of pyproject.toml
(layers, acyclic siblings).  The walk below reads every module's AST itself, counting the
imports inside functions too, and fails on

* a cycle between fjedr modules (importing ``a.b.c`` also runs the package ``a.b``);
* an import of a higher layer (the order of ``[tool.importlinter]``'s layers contract);
* an import of fjedr inside a function (those are for heavy or optional third-party
  packages only), except the lazy API of ``fjedr/__init__`` (``import fjedr`` loads no numpy);
* a private name (``_x``) imported from another module.

The last tests build small packages with one added violation and check that both
checks report it.
"""
from __future__ import annotations

import ast
import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
LAZY_FACADE = {("fjedr", "fjedr.api")}
"""(importer, imported) pairs allowed inside a function: the package's lazy API."""


@dataclasses.dataclass(frozen=True)
class Import:
    importer: str
    imported: str
    name: str | None
    in_function: bool
    line: int


def modules_of(package_dir: Path) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package) for every .py file below ``package_dir``."""
    out = {}
    for p in sorted(package_dir.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        parts = list(p.relative_to(package_dir.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return out


def imports_of(package_dir: Path) -> list[Import]:
    """Every import of the package by its own modules, at module level or inside functions."""
    root = package_dir.name
    mods = modules_of(package_dir)
    found = []
    for mod, (path, is_pkg) in mods.items():
        def targets(node):
            if isinstance(node, ast.Import):
                return [(a.name, None) for a in node.names if a.name.split(".")[0] == root]
            base = mod.split(".") if is_pkg else mod.split(".")[:-1]
            if node.level:
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != root:
                return []
            return [(f"{target}.{a.name}", None) if f"{target}.{a.name}" in mods else (target, a.name)
                    for a in node.names]

        def walk(node, in_function):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    for target, name in targets(child):
                        while target not in mods and "." in target:
                            target = target.rsplit(".", 1)[0]
                        found.append(Import(mod, target, name, in_function, child.lineno))
                walk(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

        walk(ast.parse(path.read_text(encoding="utf-8"), str(path)), False)
    return found


def module_graph(imports: list[Import]) -> dict[str, set[str]]:
    """importer -> modules it runs: the imported module and its packages not already being imported."""
    graph: dict[str, set[str]] = {}
    for imp in imports:
        parts = imp.imported.split(".")
        for k in range(2, len(parts) + 1):
            target = ".".join(parts[:k])
            if not (imp.importer == target or imp.importer.startswith(target + ".")) and target != imp.importer:
                graph.setdefault(imp.importer, set()).add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def layer_order(pyproject: Path) -> dict[str, int]:
    """Top-level module of the package -> its layer (0 = bottom), from the import-linter layers contract."""
    config = tomllib.loads(pyproject.read_text(encoding="utf-8"))["tool"]["importlinter"]
    (layers,) = [c["layers"] for c in config["contracts"] if c["type"] == "layers"]
    return {name.strip(): level for level, entry in enumerate(reversed(layers)) for name in entry.split("|")}


def violations(package_dir: Path, layers: dict[str, int]) -> list[str]:
    """Every breach of the rules of the module docstring, one line each (empty: the package is clean)."""
    root = package_dir.name
    imports = imports_of(package_dir)
    found = [f"import cycle: {' <-> '.join(c)}" for c in cycles(module_graph(imports))]

    def layer(module: str) -> int | None:
        parts = module.split(".")
        return layers.get(parts[1]) if len(parts) > 1 else None

    for imp in imports:
        where = f"{imp.importer} line {imp.line}"
        lo, hi = layer(imp.importer), layer(imp.imported)
        if lo is not None and hi is not None and hi > lo:
            found.append(f"upward import: {where} imports {imp.imported} (layer {hi} above {lo})")
        if imp.in_function and (imp.importer, imp.imported) not in LAZY_FACADE:
            found.append(f"import inside a function: {where} imports {imp.imported}")
        if imp.name and imp.name.startswith("_") and not imp.name.startswith("__") and imp.imported != imp.importer:
            found.append(f"private name: {where} imports {imp.imported}.{imp.name}")
        if len(imp.importer.split(".")) > 1 and layer(imp.importer) is None:
            found.append(f"module outside every layer: {imp.importer} (add it to the layers contract)")
    assert all(m.split(".")[0] == root for m in modules_of(package_dir))
    return sorted(set(found))


def lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("lint-imports")
    if not exe.exists():
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    return subprocess.run([str(exe), "--config", str(cwd / "pyproject.toml"), "--no-cache"], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


# --------------------------------------------------------------------------- the package as it is
def test_import_linter_contracts_hold():
    proc = lint_imports(ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "0 broken" in proc.stdout


def test_no_cycle_no_upward_import_no_function_level_import_no_private_name():
    assert violations(ROOT / "fjedr", layer_order(ROOT / "pyproject.toml")) == []


def test_every_top_level_module_is_in_a_layer():
    layers = layer_order(ROOT / "pyproject.toml")
    top = {m.split(".")[1] for m in modules_of(ROOT / "fjedr") if m.count(".") >= 1}
    assert top == set(layers), (top - set(layers), set(layers) - top)


# --------------------------------------------------------------------------- the checks can fail
LAYERS = {"errors": 0, "core": 1, "api": 2}


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        p = tmp_path / "fjedr" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path / "fjedr"


CLEAN = {"__init__.py": "", "errors.py": "class E(Exception): pass\n",
         "core/__init__.py": "", "core/a.py": "from ..errors import E\n\n\ndef f():\n    import json\n    return E, json\n",
         "api.py": "from .core.a import f\n"}


def test_a_clean_synthetic_package_passes(tmp_path):
    assert violations(_package(tmp_path, CLEAN), LAYERS) == []


def test_an_upward_import_inside_a_function_is_reported(tmp_path):
    pkg = _package(tmp_path, {**CLEAN, "core/a.py": CLEAN["core/a.py"] + "\n\ndef g():\n    from ..api import f\n"})
    found = violations(pkg, LAYERS)
    assert any(v.startswith("upward import: fjedr.core.a line 10 imports fjedr.api") for v in found), found
    assert any(v.startswith("import inside a function: fjedr.core.a line 10") for v in found), found
    assert "import cycle: fjedr.api <-> fjedr.core.a" in found, found


def test_a_cycle_through_a_package_init_is_reported(tmp_path):
    pkg = _package(tmp_path, {**CLEAN, "core/__init__.py": "from .a import f\n",
                              "core/b.py": "from . import a\n", "errors.py": "from .core import b\n"})
    found = violations(pkg, LAYERS)
    assert any(v.startswith("import cycle:") and "fjedr.errors" in v for v in found), found


def test_a_private_name_across_modules_is_reported(tmp_path):
    pkg = _package(tmp_path, {**CLEAN, "errors.py": "_HIDDEN = 1\n", "core/a.py": "from ..errors import _HIDDEN\n"})
    assert violations(pkg, LAYERS) == ["private name: fjedr.core.a line 1 imports fjedr.errors._HIDDEN"]


def test_lint_imports_fails_on_an_upward_import_added_inside_a_function(tmp_path):
    shutil.copytree(ROOT / "fjedr", tmp_path / "fjedr", ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "fjedr" / "core" / "basis.py"
    target.write_text(target.read_text() + "\n\ndef _upward():\n    from ..analysis import analyze\n\n    return analyze\n")
    proc = lint_imports(tmp_path)
    assert proc.returncode != 0, proc.stdout[-2000:]
    assert "fjedr.core is not allowed to import fjedr.analysis" in proc.stdout, proc.stdout[-2000:]
    assert any("fjedr.core.basis" in v for v in violations(tmp_path / "fjedr", layer_order(tmp_path / "pyproject.toml")))
