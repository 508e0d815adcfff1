"""local_unit is the chip: no numpy/scipy/supervisor imports, and no floats on the step path.

The step path is found from the code: every function reachable by calls from ``Unit.on_frame``,
``Unit.expire`` and ``loop.step`` through the modules of ``local_unit`` and ``contract``.
A call ``name()`` or ``module.name()`` resolves through the module's imports (a class to its
``__init__``/``__post_init__``), ``self.name()`` to the method of its own class, ``super().name()``
to its bases', and ``anything.name()`` to every method of that name (over-approximate, so
nothing reached is missed).
"""
import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / "local_unit"
FORBIDDEN = {"numpy", "scipy", "supervisor"}
ROOTS = ("local_unit.unit.Unit.on_frame", "local_unit.unit.Unit.expire", "local_unit.loop.step")


def _sources() -> dict:
    return {f"{pkg}.{p.stem}": p.read_text() for pkg in ("local_unit", "contract")
            for p in sorted((ROOT / pkg).glob("*.py")) if p.stem != "__init__"}


class Index:
    """Functions, methods and imports of a set of modules ({dotted name: source})."""

    def __init__(self, sources: dict):
        self.funcs, self.host, self.imports, self.classes = {}, {}, {}, {}
        for mod, src in sources.items():
            tree = ast.parse(src, filename=mod)
            self.imports[mod] = self._imports(mod, tree)
            for node in tree.body:
                if isinstance(node, ast.FunctionDef):
                    self._add(f"{mod}.{node.name}", node, mod, None)
                elif isinstance(node, ast.ClassDef):
                    self.classes[f"{mod}.{node.name}"] = node
                    for item in node.body:
                        if isinstance(item, ast.FunctionDef):
                            self._add(f"{mod}.{node.name}.{item.name}", item, mod, node.name)

    def _add(self, name, node, mod, cls):
        self.funcs[name] = node
        self.host[name] = (mod, cls)

    @staticmethod
    def _imports(mod, tree) -> dict:
        """alias -> dotted module or module.name, for ``import`` and ``from ... import`` (relative too)."""
        out, package = {}, mod.rsplit(".", 1)[0]
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    out[a.asname or a.name] = a.name
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = package + ("." + base if base else "")
                for a in node.names:
                    out[a.asname or a.name] = f"{base}.{a.name}"
        return out

    def _target(self, dotted):
        """Functions a dotted name stands for: the function, or a class's constructor hooks."""
        if dotted in self.funcs:
            return [dotted]
        if dotted in self.classes:
            return [f for f in (f"{dotted}.__init__", f"{dotted}.__post_init__") if f in self.funcs]
        return []

    def callees(self, name) -> set:
        mod, cls = self.host[name]
        imports, out = self.imports[mod], set()
        for node in ast.walk(self.funcs[name]):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            if isinstance(f, ast.Name):
                out.update(self._target(f"{mod}.{f.id}") or self._target(imports.get(f.id, "")))
            elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "self" and cls:
                out.update(self._target(f"{mod}.{cls}.{f.attr}"))
            elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in imports:
                out.update(self._target(f"{imports[f.value.id]}.{f.attr}"))
            elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Call) and \
                    getattr(f.value.func, "id", None) == "super" and cls:
                out.update(t for base in self.bases(mod, cls) for t in self._target(f"{base}.{f.attr}"))
            elif isinstance(f, ast.Attribute):
                out.update(n for n in self.funcs if self.host[n][1] and n.rsplit(".", 1)[1] == f.attr)
        return out

    def bases(self, mod, cls) -> list:
        """Dotted names of the (indexed) base classes of ``mod.cls``."""
        names = [b.id for b in self.classes[f"{mod}.{cls}"].bases if isinstance(b, ast.Name)]
        return [d for d in (f"{mod}.{n}" if f"{mod}.{n}" in self.classes else self.imports[mod].get(n, "")
                            for n in names) if d in self.classes]

    def reach(self, roots) -> set:
        seen, todo = set(), list(roots)
        while todo:
            name = todo.pop()
            if name not in seen:
                seen.add(name)
                todo.extend(self.callees(name) - seen)
        return seen


def _floats(fn):
    for node in ast.walk(fn):
        if isinstance(node, ast.Constant) and isinstance(node.value, float):
            yield node.lineno, f"float literal {node.value!r}"
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "float":
            yield node.lineno, "float() call"
        elif isinstance(node, (ast.BinOp, ast.AugAssign)) and isinstance(node.op, ast.Div):
            yield node.lineno, "true division '/'"
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "math":
            yield node.lineno, f"math.{node.attr}"


def _violations(index, path) -> list:
    found = [(name, line, what) for name in sorted(path) for line, what in _floats(index.funcs[name])]
    hosts = {index.host[name][0] for name in path}
    found += [(mod, 0, "imports math") for mod in sorted(hosts)
              if any(v == "math" or v.startswith("math.") for v in index.imports[mod].values())]
    return found


@pytest.fixture(scope="module")
def step_path():
    index = Index(_sources())
    return index, index.reach(ROOTS)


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


def test_step_path_has_no_floats_no_division_and_no_math(step_path):
    index, path = step_path
    assert not _violations(index, path)


def test_step_path_found_from_the_code_reaches_frames_e2e_loop_and_buffers(step_path):
    _, path = step_path
    assert {"local_unit.unit.Unit.on_sync", "local_unit.unit.Unit._boundary", "local_unit.unit.Unit._apply_gainset",
            "local_unit.loop.switch", "local_unit.loop.load_setpoint", "local_unit.fixed.mac",
            "local_unit.faults.bump", "local_unit.rings.AckQueue.push", "local_unit.rings.RecordRing.write",
            "local_unit.rings.StageBox.take_due", "contract.frames.decode", "contract.frames.encode",
            "contract.frames.extend_sample", "contract.frames.sample_ahead", "contract.e2e.E2EReceiver.classify",
            "contract.e2e.E2EReceiver.accept", "contract.e2e.crc8_j1850", "local_unit.loop.resume"} <= path


def test_edge_code_with_floats_is_off_the_step_path(step_path):
    _, path = step_path
    edge = {"local_unit.unit.Unit.stage", "local_unit.unit.Unit._record", "contract.scaling.setpoint_q",
            "contract.scaling.setpoint_value", "contract.messages.describe"}
    assert not edge & path


def test_the_check_catches_a_float_reached_through_another_module():
    sources = {
        "pkg.a": "from . import b\nfrom .b import helper\n\nclass U:\n    def on_frame(self, x):\n"
                 "        return self._go(x) + helper(x)\n\n    def _go(self, x):\n        return b.half(x)\n",
        "pkg.b": "import math\n\ndef half(x):\n    return x / 2\n\ndef helper(x):\n"
                 "    return x * 0.5 + float(x) + math.floor(x)\n\ndef unused(x):\n    return x / 3\n",
    }
    index = Index(sources)
    path = index.reach(["pkg.a.U.on_frame"])
    assert path == {"pkg.a.U.on_frame", "pkg.a.U._go", "pkg.b.half", "pkg.b.helper"}
    found = sorted(what for _, _, what in _violations(index, path))
    assert found == ["float literal 0.5", "float() call", "imports math", "math.floor", "true division '/'"]


def test_fixed_and_loop_have_no_float_anywhere():
    for name in ("fixed.py", "loop.py"):
        tree = ast.parse((PKG / name).read_text())
        assert not list(_floats(tree)), name
