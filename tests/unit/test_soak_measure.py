"""tests/soak/measure.py: the load and soak benches' figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.soak.measure import coverage, gaps_ms, memory_growth, parse_cpu, parse_status, slope, spread

ROOT = Path(__file__).resolve().parents[2]

STATUS = """Name:\tpython
VmPeak:\t 1253788 kB
VmHWM:\t  230000 kB
VmRSS:\t  218212 kB
Threads:\t23
"""


def test_coverage_counts_missing_duplicates_and_reordering_inside_the_window_only() -> None:
    """Numbers outside first..last are ignored; a gap is missing, a repeat a duplicate, a step back out of order."""
    c = coverage([1, 2, 3, 5, 5, 4, 7, 99], first=2, last=7)
    assert (c.expected, c.received, c.missing, c.duplicates, c.out_of_order) == (6, 5, 1, 1, 1)
    assert coverage([], 0, 9).missing == 10


def test_gaps_and_spread() -> None:
    """Arrival gaps are in ms; the spread of nothing says none."""
    assert np.allclose(gaps_ms([0, 1_000_000, 4_000_000]), [1.0, 3.0])
    s = spread([1.0, 2.0, 3.0, 4.0])
    assert (s.n, s.min, s.max, s.median) == (4, 1.0, 4.0, 2.5)
    assert spread([]).describe("ms") == "none"


def test_parse_status_reads_rss_and_peak_and_refuses_a_process_without_memory() -> None:
    """VmRSS and VmHWM in kB from /proc/PID/status; a zombie (no Vm lines) is an error that says so."""
    m = parse_status(STATUS)
    assert (m.rss_kb, m.peak_kb) == (218212, 230000)
    with pytest.raises(ValueError, match="no VmRSS/VmHWM"):
        parse_status("Name:\tpython\nState:\tZ (zombie)\n")


def test_parse_cpu_skips_a_command_name_with_spaces() -> None:
    """utime + stime (fields 14, 15) in ticks, after a command name that holds spaces and parentheses."""
    line = "42 (a (b) c) S 1 42 42 0 -1 4194560 100 0 0 0 250 50 0 0 20 0 3 0 100 0 0"
    assert parse_cpu(line, ticks_per_s=100.0) == pytest.approx(3.0)


def test_slope_is_the_least_squares_fit() -> None:
    """MB per cycle of a straight line, and 0 where nothing can be fitted."""
    assert slope([1, 2, 3, 4], [10.0, 10.5, 11.0, 11.5]) == pytest.approx(0.5)
    assert slope([3], [1.0]) == 0.0


LEAKY = """
import os, signal, sys, time
sys.path.insert(0, os.getcwd())
from pathlib import Path
from common.cli import install_memory_trace
install_memory_trace("leaky")
folder = Path(os.environ["FEEDING_MEMORY_TRACE"])
class Kept: pass
kept = []
for n in range(2):
    os.kill(os.getpid(), signal.SIGUSR2)
    deadline = time.monotonic() + 30
    while not (folder / f"leaky-{os.getpid()}-{n}.json").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    kept.extend(Kept() for _ in range(5000))
print("pid", os.getpid())
"""


def test_a_service_counts_its_live_objects_on_sigusr2_and_the_growth_names_the_type(tmp_path: Path) -> None:
    """The memory trace (common/cli.py) a soak asks for: two counts, 5000 objects kept between them."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, FEEDING_MEMORY_TRACE=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", LEAKY], cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    pid = out.stdout.split()[-1]
    lines = memory_growth(tmp_path / f"leaky-{pid}-0.json", tmp_path / f"leaky-{pid}-1.json")
    assert "+5000 objects  __main__.Kept" in "\n".join(lines[1:3]), lines


def test_memory_table_starts_after_the_warm_up_and_fits_the_second_half_only() -> None:
    """Start figures from the reading after ``start``; the slope over the last half of the cycles, so a
    first-half rise (warm-up, caches) does not count; a process that died drops out."""
    from tests.soak.measure import Memory, memory_table

    mb = 1024
    series = [{"a": Memory(100 * mb + (50 * mb if k < 3 else 0) + k * mb // 10, 200 * mb)} for k in range(8)]
    for k, reading in enumerate(series):
        reading["b"] = Memory(10 * mb, 10 * mb)
        if k >= 6:
            del reading["b"]
    lines, slopes = memory_table(series, start=1)
    assert abs(slopes["a"] - 0.1) < 1e-3 and abs(slopes["b"]) < 1e-9, slopes
    assert lines[0].startswith("| process | RSS after cycle 2 | RSS at the end (cycle 8)"), lines[0]
    assert lines[2].startswith("| a | 150.1 MB | 100.7 MB | -49.4 MB | 200.0 MB | +0.100 MB/cycle"), lines[2]
    assert memory_table(series[:3])[1]["a"] != memory_table(series[:3])[1]["a"]  # NaN: too few to fit
