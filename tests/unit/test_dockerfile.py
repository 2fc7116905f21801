"""docker/Dockerfile and docker/constraints.txt, checked without a Docker engine (issue #7 item 1)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import yaml
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[2]
DOCKERFILE = (REPO / "docker" / "Dockerfile").read_text()
PINS = {
    canonicalize_name(name): version
    for name, version in re.findall(
        r"(?m)^([A-Za-z0-9_.-]+)==([^\s#]+)", (REPO / "docker" / "constraints.txt").read_text()
    )
}
RUNTIME = [Requirement(r) for r in tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]]


def _instructions(keyword: str) -> list[str]:
    return [line.split(None, 1)[1] for line in DOCKERFILE.splitlines() if line.startswith(keyword + " ")]


def test_one_slim_python_image_by_default_running_as_a_non_root_user() -> None:
    """The base is an ARG whose default is a slim Python of the project's version (the compose test passes a
    Debian base built locally), and the last USER is not root."""
    (base,) = _instructions("FROM")
    assert base == "${BASE}", base
    (default,) = re.findall(r"(?m)^ARG BASE=(\S+)$", DOCKERFILE)
    assert re.fullmatch(r"python:3\.1[1-9]-slim", default), default
    users = _instructions("USER")
    assert users and users[-1] not in ("root", "0"), users


def test_offscreen_rendering_is_egl() -> None:
    """MUJOCO_GL=egl is set in the image, with the EGL library installed."""
    assert re.search(r"(?m)^(ENV\s+)?\s*MUJOCO_GL=egl\b", DOCKERFILE)
    assert "libegl1" in DOCKERFILE


def test_the_install_is_pinned_by_the_constraints_file() -> None:
    """pip in the image installs the package under docker/constraints.txt, which it copies in."""
    assert any("pip install -c docker/constraints.txt" in run for run in _instructions("RUN"))
    assert any(c.startswith("docker/constraints.txt") for c in _instructions("COPY"))


def test_every_runtime_dependency_is_pinned_within_its_range() -> None:
    """Each dependency of pyproject.toml has an exact pin that satisfies the project's own range."""
    for req in RUNTIME:
        pin = PINS.get(canonicalize_name(req.name))
        assert pin is not None, f"{req.name} is not pinned in docker/constraints.txt"
        assert req.specifier.contains(pin, prereleases=True), f"{req.name}=={pin} is outside {req.specifier}"


def test_the_router_runs_the_images_pinned_zenoh() -> None:
    """Compose's router is the stack's own image running `feeding router`: the eclipse-zenoh pinned here, the same
    as every service's (no second router version to keep in step)."""
    compose = yaml.safe_load((REPO / "docker" / "compose.yaml").read_text())
    router = compose["services"]["zenoh"]
    assert router["image"] == compose["services"]["sim"]["image"] == "feeding-stack:latest"
    assert router["command"][:2] == ["feeding", "router"]
    assert (
        "eclipse-zenoh" in {canonicalize_name(r.name) for r in RUNTIME} and canonicalize_name("eclipse-zenoh") in PINS
    )
