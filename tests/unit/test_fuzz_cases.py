"""The fuzz case generators (tests/fuzz/cases.py): seeded, and every case really is one its receivers refuse."""

from __future__ import annotations

import re

import pytest

from common.errors import MessageError
from common.keys import Keys
from common.messages import JOINT_NAMES, decode_any
from tests.fuzz.cases import (
    BACK_MIN_NS,
    FAR_JOINT_RAD,
    HUGE_BYTES,
    HUGE_EVERY,
    TARGETS,
    Case,
    Context,
    Target,
    categories,
    stream,
)
from tests.support import REPO

CTX = Context(
    q=(-1.57, -1.9, 2.3, -1.9, -1.57, 0.0),
    lower=(-6.28, -6.28, -3.14, -6.28, -6.28, -6.28),
    upper=(6.28, 6.28, 3.14, 6.28, 6.28, 6.28),
    stamps={
        "robot/joint_states": 20_000_000_000,
        "sim/status": 20_000_000_000,
        "sim/truth/head": 20_000_000_000,
        "perception/person": 19_940_000_000,
    },
)


def cases(target: Target, n: int = 2 * HUGE_EVERY, seed: int = 0) -> list[Case]:
    return list(stream(target, n, seed, lambda: CTX))


def test_every_target_is_a_key_of_the_contract() -> None:
    """Every target names a key common.keys builds, and together they are every input the services declare."""
    keys = Keys()
    assert {t.key(keys) for t in TARGETS} == {
        keys.joint_states,
        keys.trajectory,
        keys.holder,
        keys.stop,
        keys.safety_trajectory,
        keys.sim_status,
        keys.safety_status,
        keys.scene_command,
        keys.truth_head,
        keys.person,
        keys.ik_query,
        keys.ik_fk,
        keys.planner_control,
        keys.safety_reset,
    }
    assert all(t.key(keys) == t.name for t in TARGETS)


def test_the_fuzzer_covers_every_key_a_service_declares() -> None:
    """Every subscriber and queryable the five input-taking services declare is a fuzz target (a new one fails here)."""
    declared = set()
    for service in ("sim", "perception", "ik", "planner", "safety"):
        text = (REPO / "services" / service / "node.py").read_text()
        declared |= set(re.findall(r"declare_(?:subscriber|queryable)\(\s*keys\.(\w+)", text))
    # The sim's liveliness subscriber: a token carries no payload to fuzz (the trust gate's tests cover strangers).
    # The lockstep acknowledgements are declared only with --lockstep (a wildcard of one key per consumer): their
    # bad input is tested in tests/integration/test_lockstep.py.
    assert "safety_alive_any" in declared
    assert declared - {"safety_alive_any", "lockstep_ack_any", "lockstep_consumer_any"} == {
        t.attribute for t in TARGETS
    }


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.name)
def test_same_seed_same_cases(target: Target) -> None:
    """One seed gives the same bytes; another seed gives other bytes."""
    a, b, c = cases(target, 40), cases(target, 40), cases(target, 40, seed=1)
    assert [x.payload for x in a] == [x.payload for x in b]
    assert [x.payload for x in a] != [x.payload for x in c]


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.name)
def test_every_category_in_turn_and_huge_ones(target: Target) -> None:
    """Each applicable category comes in turn; one case in HUGE_EVERY is a 10 MiB payload."""
    got = cases(target)
    huge = [c for c in got if c.category == "huge"]
    assert len(huge) == 2 and all(len(c.payload) >= HUGE_BYTES for c in huge)
    assert {c.category for c in got} == {*categories(target), "huge"}
    assert set(target.semantic) <= set(categories(target))


@pytest.mark.parametrize("target", TARGETS, ids=lambda t: t.name)
def test_malformed_cases_do_not_decode(target: Target) -> None:
    """A case outside the target's semantic categories is refused by the contract itself, with a MessageError."""
    for case in cases(target):
        if case.category in target.semantic:
            continue
        assert case.rejected_by == target.receivers
        if target.message is None:  # safety/reset takes no payload: anything is refused
            assert case.payload
            continue
        with pytest.raises(MessageError):
            target.message.decode(case.payload)


@pytest.mark.parametrize("target", [t for t in TARGETS if t.semantic], ids=lambda t: t.name)
def test_semantic_cases_decode_and_are_wrong(target: Target) -> None:
    """A semantic case decodes (only a receiver's own check can refuse it) and says what its category says."""
    for case in cases(target):
        if case.category not in target.semantic:
            continue
        assert target.message is not None
        msg = target.message.decode(case.payload)
        d = msg.to_dict()
        stamp = CTX.stamps.get(target.name, 0)
        if case.category == "backwards_time":
            assert d["stamp_ns"] <= stamp - BACK_MIN_NS
        elif case.category == "far_away":
            flat = [abs(v) for v in _numbers(d)]
            assert max(flat) > 5000.0
        elif case.category == "unknown_joint":
            names = d.get("name") or d.get("joint_names")
            assert tuple(names) != JOINT_NAMES
        if target.kind == "query":
            assert case.answer == ("error" if case.rejected_by else "no")


def _numbers(value: object) -> list[float]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return [float(value)]
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return []


def test_joint_cases_are_out_of_limits_or_far() -> None:
    """Out-of-limits joint states leave the limits by >= 0.1 rad; far ones stay inside but move a joint >= 5 rad."""
    target = next(t for t in TARGETS if t.name == "robot/joint_states")
    seen = set()
    for case in cases(target, 400):
        if case.category not in ("out_of_limits", "far_from_current"):
            continue
        q = decode_any(case.payload).position  # type: ignore[attr-defined]
        over = max(max(lo - v, v - hi) for v, lo, hi in zip(q, CTX.lower, CTX.upper, strict=True))
        if case.category == "out_of_limits":
            assert over >= 0.1
        else:
            assert over < 0 and max(abs(a - b) for a, b in zip(q, CTX.q, strict=True)) >= FAR_JOINT_RAD
        seen.add(case.category)
    assert seen == {"out_of_limits", "far_from_current"}


def test_time_based_cases_need_a_live_stamp() -> None:
    """Without a stamp seen on the key, a time-based case is refused rather than built from a guess."""
    target = next(t for t in TARGETS if t.name == "sim/truth/head")
    empty = Context(q=CTX.q, lower=CTX.lower, upper=CTX.upper, stamps={})
    with pytest.raises(ValueError, match="no sim/truth/head stamp"):
        list(stream(target, 100, 0, lambda: empty))
