"""The installed package: exports, version, docstrings, type stubs."""

from __future__ import annotations

import ast
import inspect
import pathlib
from importlib.metadata import version

import sthr
import sthr._sthr as ext

PUBLIC = [
    "CancelledError", "Error", "InvalidSceneError", "InvalidSettingsError", "Job",
    "MemoryBudgetError", "Scene", "SceneIOError", "Settings", "Solution", "__version__",
    "solve", "solve_async", "check_frame_memory",
]


def test_all_exports():
    assert sorted(sthr.__all__) == sorted(PUBLIC)
    for name in sthr.__all__:
        assert getattr(sthr, name) is getattr(ext, name)


def test_version_matches_distribution():
    assert sthr.__version__ == version("sthr")
    assert sthr.__version__.count(".") == 2


def test_docstrings_everywhere():
    assert sthr.__doc__ and ext.__doc__
    for name in PUBLIC:
        if name == "__version__":
            continue
        obj = getattr(sthr, name)
        assert obj.__doc__ and obj.__doc__.strip(), name
        if inspect.isclass(obj) and not issubclass(obj, BaseException):
            for attr, member in vars(obj).items():
                if attr.startswith("_"):
                    continue
                assert getattr(member, "__doc__", None), f"{name}.{attr} has no docstring"


def test_stub_and_marker_shipped():
    pkg = pathlib.Path(sthr.__file__).parent
    assert (pkg / "py.typed").exists()
    stub = pkg / "_sthr.pyi"
    assert stub.exists()
    tree = ast.parse(stub.read_text())
    names = {n.name for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    names |= {t.id for n in tree.body if isinstance(n, ast.AnnAssign) for t in [n.target]}
    for name in PUBLIC:
        assert name in names, f"{name} missing from _sthr.pyi"
    # every public method of the classes is in the stub
    stub_classes = {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}
    for cls in ("Scene", "Settings", "Solution", "Job"):
        members = {m.name for m in stub_classes[cls].body if isinstance(m, ast.FunctionDef)}
        members |= {m.target.id for m in stub_classes[cls].body if isinstance(m, ast.AnnAssign)}
        for attr in vars(getattr(ext, cls)):
            if not attr.startswith("_"):
                assert attr in members, f"{cls}.{attr} missing from _sthr.pyi"
