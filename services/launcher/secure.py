"""A secure deployment written into a directory: per-principal credentials, certificates and Zenoh configs.

``feeding secure-config DIR`` and ``feeding demo --secure`` call :func:`generate`. Layout, one folder
per principal (what one process or container needs, and nothing of the others')::

    DIR/router/router.json5     the router: TLS listener requiring client certificates, the usrpwd
                                dictionary, the access-control policy of services.launcher.policy
    DIR/router/users.txt        user:password of every principal (0600)
    DIR/<principal>/zenoh.json5 a client: the router's endpoint, its certificate, user and password (0600)
    DIR/<principal>/key.pem     its private key (0600); cert.pem (CN = the principal), ca.pem
    DIR/app/operator-link.json5 the operator's client config less its password, with operator-cert.pem and
                                operator-key.pem: a reset from the feeding app needs the password typed

Passwords are random (``secrets``), one per principal. The CA's private key is never written: it signs
the certificates in memory and is dropped, so nobody can issue another certificate for this
deployment; generating again makes a new CA and new secrets. Files holding secrets are created 0600,
folders 0700, owned by whoever runs the generator, or, with ``SecureSpec.owner``, the router's and the
services' folders by that uid (a container's user, e.g. the image's uid 1000 for compose); the operator's and
the observer's stay the generator's, who uses them.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import logging
import os
import secrets
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common.errors import ConfigError
from common.keys import Keys
from services.launcher.policy import APP, OBSERVER, OPERATOR, PRINCIPALS, access_control

logger = logging.getLogger(__name__)

ROUTER = "router"
CLIENT_CONFIG = "zenoh.json5"
ROUTER_CONFIG = "router.json5"
USERS = "users.txt"
OPERATOR_LINK = "operator-link.json5"  # in the app's folder: the operator's config less its password


@dataclass(frozen=True, slots=True)
class SecureSpec:
    """What to generate."""

    namespace: str = ""  # the key prefix the policy is written for (--namespace of every service)
    host: str = "localhost"  # the router's name as clients reach it; its certificate is issued for it
    bind: str = "127.0.0.1"  # the address the router listens on
    port: int = 7447  # the router's port
    tls: bool = True  # TLS with client certificates on top of user/password; False: user/password over tcp
    mount: PurePosixPath | None = None  # where the router's and each service's folder is at run time (a container)
    tools_host: str = ""  # the router's name for the operator and observer ('' = host); their files stay where written
    days: int = 30  # certificate validity, days
    owner: int | None = None  # uid given the router's and services' folders and files (None: the generator's)

    def check(self) -> None:
        Keys(self.namespace)  # raises on a bad namespace
        if not 0 < self.port < 65536:
            raise ConfigError(f"router port must be 1-65535, got {self.port}")
        if self.days < 1:
            raise ConfigError(f"certificate validity must be at least 1 day, got {self.days}")
        if self.owner is not None and self.owner < 0:
            raise ConfigError(f"owner must be a uid (0 or more), got {self.owner}")
        for host in (self.host, self.tools_host or self.host):
            if not host or "/" in host or ":" in host:
                raise ConfigError(f"router host {host!r} must be a host name or an IPv4 address")

    @property
    def protocol(self) -> str:
        return "tls" if self.tls else "tcp"

    @property
    def connect(self) -> str:
        """The endpoint the services connect to."""
        return f"{self.protocol}/{self.host}:{self.port}"

    @property
    def tools_connect(self) -> str:
        """The endpoint the operator and the observer connect to (from outside the containers, with --mount)."""
        return f"{self.protocol}/{self.tools_host or self.host}:{self.port}"

    @property
    def listen(self) -> str:
        """The endpoint the router listens on."""
        return f"{self.protocol}/{self.bind}:{self.port}"


@dataclass(frozen=True, slots=True)
class Deployment:
    """Where a generated deployment's files are."""

    root: Path
    spec: SecureSpec

    @property
    def router_config(self) -> Path:
        return self.root / ROUTER / ROUTER_CONFIG

    @property
    def operator_link(self) -> Path:
        """The feeding app's ``--operator-link``: the operator's config less its password."""
        return self.root / APP / OPERATOR_LINK

    def client_config(self, principal: str) -> Path:
        """The Zenoh config of ``principal`` (``--zenoh-config`` of its process)."""
        if principal not in PRINCIPALS:
            raise ConfigError(f"no credential for {principal!r}; principals: {', '.join(PRINCIPALS)}")
        return self.root / principal / CLIENT_CONFIG


def generate(root: Path, spec: SecureSpec) -> Deployment:
    """Write a fresh secure deployment into ``root`` (created; files already there are replaced)."""
    spec.check()
    root = root.resolve()  # the configs name their files by absolute path: they work from any directory
    _mkdir(root, None)
    ca_key, ca_cert = _new_ca(spec.days)
    passwords = {name: secrets.token_urlsafe(24) for name in PRINCIPALS}  # [A-Za-z0-9_-]: no ':' to escape
    for name in (ROUTER, *PRINCIPALS):
        folder = root / name
        tool = name in (OPERATOR, OBSERVER)  # used where written (with --mount: on the host, not in a container)
        seen = spec.mount if spec.mount is not None and not tool else folder  # the folder as its process sees it
        owner = None if tool else spec.owner  # a container reads its folder as its own user: 0600 must be its
        _mkdir(folder, owner)
        if spec.tls:
            key, cert = _new_leaf(ca_key, ca_cert, name, spec, server=name == ROUTER)
            _write(folder / "key.pem", _key_pem(key), owner, secret=True)
            _write(folder / "cert.pem", cert.public_bytes(serialization.Encoding.PEM), owner)
            _write(folder / "ca.pem", ca_cert.public_bytes(serialization.Encoding.PEM), owner)
        if name == ROUTER:
            users = "".join(f"{user}:{password}\n" for user, password in passwords.items())
            _write(folder / USERS, users.encode(), owner, secret=True)
            text = _json5(_router_config(spec, seen), f"the router of a secure deployment ({spec.listen})")
            _write(folder / ROUTER_CONFIG, text, owner, secret=True)
        else:
            endpoint = spec.tools_connect if tool else spec.connect
            text = _json5(_client_config(endpoint, spec, seen, name, passwords[name]), f"the {name!r} credential")
            _write(folder / CLIENT_CONFIG, text, owner, secret=True)
    _write_operator_link(root, spec)
    logger.info("secure deployment for %s written to %s", spec.connect, root)
    return Deployment(root, spec)


def _write_operator_link(root: Path, spec: SecureSpec) -> None:
    """The feeding app's way to the operator's credential for a caregiver's reset: the operator's client config
    less its user and password (the caregiver types the password on the page) and, with TLS, a copy of the
    operator's certificate and key, so that the password is the one secret the app lacks."""
    folder = root / APP
    seen = spec.mount if spec.mount is not None else folder
    conf = _client_config(spec.connect, spec, seen, OPERATOR, "")
    del conf["transport"]["auth"]  # zenoh takes a user only with its password: the app adds both (services/app/)
    if spec.tls:
        tls = conf["transport"]["link"]["tls"]
        for name, field in (("cert.pem", "connect_certificate"), ("key.pem", "connect_private_key")):
            secret = name == "key.pem"
            _write(folder / f"operator-{name}", (root / OPERATOR / name).read_bytes(), spec.owner, secret=secret)
            tls[field] = str(seen / f"operator-{name}")
    text = _json5(conf, "the operator's credential for the feeding app's resets, less its password")
    _write(folder / OPERATOR_LINK, text, spec.owner)


# -- configs


def _tls_files(seen: Path | PurePosixPath, side: str) -> dict[str, Any]:
    return {
        "root_ca_certificate": str(seen / "ca.pem"),
        f"{side}_certificate": str(seen / "cert.pem"),
        f"{side}_private_key": str(seen / "key.pem"),
        "enable_mtls": True,  # the router asks every client for a certificate signed by this deployment's CA
    }


def _link(spec: SecureSpec, seen: Path | PurePosixPath, side: str) -> dict[str, Any]:
    link: dict[str, Any] = {"protocols": [spec.protocol]}  # nothing but this protocol is opened or accepted
    if spec.tls:
        link["tls"] = _tls_files(seen, side)
    return link


def _router_config(spec: SecureSpec, seen: Path | PurePosixPath) -> dict[str, Any]:
    return {
        "mode": "router",
        "listen": {"endpoints": [spec.listen]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": _link(spec, seen, "listen"),
            "auth": {"usrpwd": {"dictionary_file": str(seen / USERS)}},
        },
        "access_control": access_control(Keys(spec.namespace), tls=spec.tls),
    }


def _client_config(
    endpoint: str, spec: SecureSpec, seen: Path | PurePosixPath, user: str, password: str
) -> dict[str, Any]:
    # A client links to the router only: no listener, no scouting, so no peer link can bypass the rules.
    return {
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": _link(spec, seen, "connect"),
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def _json5(conf: dict[str, Any], what: str) -> bytes:
    header = f"// {what}, written by `feeding secure-config` (services/launcher/secure.py); do not edit.\n"
    return (header + json.dumps(conf, indent=2) + "\n").encode()


# -- certificates


def _name(cn: str) -> x509.Name:
    org = x509.NameAttribute(NameOID.ORGANIZATION_NAME, "feeding-stack")
    return x509.Name([org, x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _validity(builder: x509.CertificateBuilder, days: int) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    return builder.not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(
        now + datetime.timedelta(days=days)
    )


def _new_ca(days: int) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = _name("feeding-stack deployment CA")
    builder = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )
    return key, _validity(builder, days).sign(key, hashes.SHA256())


def _san(spec: SecureSpec) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for host in dict.fromkeys((spec.host, spec.bind, spec.tools_host or spec.host)):
        try:
            ip = ipaddress.ip_address(host)
        except ValueError:
            names.append(x509.DNSName(host))
            continue
        if not ip.is_unspecified:  # 0.0.0.0: listening everywhere is not a name to verify
            names.append(x509.IPAddress(ip))
    return names


def _new_leaf(
    ca_key: ec.EllipticCurvePrivateKey, ca_cert: x509.Certificate, cn: str, spec: SecureSpec, *, server: bool
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    usage = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
            critical=False,
        )
    )
    if server:
        builder = builder.add_extension(x509.SubjectAlternativeName(_san(spec)), critical=False)
    return key, _validity(builder, spec.days).sign(ca_key, hashes.SHA256())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    pem, pkcs8 = serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8
    return key.private_bytes(pem, pkcs8, serialization.NoEncryption())


# -- files


def _mkdir(path: Path, owner: int | None) -> None:
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    if owner is not None:
        _chown(path, owner)


def _write(path: Path, data: bytes, owner: int | None, *, secret: bool = False) -> None:
    """Write ``data``; a ``secret`` is 0600 from its creation on (never readable by others, not even briefly),
    and belongs to ``owner`` (None: the generator) before anything is written into it."""
    mode = 0o600 if secret else 0o644
    if path.exists():
        path.unlink()  # O_CREAT keeps an existing file's mode: start afresh
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "wb") as f:
        if owner is not None:
            _chown(path, owner, fd)
        f.write(data)


def _chown(path: Path, owner: int, fd: int | None = None) -> None:
    """Give ``path`` (open as ``fd``, if given) to uid ``owner``, its group unchanged: 0700 and 0600 grant the
    group nothing."""
    if owner == os.geteuid():
        return  # already its owner's
    try:
        if fd is None:
            os.chown(path, owner, -1)
        else:
            os.fchown(fd, owner, -1)
    except PermissionError as exc:
        raise ConfigError(
            f"cannot give {path} to uid {owner} ({exc.strerror}): only root may give files away. Run "
            f"`feeding secure-config` as root (sudo), or as uid {owner}, or pass --owner $(id -u) and run the "
            "containers as that uid"
        ) from exc
