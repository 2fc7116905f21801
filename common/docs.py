"""Regenerate the generated part of docs/interfaces.md: ``python -m common.docs``.

The field tables come from the message classes themselves (common.messages),
so the document cannot drift from the code; a unit test checks it is current.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

from common.messages import message_types

DOMAINS = ("robot", "base", "ik", "safety", "person", "planner", "recorder", "lockstep")
"""The modules of common.messages in the order their tables appear (each in the order its classes are defined)."""
DOC = Path(__file__).resolve().parents[1] / "docs" / "interfaces.md"
BEGIN = "<!-- BEGIN GENERATED: python -m common.docs -->"
END = "<!-- END GENERATED -->"


def markdown_tables() -> str:
    """Field tables of every message, for docs/interfaces.md."""
    out: list[str] = []
    for name, cls in sorted(message_types().items(), key=lambda kv: DOMAINS.index(kv[1].__module__.rsplit(".", 1)[-1])):
        out.append(f"### {name} (v{cls.VERSION})\n")
        out.append((cls.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ") + "\n")
        out.append("| field | type | unit | meaning |")
        out.append("|---|---|---|---|")
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            md = f.metadata
            kind = md["kind"]
            if kind == "floats":
                t = f"float[{md['length'] or 'N'}]" + ("?" if md["optional"] else "")
            elif kind == "strs":
                t = f"string[{md['length'] or 'N'}]"
            elif kind == "msgs":
                t = f"{md['item']}[]"
            elif kind == "str" and md["choices"]:
                t = "enum " + "\\|".join(md["choices"])
            else:
                t = {"int": "int", "float": "float", "str": "string", "bool": "bool"}[kind]
            opt = "" if f.default is dataclasses.MISSING else " (optional)"
            out.append(f"| `{f.name}` | {t}{opt} | {md['unit']} | {md['doc']} |")
        out.append("")
    return "\n".join(out)


def with_block(text: str, doc: Path, begin: str, end: str, block: str) -> str:
    """``text`` (of ``doc``) with what stands between the markers ``begin`` and ``end`` replaced by ``block``."""
    head, sep, rest = text.partition(begin)
    if not sep or end not in rest:
        raise ValueError(f"{doc} lacks the markers {begin!r} ... {end!r}")
    _, _, tail = rest.partition(end)
    return f"{head}{begin}\n\n{block.rstrip(chr(10))}\n\n{end}{tail}"


def regenerate(doc: Path, render: Callable[[str], str]) -> int:
    """Write ``render(doc's text)`` to ``doc`` where it differs, and say which; the exit code (0)."""
    text = doc.read_text(encoding="utf-8")
    new = render(text)
    if new != text:
        doc.write_text(new, encoding="utf-8")
        print(f"updated {doc}")
    else:
        print(f"{doc} is up to date")
    return 0


def render(text: str) -> str:
    """``text`` with the block between the markers replaced by the current tables."""
    return with_block(text, DOC, BEGIN, END, markdown_tables())


def main() -> int:
    return regenerate(DOC, render)


if __name__ == "__main__":
    sys.exit(main())
