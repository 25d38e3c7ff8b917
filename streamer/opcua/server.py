"""The gateway's server: asyncua set up from the settings, the daemon polled, events emitted.

One asyncio loop. Every ``poll_interval`` (50 ms: 20 Hz) the daemon's ``telemetry`` is read
over the control socket, in a worker thread, and the variables that changed are written; the
daemon sees one request per poll however many clients subscribe. Method calls are one request
each (:mod:`~cfstream.streamer.opcua.methods`). SIGTERM or SIGINT stops the server.

Security (:mod:`~cfstream.streamer.opcua.users`): the endpoint offers the settings' policies
only; the identity tokens offered are user name (with a users file), certificate (with client
certificates) and anonymous (when let in); a session's role decides which requests it may send.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
from collections.abc import Iterator, Mapping
from typing import Any

from asyncua import Server, ua
from asyncua.common.connection import TransportLimits
from asyncua.crypto.security_policies import SecurityPolicyFactory, SecurityPolicyNone
from asyncua.server.event_generator import EventGenerator

from cfstream.errors import CfstreamError, ConfigError
from cfstream.streamer.daemon.client import ask
from cfstream.streamer.opcua.events import SEVERITY, EventFinder
from cfstream.streamer.opcua.methods import Methods
from cfstream.streamer.opcua.space import Space, build, publish, values
from cfstream.streamer.opcua.users import DenyAll, RoleRuleset, Users, load_certificates
from cfstream.streamer.opcua_config import GatewayFile, UserEntry, resolve

log = logging.getLogger("cfstream.opcua")

APPLICATION_URI = "urn:cfstream:opcua"
#: the largest message a client may send (a job's text is at most 64 KiB; asyncua's own
#: default is 100 MiB)
MAX_MESSAGE_BYTES = 1024 * 1024
_POLICY = {"None": ua.SecurityPolicyType.NoSecurity,
           "Basic256Sha256_Sign": ua.SecurityPolicyType.Basic256Sha256_Sign,
           "Basic256Sha256_SignAndEncrypt": ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt}


class Gateway:
    """The OPC UA server for the daemon serving ``state_dir``, set up from ``settings`` and
    its ``users`` (read from ``settings_path``, against which its file names are resolved)."""

    def __init__(self, settings: GatewayFile, users: Mapping[str, UserEntry],
                 settings_path: str | None, state_dir: str) -> None:
        self.settings = settings
        self.users = users
        self.settings_path = settings_path
        self.state_dir = state_dir
        self.server: Server | None = None
        self.space: Space | None = None
        self._generators: dict[str, EventGenerator] = {}
        self._events = EventFinder()
        self._shown: dict[str, Any] = {}
        self.ready = asyncio.Event()

    async def _telemetry(self) -> dict[str, Any] | None:
        """The daemon's telemetry; None (logged once per outage) when it does not answer."""
        try:
            return await asyncio.to_thread(ask, self.state_dir, "telemetry",
                                           timeout=self.settings.request_timeout)
        except CfstreamError as exc:
            if self._shown.get("Daemon.Connected", True):
                log.warning("opcua: the daemon does not answer: %s", exc)
            return None

    async def _setup(self, first: Mapping[str, Any]) -> Server:
        security = self.settings.security
        with _naming("security.client_certificates"):
            certificates = await load_certificates(
                [(resolve(self.settings_path, c.certificate), c.role, c.name)
                 for c in security.client_certificates])
        server = Server(user_manager=Users(self.users, certificates, security.anonymous))
        server.limits = TransportLimits(max_chunk_count=MAX_MESSAGE_BYTES // 65535 + 1,
                                        max_message_size=MAX_MESSAGE_BYTES)
        await server.init()
        server.iserver.max_connections = self.settings.max_sessions
        server.set_endpoint(self.settings.endpoint)
        server.set_server_name("cfstream")
        await server.set_application_uri(APPLICATION_URI)
        server.set_security_policy([_POLICY[p] for p in security.policies],
                                   permission_ruleset=RoleRuleset())
        tokens: list[type] = []
        if security.anonymous:
            tokens.append(ua.AnonymousIdentityToken)
        if security.users_file:
            tokens.append(ua.UserNameIdentityToken)
        if security.client_certificates:
            tokens.append(ua.X509IdentityToken)
        server.set_identity_tokens(tokens)
        if security.certificate and security.private_key:
            with _naming("security.certificate"):
                await server.load_certificate(resolve(self.settings_path, security.certificate))
            with _naming("security.private_key"):
                await server.load_private_key(resolve(self.settings_path, security.private_key))
        methods = Methods(self.state_dir, self.settings.request_timeout, list(first["axes"]),
                          self.settings.max_calls_per_second, self._refused)
        self.space = space = await build(server, first["axes"], methods)
        for name, etype in space.events.items():
            self._generators[name] = await server.get_event_generator(etype, space.root.nodeid)
        return server

    async def _refused(self, text: str) -> None:
        await self._publish({**self._shown, "Daemon.LastRefusal": text})

    async def _publish(self, new: Mapping[str, Any]) -> None:
        assert self.server is not None and self.space is not None
        await publish(self.server, self.space, new, self._shown)
        self._shown = {**self._shown, **new}

    async def _emit(self, telemetry: Mapping[str, Any]) -> None:
        for event in self._events.changes(telemetry):
            generator = self._generators[event.kind]
            for name, value in event.fields.items():
                setattr(generator.event, name, value)
            generator.event.Severity = SEVERITY[event.kind]
            log.info("opcua: event %s: %s", event.kind, event.message)
            await generator.trigger(message=event.message)

    async def serve(self, stop: asyncio.Event) -> None:
        """Serve until ``stop`` is set. CfstreamError when the daemon cannot be reached at
        start (the axes come from it) or the server cannot start."""
        first = await self._telemetry()
        if first is None:
            raise CfstreamError(f"cannot start: no daemon answers on {self.state_dir}")
        self.server = await self._setup(first)
        try:
            await self.server.start()
        except OSError as exc:
            raise CfstreamError(f"cannot listen on {self.settings.endpoint}: "
                                f"{exc.strerror or exc}") from None
        if "None" not in self.settings.security.policies:
            refuse_plain_channels(self.server)
        try:
            log.info("opcua: serving %s (policies %s) for the daemon on %s",
                     self.settings.endpoint, ", ".join(self.settings.security.policies),
                     self.state_dir)
            telemetry: dict[str, Any] | None = first
            self.ready.set()
            while not stop.is_set():
                await self._publish(values(telemetry))
                if telemetry is not None:
                    await self._emit(telemetry)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), self.settings.poll_interval)
                if not stop.is_set():
                    telemetry = await self._telemetry()
        finally:
            await self.server.stop()


@contextlib.contextmanager
def _naming(key: str) -> Iterator[None]:
    """A file of the settings that cannot be read or parsed as a ConfigError naming ``key``."""
    try:
        yield
    except (OSError, ValueError, TypeError) as exc:
        raise ConfigError(key, f"cannot load it: {' '.join(str(exc).split()) or type(exc).__name__}"
                          ) from None


def refuse_plain_channels(server: Server) -> None:
    """Refuse every request but discovery and session set-up on an unencrypted channel.

    asyncua opens a channel without security for any client that asks, offered or not (the
    connection starts with that policy, and a client asking for it is never turned down), and
    that policy checks no permissions at all. A policy for it with :class:`DenyAll` goes first
    in the server's list, which the connections share, so such a channel may discover the
    endpoints and nothing else: every read, browse or call is BadUserAccessDenied.
    """
    policies = server._policies
    assert server.bserver is not None and server.bserver._policies is policies
    policies.insert(0, SecurityPolicyFactory(SecurityPolicyNone, ua.MessageSecurityMode.None_,
                                             permission_ruleset=DenyAll()))


def run(settings: GatewayFile, users: Mapping[str, UserEntry], settings_path: str | None,
        state_dir: str) -> int:
    """``cfstream opcua``: serve until SIGTERM or SIGINT; 0 after a clean stop."""

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for signum in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(signum, stop.set)
        await Gateway(settings, users, settings_path, state_dir).serve(stop)

    asyncio.run(main())
    log.info("opcua: stopped")
    return 0
