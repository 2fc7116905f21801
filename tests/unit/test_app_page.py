"""The feeding app's page and words (issue 16): plain words from the statuses, no stale 'ok', WCAG AA colours,
and every command checked before anything is sent (services/app; no browser, no bus)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import zenoh

from common.messages import PlannerStatus, SafetyStatus
from services.app.__main__ import build_parser, open_bus
from services.app.bridge import Reply
from services.app.web import ACTIONS, page_html, run_action
from services.app.words import STALE_S, Inputs, view

PAGE = Path(__file__).resolve().parents[2] / "services" / "app" / "page"


def planner(**kw: object) -> PlannerStatus:
    base = dict(
        stamp_ns=1,
        state="running",
        strategy="hybrid",
        cycle=1,
        cycles=1,
        index=4,
        waypoint="near_person",
        phase="approach",
        mode="lin",
        progress=0.42,
        reached=4,
        reached_position_error=0.0,
        reached_orientation_error=0.0,
        reason="",
    )
    base.update(kw)
    return PlannerStatus(**base)  # type: ignore[arg-type]


def safety(state: str = "ok", reason: str = "") -> SafetyStatus:
    return SafetyStatus(
        stamp_ns=1,
        seq=1,
        state=state,
        estimator="tracking",
        force_n=1.0,
        filtered_n=1.2,
        threshold_n=6.0,
        phase="approach",
        gain=1.0,
        reason=reason,
    )


def test_the_robot_in_plain_words() -> None:
    v = view(Inputs(planner(), 0.1, safety(), 0.05))
    assert v["robot"] == "Taking a bite: coming up to your mouth (42 %)"
    assert v["safety"] == "ok" and v["force_estimated"] == 1.2 and v["force_threshold"] == 6.0
    waiting = view(Inputs(planner(waiting="for the person to face the spoon: turned 50° away"), 0.1))
    assert waiting["robot"].startswith("Waiting for you: for the person to face the spoon")


def test_a_trip_says_why() -> None:
    v = view(
        Inputs(
            planner(state="aborted", reason="safety: tripped: momentum"), 0.1, safety("tripped", "momentum 9 N"), 0.1
        )
    )
    assert v["safety"] == "stopped" and "momentum 9 N" in v["safety_text"] and v["robot"].startswith("Stopped")


def test_a_planner_fault_reads_as_a_fault_not_as_ready() -> None:
    """A planner in fault says it holds still and why, never 'Ready. Press Next bite'."""
    v = view(Inputs(planner(state="fault", reason="planner fault: RuntimeError: boom"), 0.1, safety(), 0.05))
    assert v["robot"].startswith("The robot has a fault and holds still (planner fault: RuntimeError: boom)")
    assert "Next bite" not in v["robot"]


@pytest.mark.parametrize("age", [None, STALE_S + 0.01])
def test_nothing_old_reads_ok(age: float | None) -> None:
    v = view(Inputs(planner(), age, safety(), age))
    assert v["safety"] == "unknown" and "unknown" in v["safety_text"] and "unknown" in v["robot"]
    assert v["force_estimated"] is None and v["progress"] is None


def _luminance(hex_colour: str) -> float:
    rgb = [int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)]
    lin = [c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb]
    return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]


def contrast(a: str, b: str) -> float:
    """WCAG 2.1 contrast ratio of two #rrggbb colours."""
    la, lb = sorted((_luminance(a), _luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def test_colours_meet_wcag_aa() -> None:
    css = (PAGE / "app.css").read_text()
    v = dict(re.findall(r"--([a-z-]+):\s*(#[0-9a-fA-F]{6})", css))
    text_pairs = [
        ("text", "page"),
        ("text", "panel"),
        ("button-text", "button"),
        ("stop-text", "stop"),
        ("scan-text", "scan"),
        ("ok-text", "ok"),
        ("alert-text", "alert"),
        ("unknown-text", "unknown"),
    ]
    for fg, bg in text_pairs:
        assert contrast(v[fg], v[bg]) >= 4.5, f"{fg} on {bg}: {contrast(v[fg], v[bg]):.2f} < 4.5 (WCAG 1.4.3)"
    for ring_on in ("page", "panel", "scan"):  # focus and scan rings, non-text contrast (WCAG 1.4.11)
        assert contrast(v["ring"], v[ring_on]) >= 3.0
    assert contrast("#777777", "#ffffff") < 4.5  # the check can fail


def test_every_control_is_a_large_button_and_state_changes_are_announced() -> None:
    html = (PAGE / "index.html").read_text()
    assert 'id="robot" class="big" aria-live="polite"' in html and 'id="safety"' in html
    assert re.search(r'id="safety"[^>]*aria-live="assertive"', html)
    assert len(re.findall(r"<button ", html)) == 12  # ten controls and the dialog's two
    css = (PAGE / "app.css").read_text()
    assert re.search(r"button \{[^}]*min-height: 3\.2rem", css)  # 64 px at 20 px/rem: above WCAG 2.5.5's 44 px


class FakeBridge:
    def __init__(self) -> None:
        self.sent: list[tuple[str, dict[str, object]]] = []

    def planner(self, command: str, **fields: object) -> Reply:
        self.sent.append((command, fields))
        return Reply(True, command)

    def inputs(self) -> Inputs:
        return Inputs(planner(state="paused"), 0.1)

    def reset(self, password: str | None = None) -> Reply:
        self.sent.append(("reset", {} if password is None else {"password": password}))
        return Reply(True, "reset")


def test_commands_are_checked_before_anything_is_sent() -> None:
    b = FakeBridge()
    assert not run_action(b, {"do": "reset"}).ok and b.sent == []  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown action"):
        run_action(b, {"do": "fly"})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="must be a number"):
        run_action(b, {"do": "speed", "value": "fast"})  # type: ignore[arg-type]
    assert b.sent == []
    run_action(b, {"do": "home"})  # type: ignore[arg-type]
    run_action(b, {"do": "reset", "confirmed": True})  # type: ignore[arg-type]
    run_action(b, {"do": "distance", "value": 0.03})  # type: ignore[arg-type]
    run_action(b, {"do": "reset", "confirmed": True, "password": "pw"})  # type: ignore[arg-type]
    run_action(b, {"do": "reset", "confirmed": True, "password": 7})  # type: ignore[arg-type]
    assert b.sent == [
        ("abort", {}),  # paused: home is an abort
        ("reset", {}),
        ("set", {"mouth_distance": 0.03}),
        ("reset", {"password": "pw"}),
        ("reset", {}),  # not a string: no password (the bridge refuses it in secure mode)
    ]
    assert set(ACTIONS) == {"bite", "pause", "resume", "stop", "home", "reset", "speed", "distance"}


@pytest.mark.parametrize("open_bus", [False, True])
def test_the_page_warns_of_the_open_bus_at_its_top_only_on_it(open_bus: bool) -> None:
    """On the open bus the page's first element is a visible alert saying that anyone on the bus can move the arm;
    otherwise that element is hidden."""
    html = page_html(open_bus=open_bus)
    body = html.split("<body>", 1)[1]
    first = re.search(r"<(p|header|main)\b[^>]*>", body)
    assert first is not None and 'id="open-bus"' in first.group(0) and 'role="alert"' in first.group(0)
    assert ("hidden" in first.group(0)) is not open_bus
    assert "Any process that can reach the bus can move the arm" in body
    css = (PAGE / "app.css").read_text()
    assert re.search(r"\.open-bus \{[^}]*background: var\(--alert\);[^}]*color: var\(--alert-text\)", css)


@pytest.mark.parametrize(
    ("argv", "credential", "why"),
    [
        ([], False, "the app's session has no credential"),
        (["--insecure"], True, "--insecure"),
        ([], True, ""),
    ],
)
def test_the_app_calls_the_bus_open_when_told_or_when_it_has_no_credential(
    argv: list[str], credential: bool, why: str
) -> None:
    """--insecure (the demo's open bus), or a session config with no user and password, makes the app warn."""
    conf = zenoh.Config()
    if credential:
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": "app", "password": "pw"}))
    reason = open_bus(build_parser().parse_args(argv), conf)
    assert reason.startswith(why) and bool(reason) is bool(why)
