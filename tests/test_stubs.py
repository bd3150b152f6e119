"""The hand-written stubs (python/vlmplan/_core.pyi) describe the built extension: every class,
method, property and function the stub names exists in vlmplan._core, and vice versa."""

import ast
import inspect
from pathlib import Path

import vlmplan
from vlmplan import _core

STUB = Path(vlmplan.__file__).with_name("_core.pyi")


def _stub_members() -> tuple[set[str], dict[str, set[str]]]:
    tree = ast.parse(STUB.read_text())
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    classes = {
        n.name: {m.name for m in n.body if isinstance(m, ast.FunctionDef) and m.name != "__init__"}
        for n in tree.body
        if isinstance(n, ast.ClassDef)
    }
    return functions, classes


def test_stub_functions_and_classes_match_the_module():
    functions, classes = _stub_members()
    public = {n for n in dir(_core) if not n.startswith("_")}
    module_functions = {n for n in public if inspect.isbuiltin(getattr(_core, n)) or callable(getattr(_core, n))
                        and not isinstance(getattr(_core, n), type)}
    module_classes = {n for n in public if isinstance(getattr(_core, n), type)}
    assert functions == module_functions
    assert set(classes) == module_classes


def test_stub_methods_match_each_class():
    _, classes = _stub_members()
    for name, members in classes.items():
        cls = getattr(_core, name)
        actual = {n for n in vars(cls) if not n.startswith("_")}
        assert members == actual, (name, members ^ actual)
