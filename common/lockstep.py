"""Lockstep co-simulation (issue 14 req. 4): the sim advances only as far as its consumers have judged.

Everyone works on one grid of sim time, ``period_ns`` (``[sim.lockstep] period_s``, 20 ms: the
safety monitor's heartbeat period). A consumer registers with a liveliness token
(``sim/lockstep/consumer/<name>``) and, once it has taken every input stamped up to a grid time
and published everything it had to say about it, acknowledges that time
(``sim/lockstep/ack/<name>``, a :class:`common.messages.LockstepAck`, sent after its outputs on
the same session and priority, so that a reader gets the outputs first).

* The sim, at each grid time, has published the state of that time; it waits until every
  registered consumer has acknowledged it, then takes the commands that came meanwhile (all of
  them at that sim time) and steps on to the next grid time.
* A consumer that reads another consumer's outputs (the monitor reads the perception stand-in's
  frames; the planner reads those and the monitor's verdicts) judges a grid time only once that
  one has acknowledged it. One grid step is thus one fixed sequence,
  sim -> perception -> safety -> planner -> sim, and two runs with the same seeds are the same.

Staleness is then a matter of sim time (nothing can be older than one period); wall time only
tells the sim that a consumer has hung (``timeout_s``): it holds the arm and keeps waiting.
This module is pure: who is registered, who has acknowledged what, and the grid arithmetic.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping

from common.errors import ConfigError

UPSTREAM: dict[str, tuple[str, ...]] = {
    "perception": (),  # reads the sim's truth only
    "safety": ("perception",),  # judges the arm against the perceived person
    "planner": ("perception", "safety"),  # follows the perceived mouth, stops on the monitor's verdict
    "recorder": (),  # records everything, judges nothing: it takes part so that the sim never outruns it
}
"""Every consumer that can take part, and the consumers whose outputs it reads (so waits for, per grid time)."""

CONSUMERS: tuple[str, ...] = tuple(UPSTREAM)

EVERY = 2**62
"""A time later than any sim time, ns: what is covered when nobody has to be waited for."""


def grid_ns(period_s: float, timestep: float) -> int:
    """The grid period in ns: ``period_s`` as a whole number of physics steps."""
    steps = round(period_s / timestep)
    if steps < 1 or abs(steps * timestep - period_s) > 1e-9:
        raise ConfigError(f"sim.lockstep.period_s {period_s:g} s must be a whole number of sim.timestep {timestep:g} s")
    return round(period_s * 1e9)


def on_grid(stamp_ns: int, period_ns: int) -> bool:
    """Whether ``stamp_ns`` is a grid time."""
    return stamp_ns % period_ns == 0


def upstream(name: str) -> tuple[str, ...]:
    """The consumers whose outputs ``name`` reads, so it waits for them at each grid time."""
    if name not in UPSTREAM:
        raise ConfigError(f"unknown lockstep consumer {name!r}; known: {', '.join(CONSUMERS)}")
    return UPSTREAM[name]


class Acks:
    """Who takes part and the latest grid time each has acknowledged (the caller feeds arrivals in order).

    A consumer counts while its token is alive and once it has acknowledged a first time, or from the
    start if it is ``expected``: one that joins a running sim may have missed the state of the grid
    time it would be waited for, so it is waited for from its first acknowledgement on. One that
    leaves is forgotten; back, it counts again from its first acknowledgement.

    Zenoh keeps no order between keys: an acknowledgement may arrive before the outputs it vouches
    for. Each says how many it has sent on each output key, and each output carries its index among
    them (common.lockstep_link: its attachment); of the ``watched`` keys (those this reader
    receives), the reader keeps the highest index arrived from each consumer (:meth:`arrived`), and
    takes an acknowledgement as given only once that index has arrived. Indices, not a count of
    arrivals: a reader that joins while a consumer publishes may receive a message sent after that
    consumer's first acknowledgement before the acknowledgement itself, and a count taken at the
    first word would then wait for ever for a message already counted (1 start in 10, measured).
    """

    def __init__(
        self, among: Iterable[str] | None = None, *, expected: Iterable[str] = (), watched: Iterable[str] = ()
    ) -> None:
        self.among = None if among is None else frozenset(among)  # None: any consumer
        self.expected = set(expected)  # waited for before their first acknowledgement (the ones started with us)
        self.watched = frozenset(watched)
        self.registered: frozenset[str] = frozenset()
        self.done: dict[str, int] = {}
        self.quiet: dict[str, int] = {}  # per consumer, its settled ack's lookahead (nothing stamped before it)
        self.seen: dict[tuple[str, str], int] = {}  # (watched key, consumer): the highest index arrived
        self.waiting: dict[str, deque[tuple[int, dict[str, int], int]]] = {}  # acks whose outputs are not all in

    def register(self, names: Iterable[str]) -> None:
        """The consumers whose tokens are alive now."""
        names = frozenset(names)
        if self.among is not None:
            names &= self.among
        gone = self.registered - names
        self.expected -= gone
        self.done = {n: s for n, s in self.done.items() if n in names}
        self.quiet = {n: s for n, s in self.quiet.items() if n in names}
        self.waiting = {n: q for n, q in self.waiting.items() if n in names}
        self.seen = {k: i for k, i in self.seen.items() if k[1] in names}  # back, it counts from 0 again
        self.registered = names

    def ack(self, name: str, stamp_ns: int, sent: Mapping[str, int] | None = None, *, quiet_until_ns: int = 0) -> None:
        """``name`` has judged everything up to ``stamp_ns`` and published ``sent`` messages per output key, and will
        publish nothing stamped before ``quiet_until_ns`` (its lookahead; the latest word counts: a restarted sim
        starts at 0)."""
        if self.among is not None and name not in self.among:
            return
        need = {k: n for k, n in (sent or {}).items() if k in self.watched}
        if name not in self.done and not self.waiting.get(name):
            # Its first word: what it sent before is taken as arrived (a reader that joined late missed some).
            for k, n in need.items():
                self.seen[k, name] = max(self.seen.get((k, name), 0), n)
        self.waiting.setdefault(name, deque()).append((stamp_ns, need, quiet_until_ns))
        self._settle(name)

    def arrived(self, key: str, sender: str, index: int) -> None:
        """Output number ``index`` (1, 2, ...) of consumer ``sender`` arrived on ``key`` (counted if watched)."""
        if key in self.watched and index > self.seen.get((key, sender), 0):
            self.seen[key, sender] = index
            if sender in self.waiting:
                self._settle(sender)

    def _settle(self, name: str) -> None:
        q = self.waiting.get(name)
        while q and all(self.seen.get((k, name), 0) >= n for k, n in q[0][1].items()):
            stamp, _, quiet = q.popleft()
            self.done[name], self.quiet[name] = stamp, quiet

    def counted(self) -> list[str]:
        """The consumers waited for now, sorted."""
        return sorted(n for n in self.registered if n in self.done or n in self.expected)

    def covered(self) -> int:
        """The latest time up to which every counted consumer's outputs are in, ns (none counted: every time, EVERY):
        what each has acknowledged, or further where its lookahead promises nothing before a later time (a reader
        judges its inputs up to this; the sim's barrier, :meth:`missing`, still waits for each acknowledgement)."""
        counted = self.counted()
        if not counted:
            return EVERY
        return min(max(self.done.get(n, -1), self.quiet.get(n, -1) - 1) for n in counted)

    def missing(self, stamp_ns: int) -> list[str]:
        """The counted consumers that have not yet acknowledged ``stamp_ns``, sorted."""
        return [n for n in self.counted() if self.done.get(n, -1) < stamp_ns]
