"""The package's structure, checked from the code's own imports (parsed, never imported).

The rules (README, "Layout"): imports point ``experiments -> control -> estimators -> robot`` and
never back; ``estimators`` and ``control`` use only the model part of ``robot`` (not ``robot.sim``);
no import cycle between modules, function-level imports included; no module imports another
module's private name (a helper two modules share is a public name of a private module, such as
``estimators/_checks.py``); at most four modules at the top of ``experiments/``; no module over
450 lines and no function over 60.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("robot", "estimators", "control", "experiments")
#: Which packages each package may import (besides itself).
ALLOWED = {"robot": set(), "estimators": {"robot"}, "control": {"robot", "estimators"},
           "experiments": {"robot", "estimators", "control"}}
MAX_MODULE_LINES = 450
MAX_FUNCTION_LINES = 60


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = path
    return out


MODULES = modules()


def _resolve(module: str, node: ast.ImportFrom, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(module: str) -> list[tuple[str, str | None, int]]:
    """``(imported module, imported name or None, line)`` for every import statement, at any depth."""
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, node, path.name == "__init__.py")
            for a in node.names:
                sub = f"{target}.{a.name}"
                # `from pkg import module` imports a module, not a name
                out.append((sub, None, node.lineno) if sub in MODULES else (target, a.name, node.lineno))
    return [(m, n, line) for m, n, line in out if m.split(".")[0] in PACKAGES]


def _owner(name: str) -> str:
    """The module of ours that ``name`` (a dotted import) lives in: the longest known prefix."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in MODULES:
            return ".".join(parts[:k])
    return parts[0]


def test_the_checker_sees_the_packages():
    assert {"robot", "estimators", "control", "experiments", "estimators.base", "control.controller"} <= set(MODULES)
    assert any(n == "estimators.base" for n, _, _ in imports("estimators.exact"))


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_one_way(module):
    pkg = module.split(".")[0]
    bad = [(m, line) for m, _, line in imports(module) if m.split(".")[0] not in ALLOWED[pkg] | {pkg}]
    assert not bad, f"{module} imports against the direction experiments -> control -> estimators -> robot: {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.split(".")[0] in ("estimators", "control")))
def test_estimators_and_control_use_only_the_model(module):
    bad = [(m, line) for m, _, line in imports(module) if m == "robot.sim" or m.startswith("robot.sim.")]
    assert not bad, f"{module} imports the simulator: {bad}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_from_another_module(module):
    bad = [(m, n, line) for m, n, line in imports(module)
           if n is not None and n.startswith("_") and not n.startswith("__") and _owner(m) != module]
    bad += [(m, None, line) for m, _, line in imports(module)
            if any(p.startswith("_") and not p.startswith("__") for p in m.split(".")[1:])
            and _owner(m) == m and m not in MODULES]
    assert not bad, f"{module} imports private names of other modules: {bad}"


def test_no_import_cycles():
    graph = {m: {_owner(t) for t, _, _ in imports(m)} - {m} for m in MODULES}
    # a package's __init__ re-exporting its modules is not a cycle of the code: drop edges into packages' inits
    graph = {m: {t for t in ts if not (MODULES[t].name == "__init__.py" and m.startswith(t + "."))}
             for m, ts in graph.items()}
    state, stack, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if t not in MODULES:
                continue
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m)
    assert not cycles, f"import cycles: {cycles}"


def test_experiments_top_level_is_small():
    top = sorted(p.name for p in (ROOT / "experiments").glob("*.py"))
    assert len(top) <= 4, f"experiments/ has {len(top)} modules at its top: {top}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_and_function_sizes(module):
    text = MODULES[module].read_text()
    lines = text.count("\n")
    assert lines <= MAX_MODULE_LINES, f"{module} has {lines} lines (at most {MAX_MODULE_LINES})"
    long = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            size = node.end_lineno - node.lineno + 1
            if size > MAX_FUNCTION_LINES:
                long.append((node.name, node.lineno, size))
    assert not long, f"{module}: functions over {MAX_FUNCTION_LINES} lines: {long}"
