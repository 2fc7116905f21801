"""docker/compose.yaml, checked without a Docker engine: commands, mounts, credentials, dependencies, endpoints."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path, PurePosixPath
from typing import Any

import pytest
import yaml

from common.keys import SERVICES as SERVICE_NAMES
from common.keys import Keys
from services.launcher.__main__ import COMPOSE_MOUNT, COMPOSE_UID, main
from services.launcher.policy import SERVICE_PRINCIPALS

REPO = Path(__file__).resolve().parents[2]
DOCKER = REPO / "docker"
COMPOSE = yaml.safe_load((DOCKER / "compose.yaml").read_text())
SERVICES: dict[str, dict[str, Any]] = COMPOSE["services"]
SCRIPTS = set(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"])
ROUTER = "zenoh"
KEYS = Keys()
# Every concrete key common/keys.py builds (its properties, wildcards left out): the only place keys come from.
KNOWN_KEYS = {k for n, v in vars(Keys).items() if isinstance(v, property) and "*" not in (k := getattr(KEYS, n))}
GENERATED = "${FEEDING_GENERATED:-./generated}/"  # `feeding secure-config docker/generated --compose` writes it
ROUTER_PORT = "${FEEDING_ROUTER_PORT:-7447}"  # the router's port on the host
CLIENT_CONFIG = str(COMPOSE_MOUNT / "zenoh.json5")


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """What `feeding secure-config DIR --compose` writes, as the compose file's mounts expect it."""
    out = tmp_path_factory.mktemp("compose") / "generated"
    # --owner: as the generator's user, so that this runs unprivileged too (the compose default needs root, or
    # uid 1000: test_compose_gives_the_services_folders_to_the_images_user).
    assert main(["secure-config", str(out), "--compose", "--owner", str(os.geteuid())]) == 0
    return out


def test_compose_gives_the_services_folders_to_the_images_user(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`feeding secure-config --compose` writes for the image's user (uid COMPOSE_UID): a container reads its 0600
    credential as that user, whoever generated it; --owner replaces it."""
    import services.launcher.secure as secure

    specs: list[secure.SecureSpec] = []

    def generate(root: Path, spec: secure.SecureSpec) -> secure.Deployment:
        specs.append(spec)
        return secure.Deployment(root, spec)

    monkeypatch.setattr(secure, "generate", generate)
    assert main(["secure-config", str(tmp_path / "a"), "--compose"]) == 0
    assert main(["secure-config", str(tmp_path / "b"), "--compose", "--owner", "1234"]) == 0
    assert main(["secure-config", str(tmp_path / "c")]) == 0
    assert [s.owner for s in specs] == [COMPOSE_UID, 1234, None]


def read_json5(path: Path) -> dict[str, Any]:
    """A generated config: JSON behind a one-line comment."""
    return json.loads(path.read_text().split("\n", 1)[1])


def split_volume(vol: str) -> list[str]:
    """host:target[:mode], the host side perhaps a ${VAR:-default} whose ':-' is not a separator."""
    m = re.fullmatch(r"(\$\{[^}]*\}[^:]*|[^:]*):(.*)", vol)
    assert m, vol
    return [m.group(1), *m.group(2).split(":")]


def own_folder(name: str) -> str:
    """The host folder mounted at the credential mount point in service ``name``'s container."""
    mounts = [split_volume(v) for v in SERVICES[name].get("volumes", [])]
    (host,) = [m[0] for m in mounts if m[1] == str(COMPOSE_MOUNT)]
    assert [m[2] for m in mounts if m[1] == str(COMPOSE_MOUNT)] == ["ro"], f"{name} mounts its credential writable"
    return host


def test_compose_matches_the_compose_spec() -> None:
    """check-jsonschema validates the file against the Compose specification (as CI does)."""
    exe = shutil.which("check-jsonschema", path=str(Path(sys.executable).parent)) or shutil.which("check-jsonschema")
    assert exe, "check-jsonschema is a test dependency (pip install -e '.[test]')"
    out = subprocess.run(
        [exe, "--builtin-schema", "vendor.compose-spec", str(DOCKER / "compose.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_every_service_runs_the_stacks_own_image() -> None:
    """Nothing is pulled from a registry: the router too runs the stack's image (`feeding router`, the same
    eclipse-zenoh as every service), built from docker/Dockerfile."""
    for name, svc in SERVICES.items():
        assert svc["image"] == "feeding-stack:latest", name
        assert svc["build"] == {"context": "..", "dockerfile": "docker/Dockerfile"}, name
    assert SERVICES[ROUTER]["command"][:2] == ["feeding", "router"]


def test_the_image_user_is_the_one_credentials_are_written_for() -> None:
    """`feeding secure-config --compose` gives the services' folders to COMPOSE_UID: the Dockerfile's user."""
    text = (DOCKER / "Dockerfile").read_text()
    assert f"useradd --create-home --uid {COMPOSE_UID} feeding" in text
    assert "\nUSER feeding\n" in text


def test_every_service_with_a_credential_runs_and_none_without() -> None:
    """The services of compose are exactly those the secure policy gives a credential."""
    assert set(SERVICES) - {ROUTER} == set(SERVICE_PRINCIPALS)


@pytest.mark.parametrize("name", sorted(set(SERVICES) - {ROUTER}))
def test_service_command_is_a_console_script_with_its_own_credential(name: str, generated: Path) -> None:
    """Each service runs one of the package's console scripts with --zenoh-config of its own folder only, which
    the generator writes as a TLS client of the router service (no peer mode, no listener, no endpoint override)."""
    cmd = SERVICES[name]["command"]
    assert cmd[0] in SCRIPTS, cmd
    assert cmd[cmd.index("--zenoh-config") + 1] == CLIENT_CONFIG
    assert not {"--mode", "--connect", "--listen", "--multicast"} & set(cmd), cmd
    assert own_folder(name) == GENERATED + name
    conf = read_json5(generated / name / "zenoh.json5")
    assert conf["mode"] == "client" and conf["connect"]["endpoints"] == [f"tls/{ROUTER}:7447"]
    assert conf["transport"]["auth"]["usrpwd"]["user"] == name
    tls = conf["transport"]["link"]["tls"]
    assert {tls["connect_certificate"], tls["connect_private_key"], tls["root_ca_certificate"]} == {
        str(COMPOSE_MOUNT / f) for f in ("cert.pem", "key.pem", "ca.pem")
    }


def test_the_router_runs_the_generated_secure_config(generated: Path) -> None:
    """The router mounts its own generated folder and runs its router.json5: TLS with client certificates,
    the usrpwd dictionary, access control, every file it names under the mount point."""
    cmd = SERVICES[ROUTER]["command"]
    path = PurePosixPath(cmd[cmd.index("--zenoh-config") + 1])
    assert path.parent == COMPOSE_MOUNT and own_folder(ROUTER) == GENERATED + "router"
    conf = read_json5(generated / "router" / path.name)
    assert conf["listen"]["endpoints"] == ["tls/0.0.0.0:7447"]
    assert SERVICES[ROUTER]["ports"] == [f"{ROUTER_PORT}:7447"]
    assert conf["transport"]["link"]["tls"]["enable_mtls"] is True
    assert conf["transport"]["auth"]["usrpwd"]["dictionary_file"] == str(COMPOSE_MOUNT / "users.txt")
    assert conf["access_control"]["enabled"] is True and conf["access_control"]["default_permission"] == "deny"
    for f in ("users.txt", "cert.pem", "key.pem", "ca.pem"):
        assert (generated / "router" / f).is_file(), f


def test_generated_secrets_stay_out_of_git_and_the_image() -> None:
    """docker/generated is ignored by git and left out of the image's build context."""
    assert "generated/" in (DOCKER / ".gitignore").read_text().split()
    assert "docker/generated" in (REPO / ".dockerignore").read_text().split()


@pytest.mark.parametrize("name", sorted(SERVICES))
def test_depends_on_and_mounts_exist(name: str, generated: Path) -> None:
    """Every depends_on names a service; every mounted file or folder exists in the repo, or (the credentials)
    in what the generator writes."""
    svc = SERVICES[name]
    deps = svc.get("depends_on", {})
    assert set(deps) <= set(SERVICES), deps
    for vol in svc.get("volumes", []):
        host = split_volume(vol)[0]
        if host.endswith("runs}"):
            continue  # the recorder's output volume is created on first run
        if host.startswith(GENERATED):
            assert (generated / host.removeprefix(GENERATED)).is_dir(), f"{name} mounts {host}, never generated"
            continue
        assert (DOCKER / host).resolve().exists(), f"{name} mounts {host}, which is not in the repo"


@pytest.mark.parametrize("name", sorted(set(SERVICES) - {ROUTER}))
def test_health_checks_use_status_keys(name: str) -> None:
    """Every service but the router has a health check: `feeding health` on a key of common/keys.py, via the router."""
    assert "healthcheck" in SERVICES[name], f"{name} has no healthcheck"
    test = SERVICES[name]["healthcheck"]["test"]
    assert test[:3] == ["CMD", "feeding", "health"]
    assert test[test.index("--zenoh-config") + 1] == CLIENT_CONFIG  # the container's own credential
    flag = "--key" if "--key" in test else "--query"
    assert test[test.index(flag) + 1] in KNOWN_KEYS


def test_restart_policies_fit_the_roles() -> None:
    """The safety monitor always restarts; the sim keeps running (and holds) while it is gone."""
    assert SERVICES["safety"]["restart"] == "always"
    assert SERVICES["sim"]["restart"] in ("unless-stopped", "always")


def test_router_config_parses_with_access_control() -> None:
    """zenoh itself loads docker/zenoh-router.json5 (the key-space-only router of `feeding router` and the
    multi-host test), access control on, only the stack's keys allowed."""
    import json

    import zenoh

    conf = zenoh.Config.from_file(str(DOCKER / "zenoh-router.json5"))
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    allowed = {k for rule in acl["rules"] if "put" in rule["messages"] for k in rule["key_exprs"]}
    assert allowed == {"**/robot/**"} | {f"**/{service}/**" for service in SERVICE_NAMES}


@pytest.mark.parametrize("name", ["sim", "safety"])
def test_containers_may_take_their_configured_priority(name: str) -> None:
    """A non-root process lowers its nice only to 20 - RLIMIT_NICE and takes SCHED_FIFO only up to RLIMIT_RTPRIO:
    compose grants both what the config asks."""
    data = tomllib.loads((REPO / "config" / "feeding.toml").read_text())
    nice = data[name]["nice"]
    assert nice < 0, f"[{name}] nice = {nice}: nothing to grant"
    assert 20 - SERVICES[name]["ulimits"]["nice"] <= nice, SERVICES[name].get("ulimits")
    rt = data[name]["realtime_priority"]
    assert 0 < rt <= SERVICES[name]["ulimits"]["rtprio"], SERVICES[name].get("ulimits")


def test_the_no_sys_resource_override_replaces_only_the_raised_rlimits() -> None:
    """docker/compose.no-sys-resource.yaml (for hosts without CAP_SYS_RESOURCE) replaces, with !override, the
    ulimits of exactly the services that raise them, by nofile and nproc below this kind of host's, and nothing else."""

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_constructor("!override", lambda loader, node: ("override", loader.construct_mapping(node)))
    override = yaml.load((DOCKER / "compose.no-sys-resource.yaml").read_text(), Loader=Loader)
    raised = {name for name, svc in SERVICES.items() if "ulimits" in svc}
    assert set(override["services"]) == raised
    for name, svc in override["services"].items():
        assert svc == {"ulimits": ("override", {"nofile": 1024, "nproc": 1024})}, name
