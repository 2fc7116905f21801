"""The services meet only on the bus (issue 15 req. 1 and 3): no service imports another, shared code is in
common/, and nothing in common/ or services/ imports the tools, the tests or the benches.

The launcher is the composition root (it starts the services and writes the report) and may import any of
them. Imports are read from the source (every ``import`` and ``from`` statement, at any depth, type-only
ones included), so a module that is never imported by a test is checked too.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
COMPOSITION_ROOT = "launcher"
NEVER_FROM_PRODUCT = ("tools", "tests", "bench")


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in the file."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.extend(
                (node.lineno, f"{node.module}.{alias.name}" if node.module == "services" else node.module)
                for alias in node.names
            )
    return out


def _crossings() -> list[str]:
    bad = []
    for path in sorted((REPO / "services").rglob("*.py")):
        own = path.relative_to(REPO / "services").parts[0]
        if own == COMPOSITION_ROOT or own.endswith(".py"):
            continue
        for line, module in _imports(path):
            parts = module.split(".")
            if parts[0] == "services" and len(parts) > 1 and parts[1] != own:
                bad.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    return bad


def test_no_service_imports_another() -> None:
    bad = _crossings()
    assert not bad, "services meet on the bus; shared code goes in common/:\n" + "\n".join(bad)


def test_common_imports_no_service_and_nothing_imports_the_tools() -> None:
    bad = []
    for top in ("common", "services"):
        for path in sorted((REPO / top).rglob("*.py")):
            for line, module in _imports(path):
                root = module.split(".")[0]
                if root in NEVER_FROM_PRODUCT or (top == "common" and root == "services"):
                    bad.append(f"{path.relative_to(REPO)}:{line} imports {module}")
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_crossing(tmp_path: Path) -> None:
    """The reader finds the kinds of import a crossing can take (else the tests above prove nothing)."""
    src = tmp_path / "m.py"
    src.write_text(
        "import services.sim.core\n"
        "from services.ik import solver\n"
        "from services import planner\n"
        "def f():\n    from services.recorder.node import X\n"
        "from . import sibling\n"
    )
    found = [m for _, m in _imports(src)]
    assert found == ["services.sim.core", "services.ik", "services.planner", "services.recorder.node"]


NODE_LINES = 250  # issue 15 req. 2: "no node over about 250 lines"


def test_every_node_is_thin() -> None:
    """A node does I/O: the logic it grows goes into a pure module beside it (services/sim/pacing.py, ...)."""
    sizes = {
        p.relative_to(REPO): len(p.read_text().splitlines()) for p in sorted((REPO / "services").glob("*/node.py"))
    }
    assert len(sizes) >= 7, sizes  # every service with a node: the glob found them
    fat = {str(p): n for p, n in sizes.items() if n > NODE_LINES}
    assert not fat, f"nodes over {NODE_LINES} lines: {fat}"
