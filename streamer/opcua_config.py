"""The OPC UA gateway's settings: its own file (``opcua.yaml``), and the users file it names.

The gateway (``cfstream opcua``, :mod:`cfstream.streamer.opcua`) is a process of its own with
its own file rather than a section of the daemon's config: the daemon re-reads its config on
SIGHUP and validates every job against it, and neither should carry the gateway's endpoint,
certificate paths or user list (nor be reloaded when they change). Validated like every file
of cfstream (:mod:`cfstream.schema`: strict, unknown keys refused, one line naming the key
path). The models live here, below the gateway, because docs/reference/ is generated from them
(:mod:`cfstream.streamer.reference`). In short::

    endpoint: opc.tcp://127.0.0.1:4840/cfstream       # loopback unless changed
    security:
      policies: [Basic256Sha256_SignAndEncrypt, Basic256Sha256_Sign]   # add None: unencrypted
      certificate: /etc/cfstream/opcua/server-cert.pem
      private_key: /etc/cfstream/opcua/server-key.pem   # mode 0600: refused if group/world
      users_file: /etc/cfstream/opcua/users.yaml        # mode 0600, passwords hashed (scrypt)
      client_certificates: [{certificate: plc.pem, role: operator}]
      anonymous: false                                  # true: anonymous may read, never move

The users file::

    users:
      plc1: {role: operator, password: "scrypt$16384$8$1$<salt>$<hash>"}   # may move
      scada: {role: viewer, password: "scrypt$..."}                         # may only read
"""

from __future__ import annotations

import ipaddress
import os
import re
import stat
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import urlsplit

from pydantic import Field, field_validator, model_validator

from cfstream.errors import ConfigError
from cfstream.schema import OneOf, Section, Text, problem, setting, validate
from cfstream.textfile import read_text
from cfstream.yamlfile import parse_yaml

#: the security policies offered, by the names the file uses
POLICIES = ("None", "Basic256Sha256_Sign", "Basic256Sha256_SignAndEncrypt")
#: what a user or a client certificate may do: read only, or read and call the methods
ROLES = ("viewer", "operator")
DEFAULT_ENDPOINT = "opc.tcp://127.0.0.1:4840/cfstream"
#: a password hash as :mod:`cfstream.streamer.opcua.users` writes it
HASH_FORMAT = re.compile(r"^scrypt\$\d+\$\d+\$\d+\$[A-Za-z0-9+/=]+\$[A-Za-z0-9+/=]+$")


class ClientCertificate(Section):
    """A client certificate that logs in as a user (an X509 identity token)."""

    certificate: Text = setting("the client's certificate file (PEM or DER)")
    role: Annotated[str, OneOf(ROLES)] = setting("viewer reads; operator also moves")
    name: Text | None = setting("the user's name in the log (default: the file's name)", None)


class SecuritySection(Section):
    """Who may connect, and how: encryption, users, anonymous access."""

    policies: Annotated[list[Annotated[str, OneOf(POLICIES)]], Field(min_length=1)] = setting(
        "the security policies offered; without None every connection is signed, or signed "
        "and encrypted, with Basic256Sha256",
        ["Basic256Sha256_SignAndEncrypt", "Basic256Sha256_Sign"])
    certificate: Text | None = setting(
        "the server's certificate (PEM or DER); required by the Basic256Sha256 policies", None)
    private_key: Text | None = setting(
        "the server's private key (PEM); must not be readable by group or others", None)
    users_file: Text | None = setting(
        "users with hashed passwords and roles (`cfstream opcua --hash-password` makes a "
        "hash); must not be readable by group or others", None)
    client_certificates: list[ClientCertificate] = setting(
        "client certificates that log in as users", [])
    anonymous: bool = setting("let clients in without a user: read only, never a method", False)

    @model_validator(mode="after")
    def _complete(self) -> SecuritySection:
        secure = [p for p in self.policies if p != "None"]
        if secure and (self.certificate is None or self.private_key is None):
            missing = "certificate" if self.certificate is None else "private_key"
            raise problem(f"required by {secure[0]}", missing)
        if self.client_certificates and not secure:
            raise problem("client certificates need a Basic256Sha256 policy", "policies")
        if len(set(self.policies)) != len(self.policies):
            raise problem("names a policy twice", "policies")
        return self


class GatewayFile(Section):
    """The OPC UA gateway's file (``opcua.yaml``)."""

    endpoint: Text = setting(
        "where the server listens: opc.tcp://HOST:PORT/PATH (loopback by default; 0.0.0.0 "
        "for every interface)", DEFAULT_ENDPOINT)
    security: SecuritySection = setting("who may connect, and how (required: the default "
                                        "policies need a certificate)")
    poll_interval: float = setting(
        "how often the daemon's telemetry is read and the values updated", 0.05, unit="s",
        ge=0.01, le=1.0)
    request_timeout: float = setting(
        "longest wait for the daemon's answer to one request; then the call gets "
        "BadCommunicationError", 5.0, unit="s", gt=0, le=60)
    max_sessions: int = setting("sessions served at once", 32, ge=1, le=1000)
    max_calls_per_second: float = setting(
        "method calls passed on to the daemon per second, all sessions together (a burst of "
        "as many is let through); more are refused with BadTooManyOperations. Stop and "
        "Cancel are never held back", 10.0, unit="1/s", gt=0, le=1000)

    @field_validator("endpoint")
    @classmethod
    def _endpoint(cls, value: str) -> str:
        parts = urlsplit(value)
        if parts.scheme != "opc.tcp" or not parts.hostname:
            raise problem(f"must be opc.tcp://HOST:PORT/PATH, got {value!r}")
        try:
            port = parts.port
        except ValueError:
            raise problem(f"has no valid port: {value!r}") from None
        if port is None:
            raise problem(f"needs a port: {value!r}")
        return value


class UserEntry(Section):
    """One user of the users file."""

    role: Annotated[str, OneOf(ROLES)] = setting("viewer reads; operator also moves")
    password: Text = setting("the password's scrypt hash (`cfstream opcua --hash-password`)")

    @field_validator("password")
    @classmethod
    def _hashed(cls, value: str) -> str:
        if not HASH_FORMAT.match(value):
            raise problem("must be a hash made by `cfstream opcua --hash-password`, "
                          "not a password")
        return value


class UsersFile(Section):
    """The users file: each user's role and password hash."""

    users: dict[Annotated[str, Field(min_length=1, max_length=128)], UserEntry] = setting(
        "users by name")


def is_loopback(endpoint: str) -> bool:
    """Whether ``endpoint``'s host is a loopback address (or ``localhost``)."""
    host = urlsplit(endpoint).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def private_file(path: str, key: str, shown: str) -> None:
    """Refuse (ConfigError at ``key``, naming the file as the settings give it: ``shown``) a
    secret file that group or others may read or write: a password hash or a private key is
    for the service alone."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise ConfigError(key, f"cannot read {shown}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(key, f"{shown} is readable or writable by group or others "
                               f"(mode {stat.S_IMODE(mode):04o}); chmod 600 it")


def load_gateway(path: str) -> tuple[GatewayFile, dict[str, UserEntry]]:
    """The gateway's settings from ``path`` and the users of its users file, validated; the
    secret files are checked to be the service's alone (ConfigError otherwise)."""
    settings = validate(GatewayFile, parse_yaml(read_text(path, "OPC UA config"), path),
                        source=path)
    security = settings.security
    for name, value in (("private_key", security.private_key),
                        ("users_file", security.users_file)):
        if value is not None:
            private_file(resolve(path, value), f"security.{name}", value)
    users = load_users(resolve(path, security.users_file)) if security.users_file else {}
    return settings, users


def resolve(settings_path: str | None, value: str) -> str:
    """A file named in the settings: relative to the settings file's folder."""
    if settings_path is None or os.path.isabs(value):
        return value
    return str(Path(settings_path).resolve().parent / value)


def load_users(path: str) -> dict[str, UserEntry]:
    """The users file at ``path``, validated (its mode is checked by :func:`load_gateway`)."""
    tree: Any = parse_yaml(read_text(path, "users file"), path)
    return dict(validate(UsersFile, tree, source=path).users)
