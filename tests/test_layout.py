"""The package layout rules of the architecture issue, read from the source: no import
cycles, no module importing another module's private names (private modules such as
``jaxnav._checks`` are the package's own helpers and may be imported), ``__all__`` in every
public module. Static (AST) checks: nothing is imported or compiled."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "jaxnav"


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _imports(name: str) -> list[tuple[str, str | None]]:
    """(imported module, imported name or None) of ``name``'s module-level imports, with
    ``from pkg import sub`` resolved to the submodule ``pkg.sub`` when there is one."""
    tree = ast.parse(MODULES[name].read_text())
    found = []
    for node in tree.body:  # module level only: a lazy import inside a function is no cycle
        if isinstance(node, ast.Import):
            found += [(a.name, None) for a in node.names if a.name.startswith("jaxnav")]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxnav"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                found.append((sub, None) if sub in MODULES else (node.module, a.name))
    return found


def test_the_package_has_modules_to_check():
    assert {"jaxnav", "jaxnav.planner", "jaxnav.planner.decision", "jaxnav.closed_loop"} <= set(
        MODULES
    )


def test_no_module_imports_in_a_circle():
    graph = {m: {i for i, _ in _imports(m) if i in MODULES and i != m} for m in MODULES}
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle.extend([*stack[stack.index(n) :], n])
                return True
            if n not in state and visit(n, [*stack, n]):
                return True
        state[m] = 2
        return False

    assert not any(visit(m, [m]) for m in sorted(graph) if m not in state), " -> ".join(cycle)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_is_imported_from_another_module(name):
    private = [
        f"{module}.{imported}"
        for module, imported in _imports(name)
        if imported is not None and imported.startswith("_") and module != name
    ]
    assert not private, f"{name} imports private names: {private}"


@pytest.mark.parametrize(
    "name", sorted(m for m in MODULES if not any(p.startswith("_") for p in m.split(".")))
)
def test_every_public_module_declares_all(name):
    tree = ast.parse(MODULES[name].read_text())
    names = {
        t.id
        for node in tree.body
        if isinstance(node, ast.Assign)
        for t in node.targets
        if isinstance(t, ast.Name)
    }
    assert "__all__" in names
