"""Harness for the OPC UA gateway's tests and bench: certificates, settings and users files,
and ``cfstream opcua`` as a subprocess next to a daemon (tests/daemon_support.py). Holds no
tests itself."""

from __future__ import annotations

import asyncio
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml
from asyncua import Client, ua
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from cryptography.x509.oid import ExtendedKeyUsageOID
from daemon_support import REPO, end_process, wait_until

from cfstream.streamer.passwords import hash_password

#: the users every gateway here knows, and their passwords
USERS = {"operator1": ("operator", "crane-op-pw"), "viewer1": ("viewer", "look-only-pw")}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def certificate(where: Path, name: str, app_uri: str) -> tuple[Path, Path]:
    """A self-signed application certificate (DER) and its key (PEM, mode 0600)."""
    key, cert = where / f"{name}-key.pem", where / f"{name}-cert.der"
    asyncio.run(setup_self_signed_certificate(
        key, cert, app_uri, "localhost",
        [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH],
        {"commonName": name}))
    key.chmod(0o600)
    return cert, key


def write_settings(where: Path, *, policies: list[str] | None = None, anonymous: bool = False,
                   client_certificate: Path | None = None, **extra: Any) -> Path:
    """opcua.yaml in ``where`` (a server certificate and a users file beside it), on a free
    loopback port; the endpoint is in the returned file."""
    cert, key = certificate(where, "server", "urn:cfstream:opcua")
    users = where / "users.yaml"
    users.write_text(yaml.safe_dump({"users": {
        name: {"role": role, "password": hash_password(password)}
        for name, (role, password) in USERS.items()}}))
    users.chmod(0o600)
    security: dict[str, Any] = {"certificate": cert.name, "private_key": key.name,
                                "users_file": users.name, "anonymous": anonymous}
    if policies is not None:
        security["policies"] = policies
    if client_certificate is not None:
        security["client_certificates"] = [{"certificate": str(client_certificate),
                                            "role": "operator", "name": "plc"}]
    path = where / "opcua.yaml"
    path.write_text(yaml.safe_dump({
        "endpoint": f"opc.tcp://127.0.0.1:{free_port()}/cfstream", "security": security,
        **extra}))
    return path


class GatewayProcess:
    """``cfstream opcua`` for the daemon on ``state_dir``, with the settings file ``settings``
    (at ``nice``, as its systemd unit runs it, when given)."""

    def __init__(self, settings: Path, state_dir: Path, nice: int = 0) -> None:
        self.settings = settings
        self.nice = nice
        self.state_dir = state_dir
        self.endpoint = yaml.safe_load(settings.read_text())["endpoint"]
        self.log_path = settings.parent / f"opcua-{time.monotonic_ns()}.log"
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 60.0) -> GatewayProcess:
        """Start it and wait up to ``timeout`` s for its port (a bench at a low priority on a busy
        machine gives it longer)."""
        port = int(self.endpoint.rsplit(":", 1)[1].split("/")[0])
        with open(self.log_path, "wb") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "cfstream", "opcua", "--config", str(self.settings),
                 "--state-dir", str(self.state_dir)],
                cwd=REPO, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
                preexec_fn=(lambda: os.nice(self.nice)) if self.nice else None)
        wait_until(lambda: self._listening(port) or self._died(), timeout, "the gateway's port")
        return self

    def _listening(self, port: int) -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    def _died(self) -> bool:
        if self.process is not None and self.process.poll() is not None:
            raise AssertionError(f"gateway exited {self.process.returncode}:\n{self.log()}")
        return False

    def log(self) -> str:
        return self.log_path.read_text() if self.log_path.exists() else ""

    def close(self) -> None:
        end_process(self.process, 15)


async def operator_session(gateway: GatewayProcess, keys: tuple[Path, Path],
                           timeout: float = 30) -> tuple[Client, int]:
    """A connected Basic256Sha256 SignAndEncrypt session of ``operator1`` and the index of
    namespace urn:cfstream."""
    c = Client(gateway.endpoint, timeout=timeout)
    c.application_uri = "urn:cfstream:test-client"
    await c.set_security_string(f"Basic256Sha256,SignAndEncrypt,{keys[0]},{keys[1]}")
    c.set_user("operator1")
    c.set_password(USERS["operator1"][1])
    await c.connect()
    return c, await c.get_namespace_index("urn:cfstream")


async def flood(gateway: GatewayProcess, keys: tuple[Path, Path], connections: int = 200,
                sessions: int = 30) -> int:
    """``connections`` TCP connections dropped after the OPC UA hello, then ``sessions``
    encrypted sessions dropped without closing them; how many sessions were refused (at the
    gateway's max_sessions while the flood's connections are closing)."""
    host, port = gateway.endpoint.split("//")[1].split("/")[0].rsplit(":", 1)
    hello = ua.Hello()
    hello.EndpointUrl = gateway.endpoint
    body = ua.ua_binary.struct_to_binary(hello)
    message = b"HELF" + struct.pack("<I", 8 + len(body)) + body
    refused = 0
    for _ in range(connections):
        with socket.create_connection((host, int(port)), timeout=5) as s:
            s.sendall(message)
    for _ in range(sessions):
        try:
            c, _ = await operator_session(gateway, keys)
        except (OSError, ua.UaError, TimeoutError):
            refused += 1
            continue
        c.uaclient.protocol.transport.abort()
    return refused
