"""A campaign on Dask distributed over two "hosts" (issue "Cheap simulated seconds", requirement 4).

bench/person.py run three ways on the same seed: serially in one process, on a local cluster, and on a
cluster whose scheduler (and the bench) sit in one network namespace and whose two workers sit in two
others, each reaching the scheduler over its own link (tests/netns.py). The tables and every trial's figures
are the same, and each host ran trials. No feeding stack is started.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from tests import netns
from tests.support import REPO

pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(bool(netns.available()), reason=netns.available() or "namespaces available"),
]

PYTHON = Path(sys.executable)
DASK = PYTHON.parent / "dask"
# Four trials on two one-thread workers: the scheduler gives a worker at most ceil(1.1 x its threads) = 2 at a
# time (distributed.scheduler.worker-saturation), so each host runs some.
ARGS = ["--trials", "4", "--allow-few", "--profile", "hand_into_robot", "--seed", "3"]
PORT = 8786  # inside the router's own namespace: nothing else listens there
BENCH_TIMEOUT_S = 300.0


def _bench(json_path: Path, *extra: str, prefix: tuple[str, ...] = ()) -> dict:
    """Run bench/person.py (under ``prefix``, e.g. ip netns exec) and return its JSON."""
    cmd = [*prefix, str(PYTHON), "bench/person.py", *ARGS, *extra, "--json", str(json_path)]
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=BENCH_TIMEOUT_S)
    assert done.returncode == 0, (
        f"{' '.join(cmd)}: exit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    )
    return json.loads(json_path.read_text())


def _figures(run: dict) -> tuple[str, str, list[dict]]:
    """What the seed decides: the two tables and each trial's figures (not its CPU time or where it ran)."""
    trials = [{k: v for k, v in t.items() if k not in ("cpu_s", "worker")} for t in run["trials"]]
    return run["targets_markdown"], run["summary_markdown"], trials


@contextmanager
def _process(cmd: list[str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)


@contextmanager
def _workers(topo: netns.Topology, tmp_path: Path) -> Iterator[None]:
    """One worker process in each host's namespace, each to the scheduler's address on its own link."""
    env = ["env", f"PYTHONPATH={REPO}"]
    hosts = ((topo.sim, topo.router_sim_ip, "host-a"), (topo.ctl, topo.router_ctl_ip, "host-b"))
    cmds = [
        [*topo.exec_prefix(ns), *env, str(DASK), "worker", f"tcp://{ip}:{PORT}", "--nthreads", "1"]
        + ["--nworkers", "1", "--no-nanny", "--no-dashboard", "--name", name]
        for ns, ip, name in hosts
    ]
    with _process(cmds[0], tmp_path / "worker-a.log"), _process(cmds[1], tmp_path / "worker-b.log"):
        yield


def test_the_same_seed_gives_the_same_campaign_serially_locally_and_on_two_hosts(tmp_path: Path) -> None:
    serial = _bench(tmp_path / "serial.json", "--jobs", "0")
    local = _bench(tmp_path / "local.json", "--jobs", "2")
    assert {t["worker"] for t in serial["trials"]} == {"in process"}
    assert all(t["worker"].startswith("tcp://127.0.0.1:") for t in local["trials"])
    with netns.topology() as topo:
        scheduler = f"tcp://{topo.router_sim_ip}:{PORT}"
        sched_cmd = [*topo.exec_prefix(topo.router), "env", f"PYTHONPATH={REPO}", str(DASK), "scheduler"]
        sched_cmd += ["--host", "0.0.0.0", "--port", str(PORT)]  # the scheduler unpickles the tasks too
        with _process([*sched_cmd, "--no-dashboard"], tmp_path / "scheduler.log"), _workers(topo, tmp_path):
            spread = _bench(
                tmp_path / "spread.json",
                "--scheduler",
                scheduler,
                "--workers",
                "2",
                prefix=tuple(topo.exec_prefix(topo.router)),
            )
    hosts = {t["worker"].removeprefix("tcp://").rsplit(":", 1)[0] for t in spread["trials"]}
    assert hosts == {topo.sim_ip, topo.ctl_ip}, spread["trials"]
    assert spread["engine"] == f"dask distributed, scheduler {scheduler}"
    assert _figures(serial) == _figures(local) == _figures(spread)
    assert serial["trials_run"] == 4 and any(t["contact"] for t in serial["trials"])
