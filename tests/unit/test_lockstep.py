"""common.lockstep: who the sim waits for, and when an acknowledgement counts (pure, no bus)."""

from __future__ import annotations

import pytest
import zenoh

from common.errors import ConfigError
from common.lockstep import CONSUMERS, EVERY, Acks, grid_ns, on_grid, upstream
from common.lockstep_link import output_tag, read_output_tag

T = "robot/trajectory"


def test_grid_is_a_whole_number_of_steps() -> None:
    """20 ms at 2 ms steps is the grid; 21 ms is refused with the reason."""
    assert grid_ns(0.02, 0.002) == 20_000_000
    assert on_grid(40_000_000, 20_000_000) and not on_grid(44_000_000, 20_000_000)
    with pytest.raises(ConfigError, match="whole number of sim.timestep"):
        grid_ns(0.021, 0.002)


def test_each_consumer_reads_only_consumers_before_it() -> None:
    """The safety monitor waits for perception, the planner for both, nobody for the planner or the recorder."""
    assert upstream("perception") == () and upstream("recorder") == ()
    assert upstream("safety") == ("perception",)
    assert set(upstream("planner")) == {"perception", "safety"}
    assert all(n not in upstream(c) for c in CONSUMERS for n in ("planner", "recorder"))
    with pytest.raises(ConfigError, match="unknown lockstep consumer"):
        upstream("viz")


def test_an_expected_consumer_is_waited_for_before_its_first_ack() -> None:
    """Started with the sim: missing at t=0 until it acknowledges; then covered up to its ack."""
    acks = Acks(expected=("planner",))
    acks.register({"planner"})
    assert acks.missing(0) == ["planner"] and acks.covered() == -1
    acks.ack("planner", 0)
    assert acks.missing(0) == [] and acks.missing(20) == ["planner"]


def test_a_late_joiner_counts_from_its_first_ack_and_a_leaver_is_forgotten() -> None:
    """A consumer that joins a running sim may have missed the state it would be waited for: not waited for yet."""
    acks = Acks()
    acks.register({"perception"})
    assert acks.missing(100) == [] and acks.covered() == EVERY
    acks.ack("perception", 120)
    assert acks.missing(140) == ["perception"]
    acks.register(set())
    assert acks.missing(140) == [] and "perception" not in acks.done


def test_an_ack_counts_only_once_its_outputs_have_arrived() -> None:
    """Zenoh may deliver the ack before the trajectory it vouches for: the reader waits for the trajectory."""
    acks = Acks(expected=("planner",), watched=(T,))
    acks.register({"planner"})
    acks.ack("planner", 0, {T: 0})  # its first word: nothing sent yet
    acks.ack("planner", 20, {T: 1})
    assert acks.missing(20) == ["planner"]  # the trajectory is not here yet
    acks.arrived(T, "planner", 1)
    assert acks.missing(20) == []


def test_outputs_a_reader_does_not_receive_are_not_waited_for() -> None:
    """The planner's ack counts safety statuses too; a reader that does not watch them does not wait for them."""
    acks = Acks(expected=("safety",), watched=(T,))
    acks.register({"safety"})
    acks.ack("safety", 0, {"safety/status": 5})
    assert acks.missing(0) == []


def test_a_first_ack_takes_what_was_sent_before_as_arrived() -> None:
    """A reader that joined late missed messages sent before; from the first ack on, each one must arrive."""
    acks = Acks(watched=(T,))
    acks.register({"planner"})
    acks.ack("planner", 100, {T: 7})  # 7 sent before this reader listened
    assert acks.covered() == 100
    acks.ack("planner", 120, {T: 8})
    assert acks.covered() == 100
    acks.arrived(T, "planner", 8)
    assert acks.covered() == 120


def test_an_output_that_came_before_the_first_ack_is_not_waited_for_again() -> None:
    """A reader joining while the consumer publishes: output 8, sent after the ack that vouches for 7, arrives
    first. Counted by number, the next ack (8) is taken at once; counted as arrivals since the first word, the
    reader would wait for ever for an eighth that had already come (the sim waits on the reader meanwhile)."""
    acks = Acks(watched=(T,))
    acks.register({"planner"})
    acks.arrived(T, "planner", 8)
    acks.ack("planner", 100, {T: 7})
    acks.ack("planner", 120, {T: 8})
    assert acks.covered() == 120


def test_only_the_senders_own_numbered_outputs_count() -> None:
    """Another sender's message on the key, or one of this sender's older numbers, vouches for nothing; a consumer
    that left and came back counts from its first word again."""
    acks = Acks(expected=("planner",), watched=(T,))
    acks.register({"planner"})
    acks.ack("planner", 0, {T: 2})
    acks.ack("planner", 20, {T: 3})
    acks.arrived(T, "safety", 3)
    acks.arrived(T, "planner", 1)
    assert acks.missing(20) == ["planner"]
    acks.arrived(T, "planner", 3)
    assert acks.missing(20) == []
    acks.register(set())
    acks.register({"planner"})  # restarted: its numbers start again
    acks.ack("planner", 40, {T: 1})
    acks.ack("planner", 60, {T: 2})
    assert acks.covered() == 40
    acks.arrived(T, "planner", 2)
    assert acks.covered() == 60


def test_among_limits_the_consumers_counted() -> None:
    """A reader counts only its upstream (the monitor: perception), whatever else is registered."""
    acks = Acks(among=upstream("safety"))
    acks.register({"perception", "planner", "recorder"})
    acks.ack("planner", 40)
    assert acks.registered == {"perception"} and "planner" not in acks.done


def test_a_lookahead_covers_a_reader_but_not_the_sims_barrier() -> None:
    """A consumer that promises nothing before a later time covers its readers up to it; the sim still waits for
    each acknowledgement; a later ack's word replaces the promise (a restarted camera promises less)."""
    acks = Acks(expected=("perception",))
    acks.register({"perception"})
    acks.ack("perception", 20, quiet_until_ns=53)
    assert acks.covered() == 52  # everything before 53 is in
    assert acks.missing(40) == ["perception"]  # the sim's barrier: its grid time still needs the ack
    acks.ack("perception", 40)  # no promise past its stamp
    assert acks.covered() == 40


def test_an_outputs_tag_names_its_sender_and_number() -> None:
    """The attachment round-trips; an untagged or malformed one reads as no tag (it vouches for nothing)."""
    assert read_output_tag(zenoh.ZBytes(output_tag("safety", 12))) == ("safety", 12)
    for bad in (None, zenoh.ZBytes(b"safety"), zenoh.ZBytes(b":3"), zenoh.ZBytes(b"safety:-1"), zenoh.ZBytes(b"\xff")):
        assert read_output_tag(bad) is None
