"""Messages of the safety section (round trips, validation) and the sim's safety-related world hooks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.config import load_config
from common.errors import ValidationError
from common.keys import Keys
from common.messages import HeadPose, Message, SafetyResetReply, SafetyStatus, SceneCommand, decode_any
from services.sim.physics import SimWorld

CFG = load_config()

SAMPLES: list[Message] = [
    SafetyResetReply(ok=False, state="tripped", reason="reset refused, still tripped: arm moving"),
    HeadPose(stamp_ns=4_000_000, center=(0.72, 0.0, 0.31), offset=(0.0, 0.0, 0.0)),
    SceneCommand(head_offset=(-0.04, 0.0, 0.0), head_speed=0.06),
    SceneCommand(hand_center=(0.5, 0.1, 0.2)),
    SceneCommand(park_hand=True),
    HeadPose(stamp_ns=8_000_000, center=(0.7, 0.0, 0.31), offset=(-0.02, 0.0, 0.0), hand_center=(0.5, 0.1, 0.2)),
    SceneCommand(hand_center=(0.5, 0.1, 0.2), hand_untracked=True),
    SafetyStatus(
        stamp_ns=12_000_000,
        seq=3,
        state="ok",
        estimator="tracking+momentum",
        force_n=1.2,
        filtered_n=1.0,
        threshold_n=6.0,
        phase="approach",
        gain=1.0,
        reason="",
        estimator_names=("tracking", "momentum"),
        estimator_filtered_n=(1.0, 2.5),
        instance="1234-abcd",
        resets=2,
        judged=917,
    ),
]


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).TYPE)
def test_round_trip(msg: Message) -> None:
    """encode -> decode_any gives an equal message."""
    assert decode_any(msg.encode()) == msg


def test_validation_names_the_field() -> None:
    """A bad state or a short centre is refused with the field named."""
    with pytest.raises(ValidationError, match="state"):
        SafetyResetReply(ok=True, state="fine", reason="")
    with pytest.raises(ValidationError, match="center"):
        HeadPose(stamp_ns=0, center=(0.0, 0.0), offset=(0.0, 0.0, 0.0))


def test_per_estimator_values_must_pair_with_the_names() -> None:
    """estimator_filtered_n has one value per estimator_names entry, or the status is refused."""
    with pytest.raises(ValidationError, match="estimator_filtered_n: expected 2 numbers"):
        SafetyStatus(
            stamp_ns=0,
            seq=0,
            state="ok",
            estimator="tracking+momentum",
            force_n=0.0,
            filtered_n=0.0,
            threshold_n=6.0,
            phase="none",
            gain=1.0,
            reason="",
            estimator_names=("tracking", "momentum"),
            estimator_filtered_n=(1.0,),
        )


def test_keys() -> None:
    """The truth, perception and scene command keys live under the namespace; truth only under sim/truth."""
    assert Keys("bed3").truth_head == "bed3/sim/truth/head"
    assert Keys("bed3").truth_contacts == "bed3/sim/truth/contacts"
    assert Keys("bed3").truth_any == "bed3/sim/truth/**"
    assert Keys("bed3").person == "bed3/perception/person"
    assert Keys().errors("perception") == "perception/errors"
    assert Keys().scene_command == "sim/scene"


def test_imperfections_change_the_sim_not_the_config_model() -> None:
    """Imperfect: joint friction, a 10 % heavier spoon, noisy measurements; perfect: none of these."""
    perfect = SimWorld(CFG)
    imp = dataclasses.replace(CFG.sim.imperfections, enabled=True)
    world = SimWorld(dataclasses.replace(CFG, sim=dataclasses.replace(CFG.sim, imperfections=imp)))
    spoon = world.model.body("spoon").id
    assert world.model.body_mass[spoon] == pytest.approx(perfect.model.body_mass[spoon] * imp.payload_factor)
    assert np.all(world.model.dof_frictionloss[world.idx.arm_dof] == imp.friction)
    assert np.all(perfect.model.dof_frictionloss[perfect.idx.arm_dof] == 0.0)
    q, _, tau = world.measured()
    assert not np.array_equal(q, world.q()) and not np.array_equal(tau, world.effort())
    q0, _, _ = perfect.measured()
    assert np.array_equal(q0, perfect.q())


def test_hand_is_moved_by_its_mount_and_goes_back_to_the_lap() -> None:
    """The raised hand travels to where it is sent at its speed, on its mount (never teleported), and back."""
    world = SimWorld(CFG)
    rest = world.hand_position()
    target = np.array([0.5, 0.1, 0.2])
    world.set_hand(target, speed=0.3)
    q, z = world.q(), np.zeros(6)
    world.step(q, z, z)
    assert np.linalg.norm(world.hand_position() - rest) < 0.3 * 0.002 + 1e-6  # one step's travel at most
    steps = int(np.linalg.norm(target - rest) / 0.3 / CFG.sim.timestep) + 500  # the way there, then 1 s to settle
    for _ in range(steps):
        world.step(q, z, z)
    assert np.linalg.norm(world.hand_position() - target) < 0.005
    assert world.tracked_hand() is not None
    world.set_hand(None)
    for _ in range(steps):
        world.step(q, z, z)
    assert np.linalg.norm(world.hand_position() - rest) < 0.005
    assert world.tracked_hand() is None
    assert np.allclose(world.head_center(), CFG.scene.head_center)


def test_safety_alive_keys() -> None:
    """Each safety instance has its own liveliness key; the sim watches them all."""
    assert Keys().safety_alive("123-ab") == "safety/alive/123-ab"
    assert Keys("bed3").safety_alive_any == "bed3/safety/alive/*"
    with pytest.raises(Exception, match="instance"):
        Keys().safety_alive("a/b")
