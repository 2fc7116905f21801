"""services/launcher/secure.py: the files of a secure deployment, their secrets, permissions and certificates."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path, PurePosixPath

import pytest
import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from common.errors import ConfigError
from services.launcher.policy import OBSERVER, OPERATOR, PRINCIPALS
from services.launcher.secure import OPERATOR_LINK, Deployment, SecureSpec, generate


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate(tmp_path_factory.mktemp("secure") / "dep", SecureSpec(port=7999)).root


def load(path: Path) -> dict:
    """The config as zenoh loads it (which checks it against zenoh's schema), read back as a dict."""
    zenoh.Config.from_file(str(path))
    header, body = path.read_text().split("\n", 1)
    assert header.startswith("// ")
    return json.loads(body)


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_every_principal_gets_a_client_config_zenoh_loads(deployment: Path) -> None:
    """Each principal's zenoh.json5 is a client of the router's TLS endpoint with its own user, no listener."""
    for name in PRINCIPALS:
        conf = load(deployment / name / "zenoh.json5")
        assert conf["mode"] == "client"
        assert conf["connect"]["endpoints"] == ["tls/localhost:7999"]
        assert conf["transport"]["auth"]["usrpwd"]["user"] == name
        assert conf["transport"]["link"]["protocols"] == ["tls"]
        assert conf["scouting"]["multicast"]["enabled"] is False


def test_passwords_are_random_per_principal_and_in_the_routers_dictionary(deployment: Path, tmp_path: Path) -> None:
    """users.txt holds user:password for every principal; no two alike, and a second deployment's differ."""
    users = dict(line.split(":", 1) for line in (deployment / "router" / "users.txt").read_text().splitlines())
    assert set(users) == set(PRINCIPALS)
    assert len(set(users.values())) == len(users) and all(len(p) >= 32 for p in users.values())
    for name in PRINCIPALS:
        assert load(deployment / name / "zenoh.json5")["transport"]["auth"]["usrpwd"]["password"] == users[name]
    again = generate(tmp_path / "again", SecureSpec(port=7999)).root
    other = dict(line.split(":", 1) for line in (again / "router" / "users.txt").read_text().splitlines())
    assert set(other.values()).isdisjoint(users.values())


def test_secrets_are_readable_by_their_owner_only(deployment: Path) -> None:
    """Folders are 0700; configs, the dictionary and private keys 0600; certificates may be public."""
    assert mode(deployment) == 0o700
    for folder in deployment.iterdir():
        assert mode(folder) == 0o700, folder
        for f in folder.iterdir():
            if f.name in ("zenoh.json5", "router.json5", "users.txt", "key.pem", "operator-key.pem"):
                assert mode(f) == 0o600, f
            else:
                assert f.name in ("cert.pem", "ca.pem", "operator-cert.pem", OPERATOR_LINK), f
                assert "PRIVATE" not in f.read_text(), f


def test_the_apps_operator_link_is_the_operators_credential_less_its_password(deployment: Path) -> None:
    """app/operator-link.json5: the operator's user and a copy of its certificate and key, no password: a reset from
    the feeding app needs the password typed by the caregiver; with it, the link is the operator's config."""
    conf = load(deployment / "app" / OPERATOR_LINK)
    operator = load(deployment / OPERATOR / "zenoh.json5")
    assert "auth" not in conf["transport"]  # zenoh takes a user only with a password: the app adds both
    assert conf["connect"] == operator["connect"] and conf["mode"] == "client"
    tls = conf["transport"]["link"]["tls"]
    for name, field in (("cert.pem", "connect_certificate"), ("key.pem", "connect_private_key")):
        assert tls[field] == str(deployment / "app" / f"operator-{name}")
        assert (deployment / "app" / f"operator-{name}").read_bytes() == (deployment / OPERATOR / name).read_bytes()
    for field in ("connect_certificate", "connect_private_key", "root_ca_certificate"):  # the app's copies
        operator["transport"]["link"]["tls"][field] = tls[field]
    del operator["transport"]["auth"]
    assert conf == operator


def test_the_router_requires_client_certificates_and_passwords(deployment: Path) -> None:
    """router.json5: TLS only, mutual authentication, the usrpwd dictionary, access control on."""
    conf = load(deployment / "router" / "router.json5")
    assert conf["mode"] == "router" and conf["listen"]["endpoints"] == ["tls/127.0.0.1:7999"]
    link = conf["transport"]["link"]
    assert link["protocols"] == ["tls"] and link["tls"]["enable_mtls"] is True
    assert conf["transport"]["auth"]["usrpwd"]["dictionary_file"] == str(deployment / "router" / "users.txt")
    assert conf["access_control"]["enabled"] is True


def test_certificates_name_their_principal_and_chain_to_the_deployments_ca(deployment: Path) -> None:
    """Each client certificate's CN is its principal, issued by ca.pem; the router's names its host; the CA's
    private key is in no file (no one can issue another certificate)."""
    ca = x509.load_pem_x509_certificate((deployment / "router" / "ca.pem").read_bytes())
    keys = [p.read_bytes() for p in deployment.glob("*/key.pem")]
    for name in ("router", *PRINCIPALS):
        cert = x509.load_pem_x509_certificate((deployment / name / "cert.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == name
        cert.verify_directly_issued_by(ca)
        assert (deployment / name / "ca.pem").read_bytes() == (deployment / "router" / "ca.pem").read_bytes()
    router = x509.load_pem_x509_certificate((deployment / "router" / "cert.pem").read_bytes())
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "localhost" in san.get_values_for_type(x509.DNSName)
    ca_public = ca.public_key()
    assert isinstance(ca_public, ec.EllipticCurvePublicKey)
    for pem in keys:
        key = serialization.load_pem_private_key(pem, password=None)
        assert key.public_key() != ca_public


def test_a_mount_point_is_what_the_containers_configs_name(tmp_path: Path) -> None:
    """With --mount (compose), the router's and the services' files are named under the mount point and the services
    reach the router by its service name; the operator and observer stay host tools (their files where written,
    the router by the tools host, which its certificate names too)."""
    spec = SecureSpec(host="zenoh", bind="0.0.0.0", mount=PurePosixPath("/etc/feeding/zenoh"), tools_host="localhost")
    dep = generate(tmp_path / "compose", spec)
    sim = load(dep.client_config("sim"))
    assert sim["connect"]["endpoints"] == ["tls/zenoh:7447"]
    assert sim["transport"]["link"]["tls"]["connect_certificate"] == "/etc/feeding/zenoh/cert.pem"
    router = load(dep.router_config)
    assert router["listen"]["endpoints"] == ["tls/0.0.0.0:7447"]
    assert router["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/etc/feeding/zenoh/users.txt"
    operator = load(dep.client_config("operator"))
    assert operator["connect"]["endpoints"] == ["tls/localhost:7447"]
    assert operator["transport"]["link"]["tls"]["connect_certificate"] == str(dep.root / "operator" / "cert.pem")
    cert = x509.load_pem_x509_certificate((dep.root / "router" / "cert.pem").read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["zenoh", "localhost"] and not san.get_values_for_type(
        x509.IPAddress
    )


def test_configs_name_their_files_by_absolute_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A deployment written to a relative directory names absolute paths: it works from any working directory."""
    monkeypatch.chdir(tmp_path)
    dep = generate(Path("rel"), SecureSpec())
    tls = load(dep.client_config("ik"))["transport"]["link"]["tls"]
    assert tls["connect_private_key"] == str(tmp_path / "rel" / "ik" / "key.pem")


def test_without_tls_there_are_no_certificates(tmp_path: Path) -> None:
    """--no-tls: user/password over tcp, no key or certificate files."""
    dep = generate(tmp_path / "plain", SecureSpec(tls=False))
    assert not list(dep.root.glob("*/*.pem"))
    assert load(dep.client_config("planner"))["connect"]["endpoints"] == ["tcp/localhost:7447"]


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        (SecureSpec(port=0), "router port must be 1-65535, got 0"),
        (SecureSpec(days=0), "at least 1 day, got 0"),
        (SecureSpec(host="tls/x"), "must be a host name"),
        (SecureSpec(namespace="a*"), "namespace 'a\\*'"),
        (SecureSpec(owner=-1), "owner must be a uid \\(0 or more\\), got -1"),
    ],
)
def test_bad_specs_are_refused_by_name(tmp_path: Path, spec: SecureSpec, match: str) -> None:
    """A bad port, validity, host or namespace raises ConfigError naming the value, and writes nothing."""
    with pytest.raises(ConfigError, match=match):
        generate(tmp_path / "bad", spec)
    assert not (tmp_path / "bad").exists()


def test_an_unknown_principal_has_no_config(deployment: Path) -> None:
    """Asking for a credential nobody was given names the principals there are."""
    with pytest.raises(ConfigError, match="no credential for 'viz'; principals: sim"):
        Deployment(deployment, SecureSpec()).client_config("viz")


def owners(root: Path) -> dict[str, set[int]]:
    """Each folder's owner and its files' owners, by folder name."""
    return {f.name: {f.stat().st_uid} | {g.stat().st_uid for g in f.iterdir()} for f in root.iterdir()}


@pytest.mark.skipif(os.geteuid() != 0, reason="giving files to another uid needs root")
def test_an_owner_gets_the_router_and_services_folders_and_the_tools_stay_the_generators(tmp_path: Path) -> None:
    """owner=1000 (compose's image user): the router's and every service's folder and files are uid 1000's, still
    0700/0600; the operator's and observer's stay root's, who runs the host tools."""
    dep = generate(tmp_path / "dep", SecureSpec(owner=1000))
    got = owners(dep.root)
    assert got == {name: ({0} if name in (OPERATOR, OBSERVER) else {1000}) for name in ("router", *PRINCIPALS)}
    assert mode(dep.root / "sim" / "key.pem") == 0o600 and mode(dep.root / "sim") == 0o700
    assert dep.root.stat().st_uid == 0


def test_an_owner_it_may_not_give_files_to_is_refused_saying_what_to_do(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where chown is refused (not root), generate raises ConfigError naming the uid and the ways out."""

    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "chown", refuse)
    monkeypatch.setattr(os, "fchown", refuse)
    uid = os.geteuid() + 1
    with pytest.raises(ConfigError, match=f"cannot give .*router to uid {uid} .*as root \\(sudo\\), or as uid {uid}"):
        generate(tmp_path / "dep", SecureSpec(owner=uid))


def test_an_owner_who_runs_the_generator_needs_no_chown(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """owner = the generator's own uid (compose's uid 1000 on a desktop): nothing to give away, nothing refused."""

    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "chown", refuse)
    monkeypatch.setattr(os, "fchown", refuse)
    dep = generate(tmp_path / "dep", SecureSpec(owner=os.geteuid()))
    assert set().union(*owners(dep.root).values()) == {os.geteuid()}
