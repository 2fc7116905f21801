"""Regenerate the generated part of docs/interfaces.md: ``python -m common.docs``.

The field tables come from the message classes themselves (common.messages),
so the document cannot drift from the code; a unit test checks it is current.
"""

from __future__ import annotations

import sys
from pathlib import Path

from common.messages import markdown_tables

DOC = Path(__file__).resolve().parents[1] / "docs" / "interfaces.md"
BEGIN = "<!-- BEGIN GENERATED: python -m common.docs -->"
END = "<!-- END GENERATED -->"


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
