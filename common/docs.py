"""Regenerate the generated part of docs/interfaces.md: ``python -m common.docs``.

The field tables come from the message classes themselves (common.messages),
so the document cannot drift from the code; a unit test checks it is current.
"""

from __future__ import annotations

import dataclasses
import sys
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


def render(text: str) -> str:
    """``text`` with the block between the markers replaced by the current tables."""
    head, sep, rest = text.partition(BEGIN)
    if not sep or END not in rest:
        raise ValueError(f"{DOC} lacks the markers {BEGIN!r} ... {END!r}")
    _, _, tail = rest.partition(END)
    return f"{head}{BEGIN}\n\n{markdown_tables()}\n{END}{tail}"


def main() -> int:
    text = DOC.read_text(encoding="utf-8")
    new = render(text)
    if new != text:
        DOC.write_text(new, encoding="utf-8")
        print(f"updated {DOC}")
    else:
        print(f"{DOC} is up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
