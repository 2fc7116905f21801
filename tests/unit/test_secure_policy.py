"""services/launcher/policy.py: who may put, serve, ask and read what in secure mode (derived from common/keys.py)."""

from __future__ import annotations

import json

import pytest
import zenoh

from common.keys import SERVICES, Keys
from common.lockstep import CONSUMERS
from services.launcher.policy import (
    APP,
    OBSERVER,
    OPERATOR,
    PRINCIPALS,
    SERVICE_PRINCIPALS,
    access_control,
    grants,
)

KEYS = Keys()
GRANTS = grants(KEYS)


def holders(field: str, key: str, keys: Keys = KEYS) -> set[str]:
    """The principals whose grant's ``field`` includes the concrete ``key``."""
    return {
        name
        for name, grant in grants(keys).items()
        if any(zenoh.KeyExpr(p).includes(zenoh.KeyExpr(key)) for p in getattr(grant, field))
    }


def test_every_service_principal_is_a_service_of_the_keys_module() -> None:
    """The service credentials are named as common/keys.py names the services; operator and observer are not."""
    assert set(SERVICE_PRINCIPALS) <= set(SERVICES)
    assert {OPERATOR, OBSERVER}.isdisjoint(SERVICES) and set(GRANTS) == set(PRINCIPALS)


@pytest.mark.parametrize("keys", [Keys(), Keys("bed3")], ids=["plain", "namespaced"])
def test_only_the_planner_puts_on_robot_trajectory(keys: Keys) -> None:
    """robot/trajectory: the planner only (the safety service's motions go on safety/trajectory)."""
    assert holders("publishes", keys.trajectory, keys) == {"planner"}
    assert holders("publishes", keys.safety_trajectory, keys) == {"safety"}


def test_only_the_safety_service_speaks_for_safety() -> None:
    """Heartbeats, its motions, its liveliness token and answering resets: the safety service alone."""
    for key in (KEYS.safety_status, KEYS.safety_trajectory, KEYS.safety_reset, KEYS.safety_alive("x1")):
        assert holders("publishes", key) == {"safety"}, key
    assert holders("tokens", KEYS.safety_alive("x1")) == {"safety"}
    assert holders("serves", KEYS.safety_reset) == {"safety"}


def test_only_the_sim_publishes_the_robots_state_and_the_sims_keys() -> None:
    """robot/joint_states, robot/holder and sim/** are the sim's; sim/scene (the test hook) also the operator's."""
    for key in (
        KEYS.joint_states,
        KEYS.holder,
        KEYS.sim_status,
        KEYS.truth_head,
        KEYS.truth_contacts,
        KEYS.errors("sim"),
    ):
        assert holders("publishes", key) == {"sim"}, key
    assert holders("publishes", KEYS.scene_command) == {"sim", OPERATOR}


def test_resets_only_from_the_operator_and_planner_control_also_from_the_app() -> None:
    """A get on safety/reset passes the router for the operator only (the feeding app's resets use the operator's
    credential); planner/control for the operator and the feeding app (the person's next bite, pause, ...)."""
    assert holders("asks", KEYS.safety_reset) == {OPERATOR}
    assert holders("asks", KEYS.planner_control) == {OPERATOR, APP}
    assert holders("serves", KEYS.planner_control) == {"planner"}


def test_the_app_may_stop_the_arm_but_not_move_it() -> None:
    """robot/stop (a hold, no motion) from the feeding app, the operator and the planner (its fault's stop); the app
    puts no trajectory, no scene, no safety key."""
    assert holders("publishes", KEYS.stop) == {APP, OPERATOR, "planner"}
    app = GRANTS[APP]
    for key in (KEYS.trajectory, KEYS.safety_trajectory, KEYS.safety_status, KEYS.scene_command, KEYS.joint_states):
        assert not any(zenoh.KeyExpr(p).includes(zenoh.KeyExpr(key)) for p in app.publishes), key
    assert not (app.serves or app.tokens)


@pytest.mark.parametrize("service", (*SERVICE_PRINCIPALS, APP))
def test_each_service_puts_on_its_own_keys_only_it(service: str) -> None:
    """A service may put its errors and status; no other principal may put its errors."""
    assert holders("publishes", KEYS.errors(service)) == {service}


def test_the_planner_and_the_safety_service_never_receive_ground_truth() -> None:
    """sim/truth/** is denied to them at egress, whatever they subscribe to; the perception stand-in reads it."""
    assert holders("blind", KEYS.truth_head) == {"planner", "safety"}
    assert "perception" in holders("reads", KEYS.truth_head)


def test_the_observer_may_write_nothing() -> None:
    """The read-only credential puts, serves and declares nothing; it may only ask ik/fk (a readiness probe)."""
    g = GRANTS[OBSERVER]
    assert not (g.publishes or g.serves or g.tokens) and g.asks == (KEYS.ik_fk,)


@pytest.mark.parametrize("tls", [True, False])
def test_the_access_control_block_loads_in_zenoh(tls: bool) -> None:
    """zenoh accepts the block; default deny; one subject per principal, by username and (TLS) certificate name."""
    acl = access_control(KEYS, tls=tls)
    conf = zenoh.Config()
    conf.insert_json5("access_control", json.dumps(acl))
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    for subject in acl["subjects"]:
        assert subject["usernames"] == [subject["id"]]
        assert subject.get("cert_common_names") == ([subject["id"]] if tls else None)
    assert {p["id"] for p in acl["policies"]} == set(PRINCIPALS)
    rule_ids = {r["id"] for r in acl["rules"]}
    assert all(set(p["rules"]) <= rule_ids for p in acl["policies"])


def test_each_lockstep_consumer_acknowledges_for_itself_only() -> None:
    """sim/lockstep/ack/<name> and the consumer token sim/lockstep/consumer/<name>: that consumer's (and the sim's own
    sim/** for the acks), no other principal's, so `feeding demo --lockstep` runs secure and no one acks for another."""
    for name in CONSUMERS:
        assert holders("publishes", KEYS.lockstep_ack(name)) == {name, "sim"}, name
        assert holders("tokens", KEYS.lockstep_consumer(name)) == {name}, name
