"""``feeding-ik``: the IK service (Pinocchio IK and FK of the arm and spoon over Zenoh)."""

from __future__ import annotations

import argparse
import logging
import threading
import time

from common.cli import raise_priority, run_service, service_parser
from common.config import load_config
from common.keys import Keys
from common.model import build_robot_model
from common.session import open_session, options_from_args
from services.ik.node import IkNode
from services.ik.seeds import load_ik_config
from services.ik.solver import IkSolver

logger = logging.getLogger(__name__)

STATUS_PERIOD_S = 1.0  # wall s between periodic ik/status messages (one also follows every ik/query)


def _serve(args: argparse.Namespace, stop: threading.Event) -> None:
    feeding = load_config(args.config)
    robot = build_robot_model(feeding)
    config = load_ik_config(args.config)
    config.check(robot.lower, robot.upper)
    raise_priority(0, realtime=config.realtime_priority)  # before the session, so that Zenoh's threads inherit it
    solver = IkSolver(robot, config.solver, clock=time.monotonic)
    keys = Keys(args.namespace)
    session = open_session(options_from_args(args))
    try:
        node = IkNode(session, keys, solver, config, joint_velocity=feeding.sim.velocity_limits)
        try:
            logger.info("ik ready")
            while not stop.wait(STATUS_PERIOD_S):
                node.publish_status()
        finally:
            node.close()
    finally:
        session.close()


def main(argv: list[str] | None = None) -> int:
    parser = service_parser(
        "feeding-ik",
        "IK service: joint positions for spoon or flange poses on ik/query, forward kinematics on ik/fk.",
    )
    return run_service("ik", parser.parse_args(argv), _serve)


if __name__ == "__main__":
    raise SystemExit(main())
