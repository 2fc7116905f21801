"""Who may do what on which keys in secure mode: the router's access-control policy (pure, no Zenoh import).

Every credential of a secure deployment is a *principal*: one per service of the stack, plus an
``operator`` (resets, planner control, the sim's scene hook) and an ``observer`` (reads only: the
demo's own view, health checks, tests). :func:`grants` says what each may do, with every key built
by :mod:`common.keys`; :func:`access_control` turns that into the ``access_control`` block of a
Zenoh 1.x router config (``default_permission: deny``; one subject per principal, by username and,
over TLS, by certificate common name too).

A router sees each message twice: *ingress* when a client sends it, *egress* when it forwards it
to another client. So a publisher needs ingress ``put``; a subscriber ingress
``declare_subscriber`` and egress ``put``; a queryable ingress ``declare_queryable`` and ``reply``
and egress ``query``; a querier ingress ``query`` and egress ``reply``; a liveliness subscriber
ingress ``declare_liveliness_subscriber`` (and ``liveliness_query``) and egress
``liveliness_token``. What is not granted is dropped at the router.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from common.keys import OPERATOR, Keys
from common.lockstep import CONSUMERS

SERVICE_PRINCIPALS: tuple[str, ...] = ("sim", "perception", "ik", "planner", "safety", "recorder")
"""The services a secure deployment runs, each with its own credential (the names of common/keys.py)."""

APP = "app"
"""The feeding app's credential (services/app/): a service of the stack that compose does not run (yet)."""
OBSERVER = "observer"
PRINCIPALS: tuple[str, ...] = (*SERVICE_PRINCIPALS, APP, OPERATOR, OBSERVER)


@dataclass(frozen=True, slots=True)
class Grant:
    """What one principal may do through the router; each entry is a key expression of common/keys.py."""

    publishes: tuple[str, ...] = ()  # put and delete
    serves: tuple[str, ...] = ()  # declare a queryable, receive its queries, reply
    asks: tuple[str, ...] = ()  # query, receive the replies
    tokens: tuple[str, ...] = ()  # declare liveliness tokens
    reads: tuple[str, ...] = ()  # subscribe (also to liveliness), receive samples and tokens
    blind: tuple[str, ...] = ()  # never delivered to it, whatever it subscribes to


def grants(keys: Keys) -> dict[str, Grant]:
    """Every principal's grant under ``keys``' namespace.

    Writes are the point: only the planner puts on robot/trajectory (the safety service's own motions
    go on safety/trajectory), only the safety service on safety/** (heartbeats, its motions, its
    liveliness token, answering resets), only the sim on robot/joint_states, robot/holder and sim/** (sim/scene,
    the test hook, also the operator), resets only from the operator, planner control from the operator and
    the feeding app, robot/stop (a hold, no motion) from those two and from the planner (its fault's stop). Every
    principal may read the whole namespace except that the planner and the safety service never
    receive the sim's ground truth (sim/truth/**): they see the person through perception only.
    Each lockstep consumer (common.lockstep.CONSUMERS: perception, recorder, planner, safety) may put
    its own acknowledgements and declare its own consumer token, so that ``--lockstep`` runs secure too.
    """
    every = (keys.everything,)
    base = {
        # robot/holder: the spoon holder's sensors reach the bus through the robot's controller, as the joints' do
        "sim": Grant(publishes=(keys.joint_states, keys.holder, keys.space("sim")), reads=every),
        "perception": Grant(publishes=(keys.space("perception"),), reads=every),
        # ik/fk from its own credential: the container's health check asks it
        "ik": Grant(publishes=(keys.space("ik"),), serves=(keys.ik_query, keys.ik_fk), asks=(keys.ik_fk,), reads=every),
        "planner": Grant(
            publishes=(keys.trajectory, keys.stop, keys.space("planner")),  # robot/stop: its own fault's stop
            serves=(keys.planner_control,),
            asks=(keys.ik_query, keys.ik_fk),
            reads=every,
            blind=(keys.truth_any,),
        ),
        "safety": Grant(
            publishes=(keys.space("safety"),),
            serves=(keys.safety_reset,),
            tokens=(keys.safety_alive_any,),
            reads=every,
            blind=(keys.truth_any,),
        ),
        "recorder": Grant(publishes=(keys.space("recorder"),), reads=every),
        # The feeding app: the person's commands and a stop (which moves nothing). Not resets: a caregiver's
        # reset through the page opens a session of its own with the operator's credential (services/app/).
        APP: Grant(publishes=(keys.stop, keys.space("app")), asks=(keys.planner_control,), reads=every),
        OPERATOR: Grant(
            publishes=(keys.scene_command, keys.stop),
            asks=(keys.safety_reset, keys.planner_control, keys.ik_fk),
            reads=every,
        ),
        OBSERVER: Grant(asks=(keys.ik_fk,), reads=every),  # ik/fk: the demo's and health checks' readiness probe
    }
    for name in CONSUMERS:  # its own ack and token only: no consumer acknowledges for another
        g = base[name]
        base[name] = replace(
            g,
            publishes=(*g.publishes, keys.lockstep_ack(name)),
            tokens=(*g.tokens, keys.lockstep_consumer(name)),
        )
    return base


# (rule suffix, flows, messages, permission, the Grant field it takes its keys from)
_RULES: tuple[tuple[str, tuple[str, ...], tuple[str, ...], str, str], ...] = (
    ("publish", ("ingress",), ("put", "delete"), "allow", "publishes"),
    ("serve", ("ingress",), ("declare_queryable", "reply"), "allow", "serves"),
    ("serve-queries", ("egress",), ("query",), "allow", "serves"),
    ("ask", ("ingress",), ("query",), "allow", "asks"),
    ("ask-replies", ("egress",), ("reply",), "allow", "asks"),
    ("token", ("ingress",), ("liveliness_token",), "allow", "tokens"),
    (
        "read",
        ("ingress",),
        ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"),
        "allow",
        "reads",
    ),
    ("read-samples", ("egress",), ("put", "delete", "liveliness_token"), "allow", "reads"),
    # A client's publisher sends only once it has heard of a matching subscriber, and a querier of a
    # queryable (measured: without these declarations a declared publisher's puts never left the client).
    ("discover", ("egress",), ("declare_subscriber", "declare_queryable"), "allow", "reads"),
    ("blind", ("egress",), ("put", "delete"), "deny", "blind"),
)


def access_control(keys: Keys, *, tls: bool) -> dict[str, Any]:
    """The router's ``access_control`` block: deny by default, one subject and one policy per principal.

    ``tls``: a subject also needs the principal's name as its client certificate's common name, so a
    password alone (or a certificate alone) is not enough to act as that principal."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for name, grant in grants(keys).items():
        ids = []
        for suffix, flows, messages, permission, field in _RULES:
            key_exprs = getattr(grant, field)
            if not key_exprs:
                continue  # an empty key list is not a rule Zenoh accepts
            rule_id = f"{name}-{suffix}"
            rules.append(
                {
                    "id": rule_id,
                    "permission": permission,
                    "flows": list(flows),
                    "messages": list(messages),
                    "key_exprs": list(key_exprs),
                }
            )
            ids.append(rule_id)
        subject: dict[str, Any] = {"id": name, "usernames": [name]}
        if tls:
            subject["cert_common_names"] = [name]
        subjects.append(subject)
        policies.append({"id": name, "rules": ids, "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
