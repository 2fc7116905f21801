"""Key expressions (namespacing, one module) and config loading."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from common.config import DEFAULT_CONFIG, load_config, load_section
from common.errors import ConfigError
from common.keys import Keys

REPO = Path(__file__).resolve().parents[2]


def test_namespace_prefixes_every_key() -> None:
    """--namespace bed3 gives bed3/robot/joint_states, and so on for every key."""
    plain, ns = Keys(), Keys("bed3")
    assert plain.joint_states == "robot/joint_states"
    assert ns.joint_states == "bed3/robot/joint_states"
    assert ns.trajectory == "bed3/robot/trajectory"
    assert ns.errors("sim") == "bed3/sim/errors"
    assert ns.everything == "bed3/**"
    assert ns.relative("bed3/sim/status") == "sim/status"


@pytest.mark.parametrize("bad", ["a*", "a//b", "/a", "a b", "**"])
def test_bad_namespace_refused(bad: str) -> None:
    """Wildcards and empty chunks are not namespaces."""
    with pytest.raises(ConfigError, match="namespace"):
        Keys(bad)


def test_unknown_service_errors_key_refused() -> None:
    with pytest.raises(ConfigError, match="unknown service"):
        Keys().errors("toaster")


def test_no_key_string_outside_keys_module() -> None:
    """Key expressions are built only in common/keys.py (no literal elsewhere in the code)."""
    pattern = re.compile(r"""["'](robot|sim|ik|planner|safety|recorder)/[a-z_]+["']""")
    offenders = []
    for path in list((REPO / "common").rglob("*.py")) + list((REPO / "services").rglob("*.py")):
        if path.name == "keys.py":
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            if pattern.search(line):
                offenders.append(f"{path.relative_to(REPO)}:{i}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


def test_default_config_loads_with_paper_values() -> None:
    """The shipped config loads and holds the paper's §2.7 dimensions."""
    cfg = load_config(DEFAULT_CONFIG)
    p = cfg.scene.person
    assert p.distance == 0.72 and p.torso_size == (0.16, 0.30, 0.38)
    assert p.head_radius == 0.15 and p.safety_radius == 0.22
    assert cfg.sim.timestep == 0.0004 and cfg.sim.publish_rate_hz >= 250  # the spoon holder's step


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_bad_values_are_named(tmp_path: Path) -> None:
    """A wrong type, an unknown key and a missing key each name the key."""
    src = DEFAULT_CONFIG.read_text()
    with pytest.raises(ConfigError, match=r"sim.timestep: expected a finite number"):
        load_config(_write(tmp_path, src.replace("timestep = 0.0004 ", 'timestep = "fast"')))
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['bogus'\]"):
        load_config(_write(tmp_path, src.replace("[sim]\n", "[sim]\nbogus = 1\n")))
    with pytest.raises(ConfigError, match="missing key 'publish_rate_hz'"):
        load_config(_write(tmp_path, re.sub(r"publish_rate_hz = .*\n", "", src)))
    with pytest.raises(ConfigError, match="publish_rate_hz"):
        load_config(_write(tmp_path, src.replace("publish_rate_hz = 250.0", "publish_rate_hz = 9000.0")))


def test_missing_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(_write(tmp_path, "[sim\n"))
    with pytest.raises(ConfigError, match=r"no \[zzz\] section"):
        load_section(DEFAULT_CONFIG, "zzz", dict)


def test_commands_are_the_keys_that_move_or_gate_the_arm() -> None:
    """The one list of command keys: trajectory, stop, scene, planner control and all of safety/**."""
    assert Keys("bed3").commands() == (
        "bed3/robot/trajectory",
        "bed3/robot/stop",
        "bed3/sim/scene",
        "bed3/planner/control",
        "bed3/safety/**",
    )


@pytest.mark.parametrize(
    "key",
    [
        "robot/trajectory",
        "bed3/robot/trajectory",
        "sim/scene",
        "a/b/sim/scene",
        "planner/control",
        "safety/status",
        "safety/reset",
        "safety/trajectory",
        "safety/alive/123-abcd",
        "bed3/safety/status",
        "safety",
    ],
)
def test_command_keys_are_recognised_under_any_namespace(key: str) -> None:
    """A key that commands or gates motion is one whatever namespace it was recorded under."""
    assert Keys.is_command(key)


@pytest.mark.parametrize(
    "key",
    [
        "robot/joint_states",
        "sim/status",
        "sim/truth/head",
        "sim/truth/contacts",
        "perception/person",
        "planner/status",
        "ik/status",
        "safety_status",
        "robot/trajectory/json",
        "sim/errors",
        "bed3/recorder/status",
        "trajectory",
    ],
)
def test_observation_keys_are_not_commands(key: str) -> None:
    """State, status, ground truth and errors are observations, whatever their namespace."""
    assert not Keys.is_command(key)


def test_a_service_space_is_everything_under_its_prefix() -> None:
    """space('sim') is sim/** (namespaced too); an unknown service is refused by name."""
    assert Keys().space("sim") == "sim/**"
    assert Keys("bed3").space("safety") == "bed3/safety/**"
    with pytest.raises(ConfigError, match="unknown service 'simulator'"):
        Keys().space("simulator")


def test_publish_rates_must_fall_on_whole_physics_steps(tmp_path: Path) -> None:
    """1 kHz joint states need a 1 ms step (at 2 ms they were rounded to 500 Hz); truth rates divide theirs."""
    # The rigid spoon at the 2 ms step (the holder needs 0.4 ms; 1 kHz needs a step that divides 1 ms).
    src = DEFAULT_CONFIG.read_text().replace("timestep = 0.0004 ", "timestep = 0.002 ")
    src = src.replace("enabled = true                  # false: the rigid spoon", "enabled = false # the rigid spoon")
    khz = src.replace("publish_rate_hz = 250.0", "publish_rate_hz = 1000.0")
    with pytest.raises(ConfigError, match=r"control_rate_hz 500 must divide .* multiple of publish_rate_hz 1000"):
        load_config(_write(tmp_path, khz.replace("timestep = 0.002", "timestep = 0.001")))
    khz = khz.replace("control_rate_hz = 500.0", "control_rate_hz = 1000.0")  # the sim publishes at a period's end
    with pytest.raises(ConfigError, match="publish_rate_hz must be in"):
        load_config(_write(tmp_path, khz))
    with pytest.raises(ConfigError, match=r"publish_rate_hz 300 does not divide the physics rate 500 Hz"):
        load_config(_write(tmp_path, src.replace("publish_rate_hz = 250.0", "publish_rate_hz = 300.0")))
    fine = load_config(_write(tmp_path, khz.replace("timestep = 0.002", "timestep = 0.001")))
    assert fine.sim.publish_rate_hz == 1000.0 and fine.sim.truth_rate_hz == 250.0
    with pytest.raises(ConfigError, match=r"truth_rate_hz 300 must divide publish_rate_hz 1000"):
        load_config(
            _write(
                tmp_path,
                khz.replace("timestep = 0.002", "timestep = 0.001").replace(
                    "truth_rate_hz = 250.0", "truth_rate_hz = 300.0"
                ),
            )
        )
