"""docs/architecture.md's picture of the processes and keys is generated from the code and current."""

from __future__ import annotations

from common.keys import Keys
from tools.architecture import DOC, Edge, edges, render

KEYS = Keys()


def test_the_picture_in_docs_is_current() -> None:
    """docs/architecture.md holds what the services' code declares (run python -m tools.architecture)."""
    text = DOC.read_text(encoding="utf-8")
    assert render(text) == text, "docs/architecture.md is stale: run python -m tools.architecture"


def test_the_picture_holds_the_stack_s_main_flows() -> None:
    """The reader finds the edges every cycle depends on, and none the rules forbid."""
    found = set(edges())
    for edge in (
        Edge("sim", "publishes", KEYS.joint_states),
        Edge("planner", "publishes", KEYS.trajectory),
        Edge("sim", "reads", KEYS.trajectory),
        Edge("safety", "publishes", KEYS.safety_status),
        Edge("sim", "reads", KEYS.safety_status),
        Edge("sim", "watches", KEYS.safety_alive_any),
        Edge("ik", "serves", KEYS.ik_query),
        Edge("planner", "asks", KEYS.ik_query),  # through the attribute the IK client keeps it in
        Edge("planner", "asks", KEYS.ik_fk),  # through common.session.ik_answers
        Edge("perception", "reads", KEYS.truth_head),
        Edge("viz", "reads", KEYS.joint_states),  # one of a loop's keys
        Edge("safety", "tokens", KEYS.lockstep_consumer("x").replace("/x", "/<name>")),  # chosen at run time
    ):
        assert edge in found, edge
    truth = KEYS.truth_any.removesuffix("/**")
    for e in found:
        if e.service in ("safety", "planner") and e.kind in ("reads", "watches"):
            assert not e.key.startswith(truth) and e.key != KEYS.everything, e
