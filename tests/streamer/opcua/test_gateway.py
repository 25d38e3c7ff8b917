"""``cfstream opcua`` against a daemon on the in-process plant, through asyncua's own client:
browse, read, the methods (a move watched to its end, a stop mid-move, refusals of every
kind, nothing moved by them), the events, and the security settings (users, roles, anonymous,
encryption required)."""

from __future__ import annotations

import asyncio
import itertools
import math
from pathlib import Path

import pytest
from asyncua import Client, ua
from asyncua.ua.uaerrors import UaError, UaStatusCodeError
from daemon_support import DaemonProcess
from opcua_support import USERS, GatewayProcess, certificate, write_settings

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    """A real-time daemon (moves last long enough to watch) and its gateway."""
    root = tmp_path_factory.mktemp("opcua")
    daemon = DaemonProcess(root, speed="realtime").start()
    gateway = GatewayProcess(write_settings(root, anonymous=True), daemon.state_dir)
    try:
        gateway.start()
        yield daemon, gateway, certificate(root, "client", "urn:cfstream:test-client")
    finally:
        gateway.close()
        daemon.close()


async def session(gateway: GatewayProcess, keys: tuple[Path, Path],
                  user: str | None = "operator1", mode: str = "SignAndEncrypt",
                  password: str | None = None) -> Plc:
    """A connected client: ``user`` (None: anonymous) on a ``mode`` channel (None: plain)."""
    c = Client(gateway.endpoint, timeout=10)
    c.application_uri = "urn:cfstream:test-client"
    if mode != "None":
        await c.set_security_string(f"Basic256Sha256,{mode},{keys[0]},{keys[1]}")
    if user is not None:
        c.set_user(user)
        c.set_password(password if password is not None else USERS[user][1])
    await c.connect()
    return Plc(c, await c.get_namespace_index("urn:cfstream"))


def run(coroutine):
    return asyncio.run(coroutine)


class Plc:
    """An open session's shortcuts: a node by its string id, a method call."""

    def __init__(self, c: Client, ns: int) -> None:
        self.c, self.ns = c, ns
        self.root = c.get_node(ua.NodeId("Cfstream", ns))

    def node(self, ident: str):
        return self.c.get_node(ua.NodeId(ident, self.ns))

    async def read(self, ident: str):
        return await self.node(ident).read_value()

    async def call(self, name: str, *args):
        return await self.root.call_method(ua.QualifiedName(name, self.ns), *args)

    async def wait_for(self, ident: str, wanted, timeout: float = 60.0):
        deadline = asyncio.get_running_loop().time() + timeout
        while (value := await self.read(ident)) != wanted:
            assert asyncio.get_running_loop().time() < deadline, f"{ident} stayed {value!r}"
            await asyncio.sleep(0.05)


def test_browse_and_read(plant):
    daemon, gateway, keys = plant

    async def check():
        plc = await session(gateway, keys, "viewer1")
        try:
            names = {(await n.read_browse_name()).Name for n in await plc.root.get_children()}
            assert {"Daemon", "Axes", "MoveRelative", "MoveAbsolute", "SubmitJob", "Cancel",
                    "Stop", "Resume"} <= names
            [axis] = await plc.node("Axes").get_children()
            assert (await axis.read_browse_name()).Name == "trolley"
            telemetry = daemon.request("telemetry")
            limits = telemetry["axes"]["trolley"]["limits"]
            assert await plc.read("Axes.trolley.VelocityLimit") == limits["v_max"]
            assert await plc.read("Axes.trolley.Modes") == telemetry["axes"]["trolley"]["modes"]
            assert await plc.read("Daemon.Connected") is True
            assert await plc.read("Daemon.State") == telemetry["state"]
        finally:
            await plc.c.disconnect()

    run(check())


def _position(daemon) -> float:
    return daemon.request("telemetry")["axes"]["trolley"]["position"]


def test_move_relative_watched_until_done_at_10_hz(plant):
    daemon, gateway, keys = plant

    async def check():
        plc = await session(gateway, keys)
        seen: list[tuple[float, float]] = []
        ends = []

        class Handler:
            def datachange_notification(self, node, value, data):
                seen.append((asyncio.get_running_loop().time(), value))

            def event_notification(self, event):
                ends.append(event)

        try:
            await plc.wait_for("Daemon.State", "idle")
            start = await plc.read("Axes.trolley.Position")
            subscription = await plc.c.create_subscription(50, Handler())
            await subscription.subscribe_data_change(plc.node("Axes.trolley.Position"))
            end_type = plc.c.get_node(ua.NodeId(2041))  # BaseEventType: every field
            await subscription.subscribe_events(plc.root, end_type)
            job = await plc.call("MoveRelative", "trolley", 0.5)
            await plc.wait_for("Daemon.LastJob", job)
            assert await plc.read("Daemon.LastJobStatus") == "done"
            end = daemon.wait_terminal(job)
            assert end["event"] == "done"
            assert await plc.read("Axes.trolley.Position") == pytest.approx(start + 0.5,
                                                                            abs=0.01)
            await asyncio.sleep(0.5)  # the end's event
            moving = [t for t, v in seen if start + 0.01 < v < start + 0.49]
            assert len(moving) >= 5
            gaps = [b - a for a, b in itertools.pairwise(moving)]
            assert sorted(gaps)[len(gaps) // 2] <= 0.1  # the median update: 10 Hz or faster
            messages = [e.Message.Text for e in ends]
            assert f"job {job} done" in messages
        finally:
            await plc.c.disconnect()

    run(check())


def test_stop_mid_move_then_resume(plant):
    daemon, gateway, keys = plant

    async def check():
        plc = await session(gateway, keys)
        events = []

        class Handler:
            def event_notification(self, event):
                events.append(event)

        try:
            await plc.wait_for("Daemon.State", "idle")
            subscription = await plc.c.create_subscription(50, Handler())
            await subscription.subscribe_events(plc.root, plc.c.get_node(ua.NodeId(2041)))
            job = await plc.call("MoveRelative", "trolley", -0.8)
            await plc.wait_for("Axes.trolley.State", "DiscreteMotion")
            await plc.call("Stop")
            await plc.wait_for("Daemon.LastJob", job)
            assert await plc.read("Daemon.LastJobStatus") == "cancelled"
            assert await plc.read("Daemon.State") == "held"
            assert "stopped by request" in await plc.read("Daemon.Held")
            deadline = asyncio.get_running_loop().time() + 10
            while not any(e.Message.Text.startswith("stopped: ") for e in events):
                assert asyncio.get_running_loop().time() < deadline, "no StopEventType"
                await asyncio.sleep(0.1)
            assert f"job {job} cancelled" in [e.Message.Text for e in events]
            refused = daemon.submit("axis: trolley\ndistance: 0.1\n")["job"]
            await asyncio.sleep(0.5)
            assert daemon.request("telemetry")["current"] is None  # held: nothing starts
            await plc.call("Resume")
            daemon.wait_terminal(refused)
        finally:
            await plc.c.disconnect()

    run(check())


@pytest.mark.parametrize(("method", "args", "code"), [
    ("MoveRelative", ("gantry", 0.5), "BadInvalidArgument"),  # unknown axis
    ("MoveRelative", ("trolley", math.nan), "BadInvalidArgument"),
    ("MoveRelative", ("trolley", math.inf), "BadInvalidArgument"),
    ("MoveRelative", ("trolley", "0.5"), "BadTypeMismatch"),
    ("MoveRelative", (ua.Variant(1, ua.VariantType.Int32), 0.5), "BadTypeMismatch"),
    ("MoveRelative", ("trolley",), "BadArgumentsMissing"),
    ("MoveRelative", ("trolley", 0.5, 1.0), "BadTooManyArguments"),
    ("MoveRelative", ("trolley", 0.0), "BadInvalidArgument"),  # refused by the daemon
    ("MoveRelative", ("trolley", 1e6), "BadInvalidArgument"),  # more ticks than allowed
    ("MoveAbsolute", ("trolley\ndistance: 9", 1.0), "BadInvalidArgument"),  # no YAML splice
    ("SubmitJob", ("a: &a [*a, *a]\n" * 3,), "BadInvalidArgument"),
    ("SubmitJob", ("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(  # 10^6 nodes
        f"{n}: &{n} [{', '.join([f'*{p}'] * 10)}]\n" for p, n in zip("abcde", "bcdef", strict=True))
        ,), "BadInvalidArgument"),
    ("SubmitJob", ("axis: trolley\ndistance: 0.2\n" + "#" * 70_000,), "BadRequestTooLarge"),
    ("SubmitJob", ("!!python/object/apply:os.system ['true']",), "BadInvalidArgument"),
    ("Cancel", ("999999",), "BadInvalidArgument"),
])
def test_refused_calls_move_nothing(plant, method, args, code):
    daemon, gateway, keys = plant

    async def check():
        plc = await session(gateway, keys)
        try:
            await plc.wait_for("Daemon.State", "idle")
            before = _position(daemon), daemon.request("telemetry")["queue"]
            with pytest.raises(UaStatusCodeError) as refused:
                await plc.call(method, *args)
            assert type(refused.value).__name__ == code, repr(refused.value)
            reason = await plc.read("Daemon.LastRefusal")
            assert reason.startswith(f"{method}: ") and "\n" not in reason
            await asyncio.sleep(0.3)
            after = daemon.request("telemetry")
            assert after["current"] is None and after["state"] == "idle"
            assert (_position(daemon), after["queue"]) == before
        finally:
            await plc.c.disconnect()

    run(check())


def test_the_daemons_reason_reaches_the_plc(plant):
    daemon, gateway, keys = plant

    async def check():
        plc = await session(gateway, keys)
        try:
            with pytest.raises(UaStatusCodeError):
                await plc.call("MoveRelative", "trolley", 1e6)
            reason = await plc.read("Daemon.LastRefusal")
            last = daemon.request("telemetry")["ends"][-1]
            assert last["event"] == "rejected"
            assert reason.startswith("MoveRelative: ") and last["job"] in reason
        finally:
            await plc.c.disconnect()

    run(check())


def test_a_wrong_password_is_refused(plant):
    _, gateway, keys = plant
    with pytest.raises(UaStatusCodeError, match="BadUserAccessDenied"):
        run(session(gateway, keys, "operator1", password="not-it"))
    with pytest.raises(UaStatusCodeError, match="BadUserAccessDenied"):
        run(session(gateway, keys, "nobody", password="x"))


def test_a_viewer_and_anonymous_may_read_but_not_move_nor_write(plant):
    daemon, gateway, keys = plant

    async def check(user: str | None):
        plc = await session(gateway, keys, user)
        try:
            assert isinstance(await plc.read("Axes.trolley.Position"), float)
            with pytest.raises(UaStatusCodeError, match="BadUserAccessDenied"):
                await plc.call("MoveRelative", "trolley", 0.1)
            with pytest.raises(UaStatusCodeError, match="BadUserAccessDenied"):
                await plc.node("Daemon.State").write_value("idle")
            with pytest.raises(UaStatusCodeError, match="BadUserAccessDenied"):
                await plc.node("Axes.trolley.Position").write_value(3.0)
        finally:
            await plc.c.disconnect()

    before = daemon.request("telemetry")["ends"]
    run(check("viewer1"))
    run(check(None))  # anonymous
    assert daemon.request("telemetry")["ends"] == before


def test_encryption_required_refuses_an_unencrypted_client(tmp_path, monkeypatch):
    daemon = DaemonProcess(tmp_path).start()
    gateway = GatewayProcess(write_settings(tmp_path), daemon.state_dir)  # the default
    try:
        gateway.start()
        keys = certificate(tmp_path, "client", "urn:cfstream:test-client")
        with pytest.raises(UaError, match="No matching endpoints"):  # none offered
            run(session(gateway, keys, "operator1", mode="None"))

        # a client that opens a plain channel all the same, and picks an encrypted endpoint's
        # session settings for it, gets a session that may do nothing
        find_endpoint = Client.find_endpoint

        def any_endpoint(endpoints, mode, policy_uri):
            return find_endpoint(endpoints, ua.MessageSecurityMode.SignAndEncrypt,
                                 "http://opcfoundation.org/UA/SecurityPolicy#Basic256Sha256")

        async def plain_session():
            c = Client(gateway.endpoint, timeout=10)
            c.set_user("operator1")
            c.set_password(USERS["operator1"][1])
            await c.connect()
            try:
                ns = await c.get_namespace_index("urn:cfstream")
                await c.get_node(ua.NodeId("Cfstream", ns)).call_method(
                    ua.QualifiedName("Stop", ns))
            finally:
                await c.disconnect()

        monkeypatch.setattr(Client, "find_endpoint", staticmethod(any_endpoint))
        with pytest.raises(UaStatusCodeError, match="BadUserAccessDenied"):
            run(plain_session())
        monkeypatch.undo()

        async def encrypted():
            plc = await session(gateway, keys, "operator1")
            assert await plc.read("Daemon.Connected") is True
            await plc.c.disconnect()

        run(encrypted())
    finally:
        gateway.close()
        daemon.close()


def test_without_anonymous_a_client_needs_a_user(tmp_path):
    daemon = DaemonProcess(tmp_path).start()
    gateway = GatewayProcess(write_settings(tmp_path), daemon.state_dir)
    try:
        gateway.start()
        keys = certificate(tmp_path, "client", "urn:cfstream:test-client")
        with pytest.raises(UaStatusCodeError, match="BadIdentityTokenRejected"):
            run(session(gateway, keys, None))
    finally:
        gateway.close()
        daemon.close()


def test_a_listed_client_certificate_logs_in_as_its_user(tmp_path):
    daemon = DaemonProcess(tmp_path).start()
    keys = certificate(tmp_path, "plc", "urn:cfstream:test-client")
    stranger = certificate(tmp_path, "stranger", "urn:cfstream:test-client")
    gateway = GatewayProcess(write_settings(tmp_path, client_certificate=keys[0]),
                             daemon.state_dir)

    async def as_certificate(pair):
        c = Client(gateway.endpoint, timeout=10)
        c.application_uri = "urn:cfstream:test-client"
        await c.set_security_string(f"Basic256Sha256,SignAndEncrypt,{pair[0]},{pair[1]}")
        await c.load_client_certificate(str(pair[0]))
        await c.load_private_key(str(pair[1]))
        await c.connect()
        try:
            ns = await c.get_namespace_index("urn:cfstream")
            root = c.get_node(ua.NodeId("Cfstream", ns))
            return await root.call_method(ua.QualifiedName("MoveRelative", ns), "trolley", 0.2)
        finally:
            await c.disconnect()

    try:
        gateway.start()
        job = run(as_certificate(keys))  # an operator, without a password
        assert daemon.wait_terminal(job)["event"] == "done"
        with pytest.raises(UaStatusCodeError, match="BadUserAccessDenied"):
            run(as_certificate(stranger))
    finally:
        gateway.close()
        daemon.close()
