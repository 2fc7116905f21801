"""The sequencer's state machine: a full cycle, pause/resume, abort home, failures, faults, and safety that wins."""

from __future__ import annotations

from services.planner.sequencer import (
    Abort,
    Cancel,
    Execute,
    Fault,
    Hold,
    Home,
    Pause,
    Resume,
    ReturnHome,
    Safety,
    SegmentDone,
    SegmentFailed,
    Sequencer,
    Start,
    State,
    transition,
)

N = 8


def test_a_cycle_executes_every_waypoint_in_order_then_is_done() -> None:
    """start -> Execute(0) .. Execute(7), each after the previous is done; then done with 8 reached."""
    tr = transition(Sequencer(n_waypoints=N), Start(cycles=1))
    assert tr.accepted and tr.seq.state is State.RUNNING and tr.commands == (Execute(0),)
    seq = tr.seq
    for i in range(1, N):
        tr = transition(seq, SegmentDone())
        assert tr.commands == (Execute(i),)
        seq = tr.seq
    tr = transition(seq, SegmentDone())
    assert tr.seq.state is State.DONE and tr.seq.reached == N and tr.commands == ()


def test_two_cycles_restart_at_the_first_waypoint() -> None:
    """--cycles 2: after the last waypoint the next cycle starts at waypoint 0."""
    seq = transition(Sequencer(n_waypoints=2), Start(cycles=2)).seq
    seq = transition(seq, SegmentDone()).seq
    tr = transition(seq, SegmentDone())
    assert tr.seq.cycle == 2 and tr.seq.index == 0 and tr.commands == (Execute(0),)


def test_pause_holds_and_resume_replans_the_same_waypoint() -> None:
    """pause cancels the segment and holds; resume plans the same waypoint again from where the arm is."""
    seq = transition(transition(Sequencer(n_waypoints=N), Start(cycles=1)).seq, SegmentDone()).seq
    tr = transition(seq, Pause())
    assert tr.seq.state is State.PAUSED and tr.commands == (Cancel(), Hold("paused"))
    tr = transition(tr.seq, Resume())
    assert tr.seq.state is State.RUNNING and tr.commands == (Execute(1),)


def test_abort_returns_home_slowly_then_is_aborted() -> None:
    """abort cancels, holds and returns home; when home it reports aborted with the reason."""
    seq = transition(Sequencer(n_waypoints=N), Start(cycles=1)).seq
    tr = transition(seq, Abort())
    assert tr.seq.state is State.RETURNING and tr.commands == (Cancel(), Hold("abort"), ReturnHome())
    tr = transition(tr.seq, SegmentDone())
    assert tr.seq.state is State.ABORTED and "home" in tr.seq.reason


def test_a_failed_segment_stops_the_cycle_with_its_reason() -> None:
    """An IK timeout (or a rejection) aborts the cycle with the reason and holds the arm."""
    seq = transition(Sequencer(n_waypoints=N), Start(cycles=1)).seq
    tr = transition(seq, SegmentFailed("ik/query did not answer within 3 s"))
    assert tr.seq.state is State.ABORTED and tr.seq.reason == "ik/query did not answer within 3 s"
    assert tr.commands == (Hold("ik/query did not answer within 3 s"),)


def test_safety_wins_and_needs_ok_and_a_new_start() -> None:
    """A trip aborts with 'safety' and sends nothing (no hold: the safety service holds); start waits for ok."""
    seq = transition(Sequencer(n_waypoints=N), Start(cycles=1)).seq
    tr = transition(seq, Safety(ok=False, reason="tripped: tracking 9 N"))
    assert tr.seq.state is State.ABORTED and tr.seq.reason == "safety: tripped: tracking 9 N"
    assert tr.commands == (Cancel(),)
    refused = transition(tr.seq, Start(cycles=1))
    assert not refused.accepted and "reset" in refused.message
    ok = transition(tr.seq, Safety(ok=True))
    assert ok.seq.state is State.ABORTED and ok.commands == ()  # no restart by itself
    assert transition(ok.seq, Start(cycles=1)).commands == (Execute(0),)
    late = transition(tr.seq, SegmentDone())  # a cancelled segment's report changes nothing
    assert late.seq == tr.seq and late.commands == ()


def test_require_safety_refuses_a_start_before_any_verdict() -> None:
    """With require_safety, no start until a safety 'ok' has been seen."""
    tr = transition(Sequencer(n_waypoints=N, require_safety=True), Start(cycles=1))
    assert not tr.accepted and "require_safety" in tr.message
    seq = transition(Sequencer(n_waypoints=N, require_safety=True), Safety(ok=True)).seq
    assert transition(seq, Start(cycles=1)).accepted


def test_commands_out_of_place_are_refused_with_a_message() -> None:
    """pause/resume/abort when nothing runs, and start while running, are refused and change nothing."""
    idle = Sequencer(n_waypoints=N)
    for event, text in ((Pause(), "nothing to pause"), (Resume(), "nothing to resume"), (Abort(), "nothing to abort")):
        tr = transition(idle, event)
        assert not tr.accepted and text in tr.message and tr.seq == idle
    running = transition(idle, Start(cycles=1)).seq
    tr = transition(running, Start(cycles=1))
    assert not tr.accepted and "already running" in tr.message
    assert not transition(idle, Start(cycles=0)).accepted


def test_a_preemption_by_the_safety_hold_is_reported_as_safety() -> None:
    """When the safety hold preempts a segment before the trip arrives, the reason becomes 'safety'."""
    seq = transition(Sequencer(n_waypoints=N), Start(cycles=1)).seq
    seq = transition(seq, SegmentFailed("preempted by safety-hold-1 (hold commanded by safety)", preempted=True)).seq
    tr = transition(seq, Safety(ok=False, reason="tripped: momentum 12 N"))
    assert tr.seq.state is State.ABORTED and tr.seq.reason == "safety: tripped: momentum 12 N"
    assert tr.commands == ()


def test_the_cause_of_a_failure_is_its_type_not_its_wording() -> None:
    """A failure of ours whose text happens to say 'preempted' keeps its reason when the trip comes after it."""
    seq = transition(Sequencer(n_waypoints=N), Start(cycles=1)).seq
    seq = transition(seq, SegmentFailed("preempted planning budget exceeded")).seq
    tr = transition(seq, Safety(ok=False, reason="tripped"))
    assert tr.seq.reason == "preempted planning budget exceeded" and tr.seq.safety is False
    restarted = transition(transition(tr.seq, Safety(ok=True)).seq, Start(cycles=1)).seq
    assert restarted.preempted is False


def test_home_from_rest_returns_slowly_then_is_idle() -> None:
    """'return home' (the feeding app's caregiver button) after a stop: ReturnHome, then idle with the arm home."""
    seq = transition(transition(Sequencer(n_waypoints=N, safety=True), Start(cycles=1)).seq, Abort()).seq
    seq = transition(seq, SegmentDone()).seq  # the abort's return
    assert seq.state is State.ABORTED
    tr = transition(seq, Home())
    assert tr.accepted and tr.seq.state is State.RETURNING and tr.commands == (ReturnHome(),)
    done = transition(tr.seq, SegmentDone()).seq
    assert done.state is State.IDLE and "home" in done.reason


def test_home_is_refused_while_moving_or_tripped() -> None:
    running = transition(Sequencer(n_waypoints=N, safety=True), Start(cycles=1)).seq
    tr = transition(running, Home())
    assert not tr.accepted and tr.commands == () and "pause or abort" in tr.message
    tripped = transition(Sequencer(n_waypoints=N), Safety(ok=False, reason="tripped"))
    tr = transition(tripped.seq, Home())
    assert not tr.accepted and "reset" in tr.message


def test_a_fault_cancels_and_holds_from_any_state_and_latches_until_start_or_home() -> None:
    """A planner fault cancels what runs and holds, whatever the state (tripped: the safety service holds); it
    stays fault, late reports and pause/resume/abort change nothing, and only a start or home moves again."""
    why = "planner fault: RuntimeError: boom (the traceback is in the planner's log)"
    running = transition(Sequencer(n_waypoints=N, safety=True), Start(cycles=1)).seq
    for seq in (running, transition(running, Pause()).seq, transition(running, Abort()).seq, Sequencer(n_waypoints=N)):
        tr = transition(seq, Fault(why))
        assert tr.accepted and tr.seq.state is State.FAULT and tr.seq.reason == why
        assert tr.commands == (Cancel(), Hold(why))
    fault = transition(running, Fault(why)).seq
    for event in (SegmentDone(), SegmentFailed("late"), Pause(), Resume(), Abort()):
        assert transition(fault, event).seq == fault and transition(fault, event).commands == ()
    assert transition(fault, Start(cycles=1)).commands == (Execute(0),)
    assert transition(fault, Home()).commands == (ReturnHome(),)
    tripped = transition(running, Safety(ok=False, reason="tripped")).seq
    assert transition(tripped, Fault(why)).commands == (Cancel(),)
