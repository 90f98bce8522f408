"""The installed package: one ``manigraph`` with its subpackages, and a stub that matches the
native module."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import importlib.util
from pathlib import Path

import manigraph
import manigraph._core as core


def test_subpackages_are_installed_under_manigraph():
    for name in ("manigraph.envs", "manigraph.policies"):
        module = importlib.import_module(name)
        assert "site-packages" in module.__file__ or "manigraph" in module.__name__
    files = [str(f) for f in importlib.metadata.files("manigraph") or []]
    for top in ("envs", "policies"):
        assert not any(f.startswith(f"{top}/") for f in files), f"a top-level {top!r} is installed"
        spec = importlib.util.find_spec(top)
        # Only a checkout on sys.path (the current folder) may provide one, never the install.
        assert spec is None or "site-packages" not in (spec.origin or ""), spec


def test_typing_marker_and_stub_ship_with_the_package():
    root = Path(manigraph.__file__).parent
    assert (root / "py.typed").exists()
    assert (root / "_core.pyi").exists()


def _stub_names() -> dict[str, set[str]]:
    tree = ast.parse((Path(manigraph.__file__).parent / "_core.pyi").read_text())
    names: dict[str, set[str]] = {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            names[node.name] = {
                n.name
                for n in node.body
                if isinstance(n, ast.FunctionDef) and not n.name.startswith("__")
            } | {
                n.target.id
                for n in node.body
                if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)
            }
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names[node.target.id] = set()
        elif isinstance(node, ast.FunctionDef):
            names[node.name] = set()
    return names


def test_stub_matches_the_native_module():
    stub = _stub_names()
    public = {n for n in dir(core) if not n.startswith("_")} | {"__version__"}
    assert set(stub) == public
    for name, members in stub.items():
        obj = getattr(core, name)
        if not isinstance(obj, type) or issubclass(obj, BaseException):
            continue
        actual = {m for m in dir(obj) if not m.startswith("__")}
        assert members == actual, f"{name}: stub {sorted(members)} vs module {sorted(actual)}"


def test_everything_exported_is_documented_in_all():
    for name in manigraph.__all__:
        assert hasattr(manigraph, name)


def test_exactly_one_native_module_is_installed():
    # A stale extension from an older install (another ABI tag) would shadow the new one.
    found = sorted(p.name for p in Path(manigraph.__file__).parent.glob("_core*.so"))
    assert len(found) == 1, found


#: Imported only where a user asks for them (networkx export, TensorBoard logs), lazily.
OPTIONAL_IMPORTS = {"networkx", "tensorboard", "imageio_ffmpeg"}
#: Import names that differ from their distribution's.
DISTRIBUTIONS = {"PIL": "pillow"}


def test_every_third_party_import_is_a_declared_dependency():
    """A fresh ``pip install .`` must run the pipeline: what the installed package imports
    is in its own requirements (the test tools bring more, so a test run alone cannot tell)."""
    import re
    import sys

    declared = {
        re.split(r"[\s<>=!~;\[]", r, maxsplit=1)[0].lower().replace("-", "_")
        for r in importlib.metadata.requires("manigraph") or []
        if "extra ==" not in r
    }
    root = Path(manigraph.__file__).parent
    missing = {}
    for f in root.rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top == "manigraph":
                    continue
                dist = DISTRIBUTIONS.get(top, top).lower()
                if dist not in declared and top not in OPTIONAL_IMPORTS:
                    missing.setdefault(top, str(f.relative_to(root)))
    assert not missing, f"imported but not in the package's dependencies: {missing}"
