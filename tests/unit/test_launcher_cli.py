"""services/launcher/__main__.py: `feeding demo` is secure unless told --insecure (no process is started)."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.launcher.__main__ import build_parser, main


@pytest.mark.parametrize(
    ("argv", "insecure"),
    [(["demo"], False), (["demo", "--secure"], False), (["demo", "--insecure"], True), (["replicate"], False)],
)
def test_the_demo_is_secure_unless_told_insecure(argv: list[str], insecure: bool) -> None:
    """No option and --secure (kept as an alias) mean the secure deployment; only --insecure means the open bus."""
    args = build_parser().parse_args(argv)
    assert args.insecure is insecure and args.router is False


def test_secure_and_insecure_together_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """--secure --insecure is a contradiction argparse refuses, naming both."""
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["demo", "--secure", "--insecure"])
    assert exc.value.code == 2
    assert "--insecure: not allowed with argument --secure" in capsys.readouterr().err


def test_router_alone_is_refused_saying_to_add_insecure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--router without --insecure would be an open bus: exit 2 before anything is written, saying what to add."""
    assert main(["demo", "--router", "--runs", str(tmp_path / "runs")]) == 2
    assert "add --insecure for that, or leave --router out" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
