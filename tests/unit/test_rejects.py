"""The decode-or-report step every node starts a callback with (common/rejects.py)."""

from __future__ import annotations

import logging

import pytest

from common.messages import ErrorReport, JointState, SimStatus
from common.rejects import Rejects
from tests.unit.test_messages import joint_state


class _Publisher:
    """What Rejects needs of a Zenoh publisher: put (the payloads are kept to be read back)."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(payload)


def _rejects(pub: _Publisher, **kw: object) -> Rejects:
    return Rejects(pub, "planner", lambda: 42, logging.getLogger("test.rejects"), **kw)  # type: ignore[arg-type]


def test_a_payload_that_decodes_is_returned_and_nothing_is_reported() -> None:
    pub = _Publisher()
    js = joint_state()
    assert _rejects(pub).decoded(JointState, js.encode(), "robot/joint_states", "bad joint state") == js
    assert pub.sent == []


def test_a_payload_that_does_not_decode_is_reported_with_the_key_the_reason_and_its_size(
    caplog: pytest.LogCaptureFixture,
) -> None:
    pub = _Publisher()
    wrong = joint_state().encode()  # a JointState where a SimStatus is expected
    with caplog.at_level(logging.WARNING, logger="test.rejects"):
        assert _rejects(pub).decoded(SimStatus, wrong, "sim/status", "bad sim status ignored") is None
    (report,) = (ErrorReport.decode(p) for p in pub.sent)
    assert report.service == "planner" and report.key == "sim/status" and report.stamp_ns == 42
    assert report.reason.startswith("bad sim status ignored: ") and report.received_bytes == len(wrong)
    assert "sim/status: bad sim status ignored" in caplog.text


def test_a_report_goes_out_as_given_and_comes_back_for_a_reply(caplog: pytest.LogCaptureFixture) -> None:
    pub = _Publisher()
    with caplog.at_level(logging.WARNING, logger="test.rejects"):
        out = _rejects(pub, log_format="rejected input on %s: %s").report("ik/fk", "no", 3, stamp_ns=7)
    assert ErrorReport.decode(pub.sent[0]) == out and out.stamp_ns == 7 and out.received_bytes == 3
    assert "rejected input on ik/fk: no" in caplog.text
