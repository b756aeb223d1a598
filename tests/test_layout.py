"""The house rules, enforced: a folder per stage, no import cycles, no private name imported
across packages, one version, and `import terramesh` stays light."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "terramesh"
STAGES = ("input", "surface", "volume", "check", "export", "fem", "report", "cli")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _imports(name: str, path: Path):
    """(imported module, imported name or None) of every import in a module, function-level
    ones included, relative ones resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, None
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for a in node.names:
                yield mod, a.name


def _graph() -> dict[str, set[str]]:
    """Module -> terramesh modules it imports (``from pkg import sub`` counts as ``pkg.sub``).

    The implicit import of a module's parent packages is not an edge: that is how Python
    works, not a dependency the module chose."""
    g = {}
    for name, path in MODULES.items():
        deps = set()
        for mod, attr in _imports(name, path):
            if not mod.startswith("terramesh"):
                continue
            deps.add(f"{mod}.{attr}" if attr and f"{mod}.{attr}" in MODULES else mod)
        g[name] = deps - {name}
    return g


def test_a_subpackage_per_stage():
    assert {p.name for p in PKG.iterdir() if (p / "__init__.py").is_file()} == set(STAGES)
    flat = sorted(p.name for p in PKG.glob("*.py"))
    assert flat == [
        "__init__.py",
        "__main__.py",
        "_version.py",
        "compiled.py",  # (the compiled kernels' library, used by check, export and fem)
        "config.py",
        "demo.py",
        "errors.py",
        "gmshtools.py",
        "names.py",  # (the tag, material and lattice names, without NumPy: read by the CLI's options at start-up)
        "pipeline.py",
        "records.py",
        "resources.py",
        "tiles.py",  # (the pipeline's composition on a Dask cluster, beside pipeline.py)
    ], flat


def _cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of 2+ nodes (Tarjan): the import cycles of graph ``g``."""
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in list(g):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles():
    g = _graph()
    unknown = {d for deps in g.values() for d in deps} - set(MODULES)
    assert not unknown, f"imports of modules that do not exist: {sorted(unknown)}"
    assert not _cycles(g), f"import cycles: {_cycles(g)}"


def test_the_cycle_check_can_fail():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []
    # A sibling importing its package's re-export would be an edge to the package: none does.
    g = _graph()
    assert "terramesh.export._atomic" in g["terramesh.export"]
    assert not any("terramesh.export" in g[m] for m in MODULES if m.startswith("terramesh.export."))


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in STAGES) else "terramesh"


def test_no_private_name_imported_across_packages():
    bad = []
    for name, path in MODULES.items():
        for mod, attr in _imports(name, path):
            if not mod.startswith("terramesh") or _stage(mod) == _stage(name):
                continue
            private_module = any(p.startswith("_") and p != "__init__" for p in mod.split(".")[1:])
            if (private_module and mod != "terramesh._version") or (attr and attr.startswith("_") and attr != "__version__"):
                bad.append(f"{name}: from {mod} import {attr}")
    assert not bad, bad


def test_version_is_single_sourced():
    from importlib.metadata import version

    import terramesh

    assert terramesh.__version__ == version("terramesh")
    hard = [n for n, p in MODULES.items() if n != "terramesh._version" and "__version__ =" in p.read_text()]
    assert not hard, hard


@pytest.mark.parametrize("module", ["terramesh", "terramesh.cli.main"])
def test_importing_stays_light(module):
    # Heavy or optional dependencies load when a stage needs them, not on import.
    code = (
        f"import sys, {module}; heavy = ('gmsh', 'matplotlib', 'skfem', 'pyamg', 'meshio', 'h5py', 'shapely', "
        "'pyogrio', 'vtk'); print(sorted(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out


def test_docstring_references_resolve():
    # Docstrings that drift from the code: every :mod:/:func:/:class:/:meth:/:data: reference
    # to a terramesh name must name something that exists.
    import importlib
    import re

    bad = []
    for name, path in MODULES.items():
        for m in re.finditer(r":(?:mod|func|class|meth|data):`~?(terramesh\.[A-Za-z0-9_.]+)`", path.read_text(encoding="utf-8")):
            parts = m.group(1).split(".")
            for i in range(len(parts), 0, -1):  # the longest importable prefix, then attributes
                try:
                    obj = importlib.import_module(".".join(parts[:i]))
                except ImportError:
                    continue
                try:
                    for p in parts[i:]:
                        obj = getattr(obj, p)
                except AttributeError:
                    bad.append(f"{name}: {m.group(1)}")
                break
    assert not bad, bad


def test_the_cli_starts_without_the_heavy_libraries():
    # (issue 16: start-up <= 0.25 s, measured in bench/README.md; what keeps it there is that
    # parsing the command line imports none of these — each command imports what it needs)
    import subprocess
    import sys

    heavy = ("numpy", "scipy", "pyproj", "rasterio", "matplotlib", "numba", "meshio", "h5py")  # (numpy: 0.12 s of 0.19)
    code = f"import sys, terramesh.cli.main, terramesh; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
