"""python/crossnorm/_crossnorm.pyi against the compiled module: the same public names
both ways, the same members of each class, and every function's and method's parameters
(name, kind, default) as pyo3's text signature gives them."""
import ast
import inspect
from pathlib import Path

import pytest

import crossnorm._crossnorm as ext

STUB = Path(__file__).resolve().parents[2] / "python" / "crossnorm" / "_crossnorm.pyi"
NO_DEFAULT = object()


def public(names):
    return {n for n in names if not n.startswith("_")}


def stub_tree():
    return ast.parse(STUB.read_text(), filename=str(STUB))


def top_level(tree):
    """name -> node of everything the stub defines at the top (imports left out)."""
    out = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    out[t.id] = node
    return out


def members(cls_node):
    """name -> node of a stub class's body."""
    out = {}
    for node in cls_node.body:
        if isinstance(node, ast.FunctionDef):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
    return out


def decorators(fn):
    return {d.id for d in fn.decorator_list if isinstance(d, ast.Name)}


def literal(node):
    try:
        return ast.literal_eval(node)
    except ValueError:
        return ast.unparse(node)


def stub_params(fn, drop_first=False):
    """(name, kind, default) of a stub function's parameters."""
    a = fn.args
    positional = [(p, "POSITIONAL_ONLY") for p in a.posonlyargs]
    positional += [(p, "POSITIONAL_OR_KEYWORD") for p in a.args]
    defaults = [NO_DEFAULT] * (len(positional) - len(a.defaults)) + list(a.defaults)
    out = [(p.arg, kind, d if d is NO_DEFAULT else literal(d))
           for (p, kind), d in zip(positional, defaults)]
    if a.vararg:
        out.append((a.vararg.arg, "VAR_POSITIONAL", NO_DEFAULT))
    for p, d in zip(a.kwonlyargs, a.kw_defaults):
        out.append((p.arg, "KEYWORD_ONLY", NO_DEFAULT if d is None else literal(d)))
    if a.kwarg:
        out.append((a.kwarg.arg, "VAR_KEYWORD", NO_DEFAULT))
    return out[1:] if drop_first else out


def module_params(obj):
    """(name, kind, default) of a compiled function's parameters (its text signature)."""
    assert getattr(obj, "__text_signature__", None), f"{obj!r} has no text signature"
    sig = inspect.signature(obj)
    return [(p.name, p.kind.name, NO_DEFAULT if p.default is inspect.Parameter.empty else p.default)
            for p in sig.parameters.values()]


def test_stub_and_module_have_the_same_public_names():
    stub = top_level(stub_tree())
    module = public(dir(ext))
    assert public(stub) - module == set(), "in the stub but not in the module"
    assert module - public(stub) == set(), "in the module but not in the stub"
    assert "__version__" in stub and isinstance(ext.__version__, str)
    # Stub-only aliases are private, so that they are not taken for the module's names.
    for name, node in stub.items():
        if isinstance(node, ast.Assign):
            assert name.startswith("_"), f"{name}: a stub alias must be private"


def test_annotated_constants_have_their_types():
    for name, node in top_level(stub_tree()).items():
        if isinstance(node, ast.AnnAssign) and isinstance(node.annotation, ast.Name):
            want = {"int": int, "str": str, "float": float, "bool": bool}.get(node.annotation.id)
            if want is not None:
                assert type(getattr(ext, name)) is want, name


def functions():
    return [(name, node) for name, node in top_level(stub_tree()).items()
            if isinstance(node, ast.FunctionDef)]


def classes():
    return [(name, node) for name, node in top_level(stub_tree()).items()
            if isinstance(node, ast.ClassDef)]


@pytest.mark.parametrize("name,node", functions(), ids=[n for n, _ in functions()])
def test_function_signatures_match(name, node):
    assert stub_params(node) == module_params(getattr(ext, name))


@pytest.mark.parametrize("name,node", classes(), ids=[n for n, _ in classes()])
def test_class_members_and_method_signatures_match(name, node):
    cls = getattr(ext, name)
    stub = members(node)
    module = public(set(dir(cls)) - set(dir(object)))
    assert public(stub) - module == set(), f"{name}: in the stub but not in the module"
    assert module - public(stub) == set(), f"{name}: in the module but not in the stub"
    for member, m in stub.items():
        if member == "__init__":
            # The constructor's signature is the class's (pyo3's #[new]), without self.
            assert stub_params(m, drop_first=True) == module_params(cls), f"{name}()"
            continue
        if member.startswith("_"):
            continue
        value = inspect.getattr_static(cls, member)
        is_data = isinstance(m, ast.AnnAssign) or "property" in decorators(m)
        if is_data:
            assert inspect.isdatadescriptor(value), f"{name}.{member}: not an attribute"
            continue
        assert callable(getattr(cls, member)), f"{name}.{member}: not a method"
        static = "staticmethod" in decorators(m)
        assert isinstance(value, staticmethod) == static, f"{name}.{member}: static or not"
        want, got = stub_params(m), module_params(getattr(cls, member))
        if not static:
            # self: positional-only in pyo3's "$self", plain in a stub.
            assert want[0][0] == got[0][0] == "self", f"{name}.{member}: self"
            want, got = want[1:], got[1:]
        assert want == got, f"{name}.{member}"


def test_the_checker_sees_a_difference(tmp_path):
    # A parameter renamed in a copy of a stub function is a mismatch.
    node = dict(functions())["random_baird"]
    renamed = ast.parse(ast.unparse(node).replace("dist", "law")).body[0]
    assert stub_params(renamed) != module_params(ext.random_baird)
    assert stub_params(node) == module_params(ext.random_baird)
