"""Extra subscribers on robot/joint_states for bench/load.py: ``python -m tests.soak.listeners``.

Opens ``--sessions`` Zenoh peer sessions (each its own link, as a separate consumer would have), each
with a subscriber that decodes every joint state and keeps its sequence number and arrival time
(``time.monotonic_ns``). Prints ``ready <i>`` when session ``i`` has its first sample. On SIGINT or
SIGTERM it undeclares, closes and writes ``<out>/<name>-<i>.npz`` (arrays ``seq``, ``t_ns``) per session.
"""

from __future__ import annotations

import argparse
import threading
import time
from array import array
from pathlib import Path

import numpy as np
import zenoh

from common.cli import install_stop_handlers
from common.errors import FeedingError
from common.keys import Keys
from common.messages import JointState
from tests.support import open_test_session


class Counter:
    """One consumer: every sequence number and arrival time it got, and how many samples failed to decode."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.seq = array("q")
        self.t_ns = array("q")
        self.bad = 0

    def __call__(self, sample: zenoh.Sample) -> None:
        now = time.monotonic_ns()
        try:
            js = JointState.decode(sample.payload.to_bytes())
        except FeedingError:
            self.bad += 1
            return
        if not self.seq:
            print(f"ready {self.index}", flush=True)
        self.seq.append(js.seq)
        self.t_ns.append(now)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--connect", required=True, help="the hub endpoint (the sim listens there)")
    p.add_argument("--sessions", type=int, default=1, help="subscriber sessions in this process (default: 1)")
    p.add_argument("--namespace", default="", help="key namespace (default: none)")
    p.add_argument("--name", default="listener", help="file name prefix (default: listener)")
    p.add_argument("--out", type=Path, required=True, help="directory for the .npz files")
    args = p.parse_args()
    stop = threading.Event()
    install_stop_handlers(stop)
    key = Keys(args.namespace).joint_states
    sessions = [open_test_session(args.connect) for _ in range(args.sessions)]
    counters = [Counter(i) for i in range(args.sessions)]
    subs = [s.declare_subscriber(key, c) for s, c in zip(sessions, counters, strict=True)]
    try:
        stop.wait()
    finally:
        for sub in subs:
            sub.undeclare()
        for s in sessions:
            s.close()
    args.out.mkdir(parents=True, exist_ok=True)
    for c in counters:
        part = args.out / f"{args.name}-{c.index}.part.npz"  # renamed when whole: a kill leaves no torn file
        np.savez(part, seq=np.array(c.seq), t_ns=np.array(c.t_ns), bad=c.bad)
        part.rename(args.out / f"{args.name}-{c.index}.npz")
    print(f"wrote {len(counters)} files to {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
