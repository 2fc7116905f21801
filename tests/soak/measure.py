"""Pure figures for the load and soak benches (bench/load.py, bench/soak.py): no sockets, no clocks.

Sequence coverage of a stream against the sim's own counter, gaps between arrivals, a process's
memory from ``/proc/PID/status`` text, a least-squares slope and a distribution summary.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True, slots=True)
class Coverage:
    """Which of the sequence numbers ``first..last`` (inclusive) a receiver got."""

    expected: int  # last - first + 1: what the sim published in the window (its seq counts every put)
    received: int  # distinct sequence numbers in the window that arrived
    duplicates: int  # arrivals in the window beyond the first of their number
    out_of_order: int  # arrivals in the window whose number is below the one before

    @property
    def missing(self) -> int:
        return self.expected - self.received


def coverage(seqs: Sequence[int] | np.ndarray, first: int, last: int) -> Coverage:
    """How completely ``seqs`` (in arrival order) covers ``first..last``; numbers outside are ignored."""
    a = np.asarray(seqs, dtype=np.int64)
    a = a[(a >= first) & (a <= last)]
    distinct = int(np.unique(a).size)
    backwards = int(np.count_nonzero(np.diff(a) < 0)) if a.size > 1 else 0
    return Coverage(
        expected=last - first + 1, received=distinct, duplicates=int(a.size) - distinct, out_of_order=backwards
    )


def gaps_ms(times_ns: Sequence[int] | np.ndarray) -> np.ndarray:
    """Intervals between consecutive arrivals, ms (empty for fewer than two)."""
    t = np.asarray(times_ns, dtype=np.int64)
    return np.diff(t) / 1e6 if t.size > 1 else np.zeros(0)


@dataclass(frozen=True, slots=True)
class Spread:
    """A distribution in one line: count, min, median, p95, p99, max."""

    n: int
    min: float
    median: float
    p95: float
    p99: float
    max: float

    def describe(self, unit: str, fmt: str = ".1f") -> str:
        if self.n == 0:
            return "none"
        v = [format(x, fmt) for x in (self.min, self.median, self.p95, self.p99, self.max)]
        return f"min {v[0]}, median {v[1]}, p95 {v[2]}, p99 {v[3]}, max {v[4]} {unit} (n {self.n})"


def spread(values: Sequence[float] | np.ndarray) -> Spread:
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        nan = float("nan")
        return Spread(0, nan, nan, nan, nan, nan)
    p = np.percentile(x, [50, 95, 99])
    return Spread(int(x.size), float(x.min()), float(p[0]), float(p[1]), float(p[2]), float(x.max()))


@dataclass(frozen=True, slots=True)
class Memory:
    """A process's resident memory now and at its peak, kB (Linux ``VmRSS`` and ``VmHWM``)."""

    rss_kb: int
    peak_kb: int


def parse_status(text: str) -> Memory:
    """VmRSS and VmHWM from the text of ``/proc/PID/status``; raises ValueError if either is absent."""
    fields: dict[str, int] = {}
    for line in text.splitlines():
        name, _, value = line.partition(":")
        if name in ("VmRSS", "VmHWM"):
            fields[name] = int(value.split()[0])  # "  123456 kB"
    if "VmRSS" not in fields or "VmHWM" not in fields:
        raise ValueError(f"no VmRSS/VmHWM in the status text (a zombie or a kernel thread?): {text[:80]!r}")
    return Memory(rss_kb=fields["VmRSS"], peak_kb=fields["VmHWM"])


def read_memory(pid: int) -> Memory:
    """The memory of live process ``pid`` (Linux)."""
    return parse_status(Path(f"/proc/{pid}/status").read_text())


def slope(x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray) -> float:
    """Least-squares slope of ``y`` over ``x`` (0 for fewer than two distinct x)."""
    xa, ya = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if xa.size < 2 or np.ptp(xa) == 0:
        return 0.0
    return float(np.polyfit(xa, ya, 1)[0])


def parse_cpu(stat_text: str, ticks_per_s: float) -> float:
    """User + system CPU seconds from the text of ``/proc/PID/stat`` (every thread of the process)."""
    fields = stat_text.rpartition(")")[2].split()  # after the command name, which may hold spaces
    return (int(fields[11]) + int(fields[12])) / ticks_per_s  # utime, stime: fields 14 and 15 of the line


def cpu_seconds(pid: int) -> float:
    """CPU seconds live process ``pid`` has used so far (Linux)."""
    return parse_cpu(Path(f"/proc/{pid}/stat").read_text(), os.sysconf("SC_CLK_TCK"))


def memory_growth(before: Path, after: Path, top: int = 8) -> list[str]:
    """The ``top`` object types whose live count grew most from dump ``before`` to ``after`` (the JSON
    that common/cli.py ``install_memory_trace`` writes), one line each, and the total."""
    import json

    old, new = json.loads(before.read_text()), json.loads(after.read_text())
    grown = {kind: (n - old.get(kind, (0, 0))[0], size - old.get(kind, (0, 0))[1]) for kind, (n, size) in new.items()}
    total = sum(d for _, d in grown.values())
    lines = [
        f"live objects {sum(n for n, _ in new.values())} ({sum(n for n, _ in grown.values()):+d}), "
        f"shallow size {total / 1e6:+.3f} MB"
    ]
    for kind, (n, size) in sorted(grown.items(), key=lambda kv: kv[1][1], reverse=True)[:top]:
        if n or size:
            lines.append(f"{size / 1e3:+9.1f} kB in {n:+d} objects  {kind}")
    return lines


def memory_table(series: Sequence[dict[str, Memory]], start: int = 0) -> tuple[list[str], dict[str, float]]:
    """A markdown table of each process's memory over ``series`` (one reading per cycle, 1-based cycles):
    RSS at cycle ``start + 1`` and at the end, the growth, the peak, and the least-squares slope (MB per
    cycle) over the second half of the cycles; and those slopes (NaN with fewer than 4 readings). A
    process missing from a reading (it died) drops out of the readings after it."""
    n, half = len(series), len(series) // 2
    lines = [
        f"| process | RSS after cycle {start + 1} | RSS at the end (cycle {n}) | growth | peak (VmHWM) | "
        f"slope over cycles {half + 1}-{n} |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    slopes: dict[str, float] = {}
    for name in series[start] if series else {}:
        rows = [(k, m[name]) for k, m in enumerate(series, 1) if name in m]
        first, last = next(m for k, m in rows if k > start), rows[-1][1]
        late = [(k, m.rss_kb / 1024) for k, m in rows if k > half]
        slopes[name] = slope([k for k, _ in late], [v for _, v in late]) if n >= 4 else float("nan")
        lines.append(
            f"| {name} | {first.rss_kb / 1024:.1f} MB | {last.rss_kb / 1024:.1f} MB | "
            f"{(last.rss_kb - first.rss_kb) / 1024:+.1f} MB | {last.peak_kb / 1024:.1f} MB | "
            f"{slopes[name]:+.3f} MB/cycle |"
        )
    return lines, slopes


def verdict(checks: Sequence[tuple[bool, str]], note: str = "") -> bool:
    """Print each check as ok or FAIL, then ``note`` (if any), then PASS or FAIL; True if every check holds."""
    print("")
    for ok, what in checks:
        print(f"{'ok  ' if ok else 'FAIL'} {what}")
    if note:
        print(note)
    passed = all(ok for ok, _ in checks)
    print("PASS" if passed else "FAIL")
    return passed
