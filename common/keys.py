"""Every Zenoh key expression of the stack, built here and nowhere else.

Keys live under an optional namespace prefix, so two robots can share one Zenoh
network: ``Keys("bed3").joint_states == "bed3/robot/joint_states"``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from common.errors import ConfigError

_NS_RE = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")

SERVICES: tuple[str, ...] = (
    "sim",
    "perception",
    "ik",
    "planner",
    "safety",
    "recorder",
    "replay",
    "launcher",
    "viz",
    "app",
)

OPERATOR = "operator"
"""The caregiver's credential in secure mode (services/launcher/policy.py): resets, planner control; the feeding
app asks a reset with it (services/app/bridge.py)."""

REPLAY_NAMESPACE = "replay"
"""Where ``feeding replay`` publishes unless told otherwise: apart from any live stack's keys."""


def _chunk(name: str, what: str) -> str:
    """``name`` if it is one chunk of a key (letters, digits, '_' or '-'); else ConfigError naming ``what``."""
    if not name or not _NS_RE.match(name) or "/" in name:
        raise ConfigError(f"{what} {name!r} must be letters, digits, '_' or '-'")
    return name


@dataclass(frozen=True, slots=True)
class Keys:
    """Key expressions under ``namespace`` ('' for none)."""

    namespace: str = ""

    def __post_init__(self) -> None:
        if self.namespace and not _NS_RE.match(self.namespace):
            raise ConfigError(
                f"namespace {self.namespace!r} must be letters, digits, '_' or '-', "
                "in '/'-separated chunks, with no wildcards"
            )

    def join(self, suffix: str) -> str:
        """``suffix`` under this namespace (for tools that remap recorded keys)."""
        return f"{self.namespace}/{suffix}" if self.namespace else suffix

    # robot and sim
    @property
    def joint_states(self) -> str:
        return self.join("robot/joint_states")

    @property
    def trajectory(self) -> str:
        return self.join("robot/trajectory")

    @property
    def stop(self) -> str:
        """A stop button's line to the sim (StopRequest): it holds at its own state; the message carries no motion."""
        return self.join("robot/stop")

    @property
    def holder(self) -> str:
        """The spoon holder's sensors (HolderState): its deflection and whether its coupling let the spoon go."""
        return self.join("robot/holder")

    @property
    def sim_status(self) -> str:
        return self.join("sim/status")

    # ground truth: for judging (tests, benches, recorder, reports, viz), never an input of safety or planner
    @property
    def truth_contacts(self) -> str:
        """The sim's exact robot–scene contact forces (ground truth)."""
        return self.join("sim/truth/contacts")

    @property
    def truth_head(self) -> str:
        """The sim's exact person: head pose, mouth, hand, and the flange the wrist camera sits on (ground truth)."""
        return self.join("sim/truth/head")

    @property
    def truth_any(self) -> str:
        """Every ground-truth key (``sim/truth/**``): what the safety service and the planner never subscribe."""
        return self.join("sim/truth/**")

    @property
    def truth_prefix(self) -> str:
        """The ground-truth keys' common prefix, with its trailing '/' (for static checks)."""
        return self.join("sim/truth/")

    # lockstep co-simulation (common/lockstep.py)
    def lockstep_consumer(self, name: str) -> str:
        """Liveliness token of one lockstep consumer: while it is alive, the sim waits for its acknowledgements."""
        return self.join(f"sim/lockstep/consumer/{_chunk(name, 'lockstep consumer name')}")

    @property
    def lockstep_consumer_any(self) -> str:
        return self.join("sim/lockstep/consumer/*")

    def lockstep_ack(self, name: str) -> str:
        """Where lockstep consumer ``name`` acknowledges the grid times it has judged (LockstepAck)."""
        return self.join(f"sim/lockstep/ack/{_chunk(name, 'lockstep consumer name')}")

    @property
    def lockstep_ack_any(self) -> str:
        return self.join("sim/lockstep/ack/*")

    # perception (the stand-in for a camera pipeline, on the sim's side of the line)
    @property
    def person(self) -> str:
        """The perceived person (PersonPercept): what the safety service and the planner read of the person."""
        return self.join("perception/person")

    @property
    def scene_command(self) -> str:
        """Scene commands to the sim: head motion, obstacle hand (issue #5 scenarios)."""
        return self.join("sim/scene")

    # ik
    @property
    def ik_query(self) -> str:
        return self.join("ik/query")

    @property
    def ik_fk(self) -> str:
        return self.join("ik/fk")

    @property
    def ik_status(self) -> str:
        """The IK service's call counters (IkStatus), so a recording can count IK calls and failures."""
        return self.join("ik/status")

    # planner
    @property
    def planner_status(self) -> str:
        return self.join("planner/status")

    @property
    def planner_control(self) -> str:
        return self.join("planner/control")

    # safety
    @property
    def safety_status(self) -> str:
        return self.join("safety/status")

    @property
    def safety_trajectory(self) -> str:
        """The safety service's own motions (holds, retract): the sim lets them through a blocked gate."""
        return self.join("safety/trajectory")

    @property
    def all_trajectories(self) -> str:
        """robot/trajectory and safety/trajectory together (what observers of every commanded motion watch)."""
        return self.join("*/trajectory")

    @property
    def safety_reset(self) -> str:
        return self.join("safety/reset")

    def safety_alive(self, instance: str) -> str:
        """Liveliness token of one safety service instance (gone ~ms after it dies; a hang needs the heartbeat)."""
        return self.join(f"safety/alive/{_chunk(instance, 'safety instance id')}")

    @property
    def safety_alive_any(self) -> str:
        """Every safety instance's liveliness token (what the sim watches)."""
        return self.join("safety/alive/*")

    # recorder
    @property
    def recorder_status(self) -> str:
        """The recorder's health: messages, channels and bytes written so far (issue #7 health checks)."""
        return self.join("recorder/status")

    # what commands or gates motion (the one list: replay withholds these unless asked)
    def commands(self) -> tuple[str, ...]:
        """Every key expression that commands or gates motion: the trajectories the sim executes, its stop line,
        the scene commands that move the head and hand, the planner's control, and all of ``safety/**`` (the heartbeats
        that open and close the sim's gate, the reset, the liveliness tokens). A method, not a property:
        every property of Keys is one key."""
        return (self.trajectory, self.stop, self.scene_command, self.planner_control, self.join("safety/**"))

    @staticmethod
    def is_command(key: str) -> bool:
        """Whether the concrete ``key`` is one of :meth:`commands` under any namespace.

        Matched on the key's trailing chunks, so a key from a recording whose namespace is unknown
        (``bed3/robot/trajectory``, ``x/safety/status``) counts; a ``safety`` chunk anywhere counts.
        """
        chunks = key.split("/")
        for pattern in Keys().commands():
            want = pattern.split("/")
            if want[-1] == "**":
                head = want[:-1]
                if any(chunks[i : i + len(head)] == head for i in range(len(chunks) - len(head) + 1)):
                    return True
            elif chunks[-len(want) :] == want:
                return True
        return False

    # errors and wildcards
    def errors(self, service: str) -> str:
        """Where ``service`` publishes every input it rejected."""
        if service not in SERVICES:
            raise ConfigError(f"unknown service {service!r}; known: {', '.join(SERVICES)}")
        return self.join(f"{service}/errors")

    def space(self, service: str) -> str:
        """Every key under ``service``'s own prefix (``<service>/**``): in secure mode only that service puts there."""
        if service not in SERVICES:
            raise ConfigError(f"unknown service {service!r}; known: {', '.join(SERVICES)}")
        return self.join(f"{service}/**")

    @property
    def all_errors(self) -> str:
        return self.join("*/errors")

    @property
    def everything(self) -> str:
        """Every key of this namespace (what the recorder taps)."""
        return self.join("**")

    def relative(self, key: str) -> str:
        """The key without this namespace's prefix."""
        prefix = self.namespace + "/" if self.namespace else ""
        return key[len(prefix) :] if prefix and key.startswith(prefix) else key
