"""The code's shape: no access to another object's private attributes, and imports that only
go down the layers (shared types and checks <- physics <- control / team <- io <- task <- sim
<- cli)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "mjquad"
SHARED = {"mjquad", "mjquad.state", "mjquad.resources", "mjquad.validate"}

#: What each layer may import besides the shared modules and itself.
ALLOWED = {
    "physics": set(),
    "optim": set(),
    "control": {"physics"},
    "team": {"physics"},
    "io": {"physics", "control", "team"},
    "parts": {"physics", "control", "team"},
    "factories": {"physics", "control", "team", "io"},
    "task": {"physics", "control", "team", "io", "parts"},
    "sim": {"physics", "control", "team", "io", "parts", "factories", "task"},
    "tuning": {"physics", "optim", "control", "team", "io", "parts", "factories", "task", "sim"},
    "sweep": {"physics", "control", "team", "io", "parts", "factories", "task", "sim"},
    "report": {"physics", "control", "team", "io", "parts", "factories", "task", "sim",
               "sweep", "tuning"},
    "cli": {"physics", "optim", "control", "team", "io", "parts", "factories", "task", "sim",
            "tuning", "sweep", "report"},
    "envs": {"physics", "control", "team", "io", "parts", "factories", "task", "sim"},
    "__main__": {"cli"},
}


def _sources(*dirs: Path) -> list[Path]:
    return sorted(p for d in dirs for p in d.rglob("*.py"))


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _layer(module: str) -> str | None:
    """physics / control / team / io, or the top-level module's own name; None if shared."""
    if module in SHARED:
        return None
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _imports(tree: ast.AST) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
            # "from mjquad.io import metrics" imports mjquad.io.metrics
            out += [(node.lineno, f"{node.module}.{a.name}") for a in node.names
                    if node.module in ("mjquad", "mjquad.io", "mjquad.physics",
                                       "mjquad.control", "mjquad.team")]
    return [(n, m) for n, m in out if m == "mjquad" or m.startswith("mjquad.")]


def _private_accesses(tree: ast.AST) -> list[tuple[int, str]]:
    """``obj._name`` where ``obj`` is not ``self``, ``cls`` or ``super()`` (dunders are fine)."""
    bad = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        name = node.attr
        if not name.startswith("_") or (name.startswith("__") and name.endswith("__")):
            continue
        owner = node.value
        if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
            continue
        if isinstance(owner, ast.Call) and isinstance(owner.func, ast.Name) \
                and owner.func.id == "super":
            continue
        bad.append((node.lineno, f"{ast.unparse(owner)}.{name}"))
    return bad


def _private_imports(tree: ast.AST) -> list[tuple[int, str]]:
    """``from mjquad.x import _name``: another module's private name."""
    return [(node.lineno, f"{node.module}.{a.name}") for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mjquad")
            for a in node.names if a.name.startswith("_")]


@pytest.mark.parametrize("path", _sources(PACKAGE, ROOT / "tests", ROOT / "benchmarks"),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_access_to_another_objects_private_attributes(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    found = _private_accesses(tree) + _private_imports(tree)
    assert not found, "\n".join(f"{path.relative_to(ROOT)}:{n}: {what}" for n, what in found)


def test_the_scan_sees_private_access():
    code = "task._reference = 1\nx = self._ok\ny = super()._build()\nz = a.__class__\n"
    assert [w for _, w in _private_accesses(ast.parse(code))] == ["task._reference"]


@pytest.mark.parametrize("path", _sources(PACKAGE), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_go_down_the_layers(path):
    module = _module_name(path)
    layer = _layer(module)
    tree = ast.parse(path.read_text(), filename=str(path))
    wrong = []
    for lineno, imported in _imports(tree):
        target = _layer(imported)
        if target is None or target == layer:
            continue
        # A shared module (layer None) imports only shared modules.
        if layer is None or target not in ALLOWED[layer]:
            wrong.append((lineno, imported))
    assert not wrong, "\n".join(f"{module}:{n} imports {m}" for n, m in wrong)


def test_every_module_has_a_layer_rule():
    layers = {_layer(_module_name(p)) for p in _sources(PACKAGE)} - {None}
    assert layers <= set(ALLOWED), layers - set(ALLOWED)


def test_modules_stay_small():
    big = {str(p.relative_to(ROOT)): n for p in _sources(PACKAGE)
           if (n := len(p.read_text().splitlines())) > 450}
    assert not big, big
