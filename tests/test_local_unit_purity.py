"""local_unit is the chip: no numpy/scipy/supervisor imports, and no floats on the step path."""
import ast
import pathlib

import pytest

PKG = pathlib.Path(__file__).resolve().parents[1] / "local_unit"
FORBIDDEN = {"numpy", "scipy", "supervisor"}
# the step path: every function of fixed.py and loop.py; in unit.py what runs per frame and per sample
# and at its sample boundary (staging and the set-point's engineering-unit conversion are edge code)
STEP_PATH = {
    "fixed.py": None,
    "loop.py": None,
    "unit.py": {"on_frame", "on_sync", "_step", "expire", "_extend", "_close", "_dac", "_emcy", "heartbeat",
                "_boundary", "_apply_gainset", "_load_setpoint"},
}


def _tree(name):
    return ast.parse((PKG / name).read_text(), filename=name)


@pytest.mark.parametrize("path", sorted(PKG.glob("*.py")), ids=lambda p: p.name)
def test_no_module_imports_numpy_scipy_or_the_supervisor(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module]
        else:
            continue
        bad = [n for n in names if n.split(".")[0] in FORBIDDEN]
        assert not bad, f"{path.name}:{node.lineno} imports {bad}"


def _floats(fn):
    for node in ast.walk(fn):
        if isinstance(node, ast.Constant) and isinstance(node.value, float):
            yield node.lineno, f"float literal {node.value!r}"
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "float":
            yield node.lineno, "float() call"
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
            yield node.lineno, "true division '/'"


@pytest.mark.parametrize("name", sorted(STEP_PATH))
def test_step_path_has_no_floats(name):
    funcs = [n for n in ast.walk(_tree(name)) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    wanted = STEP_PATH[name]
    chosen = [f for f in funcs if wanted is None or f.name in wanted]
    assert wanted is None or {f.name for f in chosen} == wanted, "a step-path function was renamed"
    found = [(f.name, line, what) for f in chosen for line, what in _floats(f)]
    assert not found, f"{name}: {found}"


def test_fixed_and_loop_have_no_float_anywhere():
    for name in ("fixed.py", "loop.py"):
        assert not list(_floats(_tree(name))), name


def test_the_check_catches_a_float():
    fn = ast.parse("def step(s):\n    return s * 0.5 + float(s) + s / 2\n").body[0]
    assert sorted(what for _, what in _floats(fn)) == ["float literal 0.5", "float() call", "true division '/'"]
