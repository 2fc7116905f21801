"""The force-limited spoon holder (tool.compliance), the default: a preloaded slide behind a breakaway coupling."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from common.config import _check, load_config, with_rigid_spoon
from common.errors import ConfigError
from common.messages import HOLDER_RELEASED, HolderState, decode_any
from common.scene import SPOON_MOUNT_JOINT, build_model, index_scene
from services.sim import outputs
from services.sim.physics import SimWorld

AT_MOUTH = np.array([-3.7073, -1.8555, 2.4236, -0.568, -5.2781, 1.5708])  # spoon tip 2 cm before the lips


@dataclasses.dataclass
class Cough:
    peak: float  # N, the largest force on the person
    released_at: float | None  # s of sim time the coupling let go
    why: str
    after: float  # N, the largest force on the person once the coupling let go


def _cough(world: SimWorld, *, distance: float, speed: float, axis: int = 0) -> Cough:
    """The head lunges ``distance`` m at ``speed`` m/s (neck command, along ``axis``) at a held spoon."""
    z = np.zeros(6)
    world.reset(AT_MOUTH)
    dt = world.model.opt.timestep
    offset, out = np.zeros(3), Cough(0.0, None, "", 0.0)
    sign = -1.0 if axis == 0 else 1.0  # -x: towards the robot; +y: sideways
    for k in range(round(1.2 / dt)):
        if k * dt > 0.2:
            offset[axis] = sign * min(distance, abs(offset[axis]) + speed * dt)
            world.set_head_offset(offset)
        world.step(AT_MOUTH, z, z)
        f = world.contacts().person_n
        out.peak = max(out.peak, f)
        if world.holder_let_go:
            out.released_at, out.why = world.time, world.holder.why
        elif out.released_at is not None:
            out.after = max(out.after, f)
    return out


def test_the_holder_is_the_default_and_its_step_is_the_default_step() -> None:
    """The default config has the holder on and loads at its own step; at the old 2 ms step it is refused."""
    cfg = load_config()
    assert cfg.tool.compliance.enabled
    with pytest.raises(ConfigError, match="sim.timestep"):
        _check(dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, timestep=0.002)))
    rigid = with_rigid_spoon(cfg)
    assert not rigid.tool.compliance.enabled and rigid.sim.timestep == cfg.sim.timestep


@pytest.mark.parametrize("release_n", [1.5, 50.0])
def test_a_release_force_the_spring_cannot_reach_is_refused(release_n: float) -> None:
    """release_n below the preload or past the spring's force at full travel is refused, naming both bounds."""
    cfg = load_config()
    c = dataclasses.replace(cfg.tool.compliance, release_n=release_n)
    with pytest.raises(ConfigError, match=r"release_n must lie between the preload \(2 N\) and .* \(42 N\)"):
        _check(dataclasses.replace(cfg, tool=dataclasses.replace(cfg.tool, compliance=c)))


def test_the_spoon_rests_on_its_stop_where_the_rigid_one_is() -> None:
    """At rest the sliding spoon's tip is within 0.1 mm of the rigid spoon's, and holder + spoon weigh tool.mass."""
    soft_cfg = load_config()
    rigid_cfg = with_rigid_spoon(soft_cfg)
    rigid, soft = SimWorld(rigid_cfg), SimWorld(soft_cfg)
    z = np.zeros(6)
    for w in (rigid, soft):
        w.reset(AT_MOUTH)
        for _ in range(round(0.5 / w.model.opt.timestep)):
            w.step(AT_MOUTH, z, z)
    tip_rigid, _ = rigid.site_pose(rigid.idx.tool_site)
    tip_soft, _ = soft.site_pose(soft.idx.tool_site)
    assert np.linalg.norm(tip_soft - tip_rigid) < 1e-4
    assert not soft.holder.released and soft.holder.deflection(soft.data) < 1e-4
    model = build_model(soft_cfg)
    masses = [model.body_mass[model.body(n).id] for n in ("spoon", "spoon_tip")]
    assert sum(masses) == pytest.approx(soft_cfg.tool.mass)
    assert model.dof_armature[model.joint(SPOON_MOUNT_JOINT).dofadr[0]] == 0.0
    assert index_scene(model).tool_site == model.site("tool").id
    assert mujoco.mj_name2id(build_model(rigid_cfg), mujoco.mjtObj.mjOBJ_JOINT, SPOON_MOUNT_JOINT) == -1


def test_a_cough_into_the_held_spoon_is_under_25_n_only_with_the_holder() -> None:
    """A 5 cm lunge at 0.3 m/s into a rigidly held spoon exceeds 100 N; the default holder keeps it under 25 N."""
    rigid = _cough(SimWorld(with_rigid_spoon(load_config())), distance=0.05, speed=0.3)
    soft = _cough(SimWorld(load_config()), distance=0.05, speed=0.3)
    assert rigid.peak > 100.0, rigid
    assert rigid.released_at is None
    assert soft.peak < 25.0, soft


def test_a_long_cough_lets_the_spoon_go_along_it_at_the_release_force() -> None:
    """A 10 cm lunge outruns the spring: the coupling lets go at release_n, and the loose spoon pushes no more."""
    cfg = load_config()
    c = _cough(SimWorld(cfg), distance=0.10, speed=0.3)
    assert c.released_at is not None, c
    assert c.why.startswith("along the spoon at")
    released_n = float(c.why.split(" at ")[1].removesuffix(" N"))
    assert cfg.tool.compliance.release_n <= released_n < cfg.tool.compliance.release_n + 1.0
    assert c.after == 0.0
    assert c.peak < 25.0


def _sweep(world: SimWorld, *, depth: float, speed: float) -> Cough:
    """The head, ``depth`` m nearer the robot and 12 cm to the side, sweeps back sideways at ``speed`` m/s."""
    z = np.zeros(6)
    world.reset(AT_MOUTH)
    dt = world.model.opt.timestep
    out = Cough(0.0, None, "", 0.0)
    for k in range(round(2.0 / dt)):
        t = k * dt
        side = 0.12 if t < 0.8 else max(0.0, 0.12 - speed * (t - 0.8))
        world.set_head_offset(np.array([-depth * min(1.0, t / 0.6), side, 0.0]))
        world.step(AT_MOUTH, z, z)
        out.peak = max(out.peak, world.contacts().person_n)
        if world.holder_let_go:
            out.released_at, out.why = world.time, world.holder.why
    return out


def test_a_sideways_sweep_into_the_bowl_lets_the_spoon_go_across_it() -> None:
    """A head sweeping sideways through the spoon lets the detent go at lateral_release_n; the rigid spoon's 39 N+."""
    cfg = load_config()
    soft = _sweep(SimWorld(cfg), depth=0.08, speed=0.3)
    rigid = _sweep(SimWorld(with_rigid_spoon(cfg)), depth=0.08, speed=0.3)
    assert soft.released_at is not None and soft.why.startswith("across the spoon at"), soft
    assert soft.peak < 25.0 < rigid.peak, (soft, rigid)


def test_the_truth_reports_a_touch_shorter_than_its_publication_period() -> None:
    """The spoon let go within a few steps of touching: the truth's next sample still has the touch's force."""
    w = SimWorld(load_config())
    soft = _sweep(w, depth=0.08, speed=0.3)
    assert soft.released_at is not None and w.contacts().person_n == 0.0
    assert w.take_contact_peak().person_n == pytest.approx(soft.peak)
    assert w.take_contact_peak().person_n == 0.0  # taken: the next period starts afresh


def test_a_released_spoon_reseated_touches_again_and_reads_seated() -> None:
    """After a release the sensors say so; re-seated, the spoon is on its stop, in contact, and reads seated."""
    w = SimWorld(load_config())
    assert _cough(w, distance=0.10, speed=0.3).released_at is not None
    state = outputs.holder(w, 7)
    assert state.released and isinstance(decode_any(state.encode()), HolderState)
    w.set_head_offset(np.zeros(3))  # the head back from the cough, clear of the spoon's place
    for _ in range(round(1.5 / w.model.opt.timestep)):
        w.step(AT_MOUTH, np.zeros(6), np.zeros(6))
    assert w.reseat_spoon() == ""
    assert not w.holder.released and w.holder.deflection(w.data) == 0.0
    assert len(w.tissue.robot) == len(w.idx.robot_geoms)
    assert not outputs.holder(w, 8).released
    assert "re-seat it, then reset" in HOLDER_RELEASED


def test_the_hall_sensor_reads_the_deflection_with_its_noise_and_the_spring_law() -> None:
    """Pressed 10 mm back, the reading is 10 mm within 4 sigma and the force preload + k x; on its stop, 0 N."""
    cfg = load_config()
    c = cfg.tool.compliance
    w = SimWorld(cfg)
    assert w.holder.reading(w.data).force == 0.0
    w.data.qpos[w.holder.qadr] = -0.010
    readings = [w.holder.reading(w.data) for _ in range(200)]
    xs = np.array([r.deflection for r in readings])
    assert abs(xs.mean() - 0.010) < 4 * c.sensor_noise / np.sqrt(len(xs))
    assert 0.5 * c.sensor_noise < xs.std() < 2 * c.sensor_noise
    r = readings[0]
    assert r.force == pytest.approx(c.preload_n + c.stiffness * r.deflection)


def test_a_spoon_is_not_put_back_inside_the_person() -> None:
    """Re-seated where its place is inside the head, the spoon stays off and says why; clear of it, it goes back."""
    w = SimWorld(load_config())
    assert _cough(w, distance=0.10, speed=0.3).released_at is not None
    w.set_head_offset(np.array([-0.06, 0.0, 0.0]))
    for _ in range(round(0.8 / w.model.opt.timestep)):  # the head comes forward over where the spoon sits
        w.step(AT_MOUTH, np.zeros(6), np.zeros(6))
    why = w.reseat_spoon()
    assert why.startswith("the spoon stays off: its place on the holder is inside the head"), why
    assert w.holder.released and w.contacts().person_n == 0.0
    w.set_head_offset(np.zeros(3))
    for _ in range(round(1.5 / w.model.opt.timestep)):
        w.step(AT_MOUTH, np.zeros(6), np.zeros(6))
    assert w.reseat_spoon() == "" and not w.holder.released
