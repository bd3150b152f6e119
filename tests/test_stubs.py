"""The hand-written stubs (python/vlmplan/_core.pyi) describe the built extension: every class,
method, property, class attribute, constant and function the stub names exists in vlmplan._core,
and vice versa; constructor signatures and defaults match. (``python -m mypy.stubtest
vlmplan._core`` checks the signatures further where mypy is installed.)"""

import ast
import inspect
from pathlib import Path

import vlmplan
from vlmplan import _core

STUB = Path(vlmplan.__file__).with_name("_core.pyi")


def _names(body: list[ast.stmt]) -> tuple[set[str], set[str]]:
    """(functions, annotated or assigned names) defined directly in ``body``."""
    functions = {n.name for n in body if isinstance(n, ast.FunctionDef)}
    values = {n.target.id for n in body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    values |= {t.id for n in body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)}
    return functions, values


def _stub() -> ast.Module:
    return ast.parse(STUB.read_text())


def _public(names: set[str]) -> set[str]:
    return {n for n in names if not n.startswith("_")}


def test_stub_functions_classes_and_constants_match_the_module():
    tree = _stub()
    functions, values = _names(tree.body)
    classes = {n.name for n in tree.body if isinstance(n, ast.ClassDef)}
    public = _public(set(dir(_core)))
    module_classes = {n for n in public if isinstance(getattr(_core, n), type)}
    module_functions = {n for n in public - module_classes if callable(getattr(_core, n))}
    module_values = public - module_classes - module_functions
    assert _public(functions) == module_functions
    assert classes == module_classes
    assert _public(values) == module_values


def test_stub_methods_and_class_attributes_match_each_class():
    for node in _stub().body:
        if not isinstance(node, ast.ClassDef):
            continue
        functions, values = _names(node.body)
        cls = getattr(_core, node.name)
        actual = _public(set(vars(cls)))
        assert _public(functions) | _public(values) == actual, (node.name, (functions | values) ^ actual)


def test_settings_constructor_signatures_show_the_real_defaults():
    """The settings' text signatures are written by hand in the binding: they must show the
    defaults the constructors really use (and the stubs must say the same)."""
    stub_defaults = {}
    for node in _stub().body:
        if isinstance(node, ast.ClassDef) and node.name in ("BiRrtSettings", "PrmSettings"):
            init = next(n for n in node.body if isinstance(n, ast.FunctionDef) and n.name == "__new__")
            names = [a.arg for a in init.args.kwonlyargs]
            stub_defaults[node.name] = dict(zip(names, (ast.literal_eval(d) for d in init.args.kw_defaults)))
    for cls in (_core.BiRrtSettings, _core.PrmSettings):
        params = inspect.signature(cls).parameters
        assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params.values()), cls
        runtime = {name: p.default for name, p in params.items()}
        assert runtime == cls().to_dict(), cls
        assert stub_defaults[cls.__name__] == runtime, cls
