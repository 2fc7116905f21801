"""The processes and the keys they meet on, read from the services' code: ``python -m tools.architecture``.

Regenerates the generated block of docs/architecture.md (a unit test checks it is current, as the
interface tables are). Each service's modules are parsed (not imported): every ``declare_publisher``,
``declare_subscriber`` (a liveliness one too), ``declare_queryable``, liveliness ``declare_token`` and
``get`` whose key is built by :class:`common.keys.Keys` is one edge. A key held in an attribute
(``self.key = keys.ik_query``) is followed to its assignment; a service that takes part in lockstep
(``Participant``, common/lockstep_link.py) gets that module's edges under its own name.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from common.docs import regenerate, with_block
from common.keys import Keys

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "architecture.md"
BEGIN = "<!-- BEGIN GENERATED: python -m tools.architecture -->"
END = "<!-- END GENERATED -->"
PROCESSES = ("sim", "perception", "safety", "planner", "ik", "recorder", "viz", "app")
"""The services that run as processes on the bus, in the order of the data flow."""

_CALLS = {
    "declare_publisher": "publishes",
    "declare_subscriber": "reads",
    "declare_queryable": "serves",
    "declare_token": "tokens",
    "get": "asks",
}
_SHARED = {"Participant": REPO / "common" / "lockstep_link.py"}
"""Classes of common/ that declare keys for the service that makes one, and where."""
_KEY_FUNCTIONS = {"ik_answers": ("asks", 1)}
"""Functions of common/ that use a key they are given, for what, and at which argument."""
KINDS = ("publishes", "reads", "serves", "asks", "tokens", "watches")

_KEYS = Keys()
_PROPERTIES = {name for name, v in vars(Keys).items() if isinstance(v, property)}
_METHODS = {name for name, v in vars(Keys).items() if callable(v) and not name.startswith("_")}


@dataclass(frozen=True, slots=True, order=True)
class Edge:
    service: str
    kind: str  # one of KINDS
    key: str  # the key expression, <name> where a chunk is chosen at run time


def _constants(tree: ast.AST) -> dict[str, str]:
    """Module-level NAME = "text" assignments (SERVICE = "planner")."""
    out = {}
    for node in getattr(tree, "body", []):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            out.update({t.id: node.value.value for t in node.targets if isinstance(t, ast.Name)})
    return out


def _attributes(tree: ast.AST) -> dict[str, ast.expr]:
    """``self.<name> = <expr>`` assignments anywhere in the module, by name."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self":
                    out[t.attr] = node.value
    return out


def _loops(tree: ast.AST) -> dict[str, list[ast.expr]]:
    """``for <name> in (a, b, ...)`` (statements and comprehensions): the name's values, by name."""
    out: dict[str, list[ast.expr]] = {}
    for node in ast.walk(tree):
        if not isinstance(node, (ast.For, ast.comprehension)):
            continue
        if isinstance(node.target, ast.Name) and isinstance(node.iter, (ast.Tuple, ast.List)):
            out.setdefault(node.target.id, []).extend(node.iter.elts)
    return out


def _keys(
    expr: ast.expr, consts: dict[str, str], attrs: dict[str, ast.expr], loops: dict[str, list[ast.expr]]
) -> list[str]:
    """The key expressions ``expr`` builds with Keys (a loop variable: each of its values)."""
    if isinstance(expr, ast.Name) and expr.id in loops:
        return [k for e in loops[expr.id] if (k := _key(e, consts, attrs)) is not None]
    key = _key(expr, consts, attrs)
    return [] if key is None else [key]


def _key(expr: ast.expr, consts: dict[str, str], attrs: dict[str, ast.expr], depth: int = 0) -> str | None:
    """The key expression ``expr`` builds with Keys, or None when it builds none."""
    if isinstance(expr, ast.Attribute) and expr.attr in _PROPERTIES:
        return str(getattr(_KEYS, expr.attr))
    if isinstance(expr, ast.Call) and isinstance(expr.func, ast.Attribute) and expr.func.attr in _METHODS:
        args = []
        for a in expr.args:
            if isinstance(a, ast.Constant) and isinstance(a.value, str):
                args.append(a.value)
            elif isinstance(a, ast.Name) and a.id in consts:
                args.append(consts[a.id])
            else:
                args.append(f"<{ast.unparse(a).split('.')[-1]}>")
        try:
            return str(getattr(_KEYS, expr.func.attr)(*args))
        except Exception:  # noqa: BLE001 - a placeholder the key's own check refuses: name the chunk instead
            return str(getattr(_KEYS, expr.func.attr)("x")).replace("/x", "/<" + args[0].strip("<>") + ">")
    if isinstance(expr, ast.Attribute) and isinstance(expr.value, ast.Name) and expr.value.id == "self" and depth < 3:
        held = attrs.get(expr.attr)
        return None if held is None else _key(held, consts, attrs, depth + 1)
    return None


def _edges_of(path: Path, service: str, package: dict[str, str] | None = None) -> tuple[set[Edge], set[str]]:
    """The edges one module declares, and the shared classes of common/ it makes; ``package``: the module-level
    string constants of its service's package (a node names keys with SERVICE from its core)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    consts, attrs, loops = (package or {}) | _constants(tree), _attributes(tree), _loops(tree)
    edges, shared = set(), set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        if isinstance(node.func, ast.Name) and node.func.id in _SHARED:
            shared.add(node.func.id)
        if isinstance(node.func, ast.Name) and node.func.id in _KEY_FUNCTIONS:
            kind, at = _KEY_FUNCTIONS[node.func.id]
            if len(node.args) > at:
                edges |= {Edge(service, kind, k) for k in _keys(node.args[at], consts, attrs, loops)}
            continue
        if not isinstance(node.func, ast.Attribute) or node.func.attr not in _CALLS or not node.args:
            continue
        kind = _CALLS[node.func.attr]
        on = node.func.value
        if kind == "asks" and "session" not in ast.unparse(on):
            continue  # a dict's get, not a Zenoh query
        liveliness = isinstance(on, ast.Call) and isinstance(on.func, ast.Attribute) and on.func.attr == "liveliness"
        if liveliness and kind == "reads":
            kind = "watches"
        edges |= {Edge(service, kind, k) for k in _keys(node.args[0], consts, attrs, loops)}
    return edges, shared


def edges() -> list[Edge]:
    """Every edge of every process, sorted."""
    out: set[Edge] = set()
    for service in PROCESSES:
        paths = sorted((REPO / "services" / service).rglob("*.py"))
        package: dict[str, str] = {}
        for path in paths:
            package |= _constants(ast.parse(path.read_text(encoding="utf-8")))
        for path in paths:
            found, shared = _edges_of(path, service, package)
            out |= found
            for name in shared:
                common, _ = _edges_of(_SHARED[name], service)
                out |= common
    return sorted(out)


def _node(key: str) -> str:
    return "k_" + "".join(c if c.isalnum() else "_" for c in key)


def render_block() -> str:
    """The generated part of docs/architecture.md: the picture and the table."""
    all_edges = edges()
    keys = sorted({e.key for e in all_edges})
    lines = ["```mermaid", "flowchart LR"]
    lines += [f"    {s}([{s}])" for s in PROCESSES]
    lines += [f'    {_node(k)}["{k}"]' for k in keys]
    arrows = {
        "publishes": "{s} --> {k}",
        "reads": "{k} --> {s}",
        "serves": "{k} -. serves .- {s}",
        "asks": "{s} -. asks .-> {k}",
        "tokens": "{s} -- token --> {k}",
        "watches": "{k} -. alive .-> {s}",
    }
    lines += ["    " + arrows[e.kind].format(s=e.service, k=_node(e.key)) for e in all_edges]
    lines += ["```", "", "| process | " + " | ".join(KINDS) + " |", "|---|" + "---|" * len(KINDS)]
    by: dict[tuple[str, str], list[str]] = defaultdict(list)
    for e in all_edges:
        by[(e.service, e.kind)].append(f"`{e.key}`")
    for s in PROCESSES:
        lines.append(f"| {s} | " + " | ".join(", ".join(by[(s, k)]) or "–" for k in KINDS) + " |")
    return "\n".join(lines)


def render(text: str) -> str:
    """``text`` with the block between the markers replaced by the current picture."""
    return with_block(text, DOC, BEGIN, END, render_block())


def main() -> int:
    return regenerate(DOC, render)


if __name__ == "__main__":
    sys.exit(main())
