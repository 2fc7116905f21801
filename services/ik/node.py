"""The IK service's Zenoh node: queryables on ik/query and ik/fk, the latest joint state as seed.

Queries are handed from Zenoh's callbacks to one worker thread, so a long solve
(up to the request's timeout) never blocks Zenoh's threads, and the solver
(one Pinocchio ``Data``) is only ever used by that thread. Every rejected
input, a malformed query or an undecodable joint state, is logged at WARNING,
published as an ErrorReport on ``ik/errors``, and (for a query) answered with
``reply_err`` carrying the same ErrorReport. The counters of answered queries
go out as IkStatus on ``ik/status`` after every ik/query and whenever the
owner calls :meth:`IkNode.publish_status` (``feeding-ik``: every second), so a
recording can count IK calls and failures.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Sequence

import zenoh

from common.errors import DecodeError, ValidationError
from common.keys import Keys
from common.messages import (
    FkRequest,
    IkReply,
    IkRequest,
    JointState,
    Message,
)
from common.plausible import UR5E_JOINT_VELOCITY, JointStateFilter
from common.rejects import Rejects
from services.ik.seeds import IkConfig, choose_seed
from services.ik.solver import IkSolver, answer_fk, answer_ik
from services.ik.stats import IkStats

logger = logging.getLogger(__name__)

SERVICE = "ik"
JS_RESYNC_S = 2.0  # s of wall time without a plausible joint state: a restarted sim is taken (the planner's staleness)


class IkNode:
    """Serves IK and FK on ``keys`` until :meth:`close`."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        solver: IkSolver,
        config: IkConfig,
        *,
        joint_velocity: Sequence[float] | float = UR5E_JOINT_VELOCITY,
    ) -> None:
        self._solver = solver
        # Touched only on the subscriber's thread: a forged joint state must not become the default seed.
        self._js_filter = JointStateFilter(
            solver.lower, solver.upper, velocity=joint_velocity, resync_after_s=JS_RESYNC_S
        )
        self._config = config
        self._keys = keys
        self._latest: JointState | None = None  # replaced whole by the subscriber thread; read by the worker
        self._queries: queue.Queue[tuple[str, zenoh.Query] | None] = queue.Queue()  # None stops the worker
        self._errors = session.declare_publisher(keys.errors(SERVICE))
        self.rejects = Rejects(
            self._errors,
            SERVICE,
            lambda: self._latest.stamp_ns if self._latest is not None else 0,
            logger,
            log_format="rejected input on %s: %s",
        )
        self._stats = IkStats()
        self._stats_lock = threading.Lock()  # the worker counts, the owner's thread publishes too
        self._status = session.declare_publisher(keys.ik_status)
        self._worker = threading.Thread(target=self._work, name="ik-worker", daemon=True)
        self._worker.start()
        self._subscriber = session.declare_subscriber(keys.joint_states, self._on_joint_state)
        self._ik = session.declare_queryable(keys.ik_query, lambda q: self._queries.put((keys.ik_query, q)))
        self._fk = session.declare_queryable(keys.ik_fk, lambda q: self._queries.put((keys.ik_fk, q)))
        logger.info("serving %s and %s; seeding from %s", keys.ik_query, keys.ik_fk, keys.joint_states)
        self.publish_status()

    def close(self) -> None:
        """Undeclare everything and stop the worker (pending queries are answered first)."""
        for entity in (self._ik, self._fk, self._subscriber):
            entity.undeclare()
        self._queries.put(None)
        self._worker.join(timeout=self._config.timeout_ms / 1000 + 1.0)
        self.publish_status()  # the final counts (the session is still open: the owner closes it after)
        self._errors.undeclare()
        self._status.undeclare()

    def publish_status(self) -> None:
        """Put the current counters on ik/status."""
        latest = self._latest
        with self._stats_lock:
            status = self._stats.status(latest.stamp_ns if latest is not None else 0)
        self._status.put(status.encode())

    # -- inputs

    def _on_joint_state(self, sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        state = self.rejects.decoded(JointState, payload, str(sample.key_expr), "malformed joint state ignored")
        if state is None:
            return
        why = self._js_filter.check(state, time.monotonic())
        if why is not None:
            self.rejects.report(str(sample.key_expr), f"implausible joint state ignored: {why}", len(payload))
            return
        self._latest = state

    def _work(self) -> None:
        while (item := self._queries.get()) is not None:
            key, query = item
            with query:  # drops (finalises) the query once answered
                self._answer(key, query)
            if key == self._keys.ik_query:
                self.publish_status()

    def _answer(self, key: str, query: zenoh.Query) -> None:
        """Reply on ``key`` (the queryable's own key) to one query."""
        payload = query.payload.to_bytes() if query.payload is not None else b""
        reply: Message
        try:
            if key == self._keys.ik_fk:
                reply = answer_fk(self._solver, FkRequest.decode(payload))
            else:
                request = IkRequest.decode(payload)
                reply = self._solve(request)
        except (DecodeError, ValidationError) as exc:
            self._count_refused(key, str(exc))
            query.reply_err(self.rejects.report(key, str(exc), len(payload)).encode())
            return
        except Exception as exc:  # noqa: BLE001 - the service answers and keeps serving, whatever happens
            logger.exception("internal error answering %s", key)
            self._count_refused(key, f"internal error: {exc!r}")
            query.reply_err(
                self.rejects.report(
                    key,
                    f"internal error in the IK service: {exc!r}; please report it",
                    len(payload),
                ).encode()
            )
            return
        with self._stats_lock:
            if isinstance(reply, IkReply):
                self._stats.answered(reply, poses=len(request.poses()))
            else:
                self._stats.fk()
        if isinstance(reply, IkReply) and not reply.ok:
            logger.warning("no IK solution on %s: %s", key, reply.message)
        query.reply(key, reply.encode())

    def _count_refused(self, key: str, reason: str) -> None:
        if key == self._keys.ik_query:
            with self._stats_lock:
                self._stats.refused(reason)

    def _solve(self, request: IkRequest) -> IkReply:
        seed, seed_used = choose_seed(
            request,
            latest=self._latest,
            config=self._config,
            lower=self._solver.lower,
            upper=self._solver.upper,
        )
        budget_ms = request.timeout_ms or self._config.timeout_ms
        deadline = self._solver.now() + budget_ms / 1000.0
        return answer_ik(self._solver, request, seed=seed, seed_used=seed_used, deadline=deadline)
