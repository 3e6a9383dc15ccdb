"""The package's structure, checked from the code's own imports (parsed, never imported).

The rules (README, "Layout"): imports point ``experiments -> control -> estimators -> robot`` and
never back; ``estimators`` and ``control`` use only the model part of ``robot`` (not ``robot.sim``);
no import cycle between modules, function-level imports included; no module imports another
module's private name, and a private module (``estimators/_checks.py``) serves only its own package; at most four modules at the top of ``experiments/``; no module over
450 lines and no function over 60. Each rule is a function of parsed source, shown to fire on a planted
violation.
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


def parse_imports(module: str, text: str, is_package: bool = False) -> list[tuple[str, str | None, int]]:
    """``(imported module, imported name or None, line)`` for every import statement of ``text``, at any depth."""
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, node, is_package)
            for a in node.names:
                sub = f"{target}.{a.name}"
                # `from pkg import module` imports a module, not a name
                out.append((sub, None, node.lineno) if sub in MODULES else (target, a.name, node.lineno))
    return [(m, n, line) for m, n, line in out if m.split(".")[0] in PACKAGES]


def imports(module: str) -> list[tuple[str, str | None, int]]:
    path = MODULES[module]
    return parse_imports(module, path.read_text(), path.name == "__init__.py")


def _owner(name: str) -> str:
    """The module of ours that ``name`` (a dotted import) lives in: the longest known prefix."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in MODULES:
            return ".".join(parts[:k])
    return parts[0]


def direction_violations(module: str, imps) -> list:
    pkg = module.split(".")[0]
    return [(m, line) for m, _, line in imps if m.split(".")[0] not in ALLOWED[pkg] | {pkg}]


def simulator_violations(module: str, imps) -> list:
    if module.split(".")[0] not in ("estimators", "control"):
        return []
    return [(m, line) for m, _, line in imps if m == "robot.sim" or m.startswith("robot.sim.")]


def _private(part: str) -> bool:
    return part.startswith("_") and not part.startswith("__")


def privacy_violations(module: str, imps) -> list:
    """A private name imported from another module, or a private module imported from outside its package
    (``robot/_x.py`` may serve ``robot.*``, not ``control.*``)."""
    bad = [(m, n, line) for m, n, line in imps if n is not None and _private(n) and _owner(m) != module]
    for m, n, line in imps:
        parts = m.split(".") + ([n] if n is not None and f"{m}.{n}" in MODULES else [])
        for i, part in enumerate(parts[1:], start=1):
            if _private(part) and not module.startswith(".".join(parts[:i]) + "."):
                bad.append((m, n, line))
                break
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    state, stack, found = {}, [], []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if t not in graph:
                continue
            if state.get(t) == 1:
                found.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return found


def size_violations(text: str) -> list:
    lines = text.count("\n")
    bad = [("module", 0, lines)] if lines > MAX_MODULE_LINES else []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            size = node.end_lineno - node.lineno + 1
            if size > MAX_FUNCTION_LINES:
                bad.append((node.name, node.lineno, size))
    return bad


def test_the_checker_sees_the_packages():
    assert {"robot", "estimators", "control", "experiments", "estimators.base", "control.controller"} <= set(MODULES)
    assert any(n == "estimators.base" for n, _, _ in imports("estimators.exact"))


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_one_way(module):
    bad = direction_violations(module, imports(module))
    assert not bad, f"{module} imports against the direction experiments -> control -> estimators -> robot: {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.split(".")[0] in ("estimators", "control")))
def test_estimators_and_control_use_only_the_model(module):
    bad = simulator_violations(module, imports(module))
    assert not bad, f"{module} imports the simulator: {bad}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_name_from_another_module(module):
    bad = privacy_violations(module, imports(module))
    assert not bad, f"{module} imports private names of other modules: {bad}"


def _graph() -> dict[str, set[str]]:
    graph = {m: {_owner(t) for t, _, _ in imports(m)} - {m} for m in MODULES}
    # a package's __init__ re-exporting its modules is not a cycle of the code: drop edges into packages' inits
    return {m: {t for t in ts if t in MODULES and not (MODULES[t].name == "__init__.py" and m.startswith(t + "."))}
            for m, ts in graph.items()}


def test_no_import_cycles():
    found = cycles(_graph())
    assert not found, f"import cycles: {found}"


def test_experiments_top_level_is_small():
    top = sorted(p.name for p in (ROOT / "experiments").glob("*.py"))
    assert len(top) <= 4, f"experiments/ has {len(top)} modules at its top: {top}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_and_function_sizes(module):
    bad = size_violations(MODULES[module].read_text())
    assert not bad, f"{module}: over {MAX_MODULE_LINES} lines or functions over {MAX_FUNCTION_LINES}: {bad}"


# Each rule fires on a planted violation: a checker that cannot fail checks nothing.

@pytest.mark.parametrize("module, source", [
    ("robot.kinematics", "from estimators.base import Estimator"),
    ("estimators.exact", "import control.controller"),
    ("control.risk", "from experiments.sim import scenario"),
    ("robot.sim.world", "def f():\n    from control.controller import ControlParams"),
])
def test_planted_backward_import_is_caught(module, source):
    assert direction_violations(module, parse_imports(module, source))


@pytest.mark.parametrize("module, source", [
    ("estimators.exact", "from robot.sim.world import World"),
    ("control.controller", "import robot.sim"),
    ("control.risk", "from robot.sim import sonar"),
])
def test_planted_simulator_import_is_caught(module, source):
    assert simulator_violations(module, parse_imports(module, source))
    assert not simulator_violations("experiments.sim.closed_loop", parse_imports("experiments.sim.closed_loop", source))


@pytest.mark.parametrize("module, source", [
    ("control.controller", "from estimators.exact import _apply_map"),
    ("control.controller", "from estimators._checks import scalar"),  # a private module across packages
    ("control.controller", "from estimators import _checks"),
    ("control.controller", "import estimators._checks"),
    ("control.risk", "from robot._checks import number"),  # what control/ did until robot.checks was public
    ("experiments.sim.scenario", "from experiments.studies._output import out_dir"),  # outside its package
])
def test_planted_private_import_is_caught(module, source):
    assert privacy_violations(module, parse_imports(module, source))


@pytest.mark.parametrize("module, source", [
    ("estimators.exact", "from estimators._checks import scalar"),  # a private module serves its package
    ("experiments.studies.compare", "from experiments.studies._output import out_dir"),
    ("estimators.exact", "from robot.checks import number"),
])
def test_allowed_imports_pass_the_privacy_rule(module, source):
    assert not privacy_violations(module, parse_imports(module, source))


def test_planted_cycle_is_caught():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_planted_long_function_and_module_are_caught():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    assert size_violations(f"def f():\n{body}\n") == [("f", 1, MAX_FUNCTION_LINES + 1)]
    assert size_violations("x = 1\n" * (MAX_MODULE_LINES + 1))[0][0] == "module"
    assert not size_violations("def f():\n    return 1\n")
