"""The services' SIGINT/SIGTERM handling: a signal always ends in a set stop event, never a hang."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator

import pytest

from common.cli import install_stop_handlers


@pytest.fixture
def restore_handlers() -> Iterator[None]:
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def test_a_signal_inside_stop_wait_does_not_deadlock(restore_handlers: None) -> None:
    """The handler runs where the main thread was, maybe inside ``stop.wait()`` holding the event's lock.

    Setting the event right there waits for that lock for ever (a sim hung on SIGINT in CI-like
    runs). Here a thread holds the lock as ``Event.wait`` does and runs the handler in that state."""
    stop = threading.Event()
    install_stop_handlers(stop)
    handler = signal.getsignal(signal.SIGINT)
    assert callable(handler)

    def interrupted_inside_wait() -> None:
        with stop._cond:  # type: ignore[attr-defined]  # what Event.wait holds around its checks
            handler(signal.SIGINT, None)

    t = threading.Thread(target=interrupted_inside_wait, daemon=True)
    t.start()
    t.join(2.0)
    assert not t.is_alive(), "the signal handler blocked on the stop event's lock"
    assert stop.wait(2.0), "the stop event was never set"


def test_a_second_signal_exits_at_once(restore_handlers: None) -> None:
    stop = threading.Event()
    install_stop_handlers(stop)
    handler = signal.getsignal(signal.SIGTERM)
    assert callable(handler)
    handler(signal.SIGTERM, None)
    assert stop.wait(2.0)
    with pytest.raises(SystemExit) as exc:
        handler(signal.SIGINT, None)
    assert exc.value.code == 130
