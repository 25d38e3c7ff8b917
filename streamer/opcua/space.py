"""The gateway's address space in namespace ``urn:cfstream``, and its values kept current.

Under Objects/Cfstream (string node ids, stable for a PLC program to name)::

    Daemon      State, Held, CurrentJob, CurrentJobName, Progress, QueueLength, Connected,
                LastJob, LastJobStatus, LastMoveDuration, LastResidualSway, LastRefusal
    Axes/<axis> Position, Velocity, Sway, State, VelocityLimit, AccelerationLimit,
                FollowingErrorLimit, Modes
    methods     MoveRelative, MoveAbsolute, SubmitJob, Cancel, Stop, Resume
    events      TripEventType, StopEventType, JobEndEventType (emitted by Cfstream)

Node ids are ``ns=<urn:cfstream>;s=Daemon.State``, ``s=Axes.<axis>.Position``, ``s=Stop``...
Every variable is read-only: the daemon's state changes through its methods only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from asyncua import Node, Server, ua

from cfstream.streamer.opcua.methods import Methods

NAMESPACE = "urn:cfstream"

_DOUBLE, _STRING = ua.VariantType.Double, ua.VariantType.String
#: Daemon variables and their types
DAEMON_VARIABLES: dict[str, ua.VariantType] = {
    "State": _STRING, "Held": _STRING, "CurrentJob": _STRING, "CurrentJobName": _STRING,
    "Progress": _DOUBLE, "QueueLength": ua.VariantType.UInt32,
    "Connected": ua.VariantType.Boolean, "LastJob": _STRING, "LastJobStatus": _STRING,
    "LastMoveDuration": _DOUBLE, "LastResidualSway": _DOUBLE, "LastRefusal": _STRING}
#: Axis variables that change, and their units (the EngineeringUnits a client sees as text)
AXIS_VARIABLES: dict[str, tuple[ua.VariantType, str]] = {
    "Position": (_DOUBLE, "m"), "Velocity": (_DOUBLE, "m/s"),
    "Sway": (_DOUBLE, "m, the hook's deflection (NaN: not known)"),
    "State": (_STRING, "PLCopen: Standstill, DiscreteMotion, Stopping, ErrorStop, Disabled")}
#: Axis variables from the config, fixed while the gateway runs
AXIS_LIMITS = {"VelocityLimit": ("v_max", "m/s"), "AccelerationLimit": ("a_max", "m/s^2"),
               "FollowingErrorLimit": ("following_error", "m")}
#: event types: name -> their fields beyond BaseEventType's
EVENTS: dict[str, list[tuple[str, ua.VariantType]]] = {
    "TripEventType": [("JobId", _STRING), ("Cause", _STRING), ("Reason", _STRING)],
    "StopEventType": [("JobId", _STRING), ("Reason", _STRING)],
    "JobEndEventType": [("JobId", _STRING), ("JobName", _STRING), ("Status", _STRING),
                        ("Reason", _STRING)]}


@dataclass
class Space:
    """The nodes made by :func:`build`: where values and events go."""

    namespace: int
    root: Node
    variables: dict[str, tuple[ua.NodeId, ua.VariantType]]  # "Daemon.State" -> (id, type)
    events: dict[str, Node]  # event type name -> its type node


def node_id(namespace: int, name: str) -> ua.NodeId:
    """The string node id ``ns=<namespace>;s=<name>``."""
    return ua.NodeId(ua.String(name), ua.Int16(namespace))


async def build(server: Server, axes: Mapping[str, Mapping[str, Any]],
                methods: Methods) -> Space:
    """Make the address space for the daemon's ``axes`` (from its first telemetry)."""
    ns = await server.register_namespace(NAMESPACE)
    root = await server.nodes.objects.add_object(node_id(ns, "Cfstream"),
                                                 ua.QualifiedName("Cfstream", ns))
    space = Space(ns, root, {}, {})
    daemon = await root.add_object(node_id(ns, "Daemon"), ua.QualifiedName("Daemon", ns))
    for name, kind in DAEMON_VARIABLES.items():
        await _variable(space, daemon, f"Daemon.{name}", name, kind, None)
    folder = await root.add_folder(node_id(ns, "Axes"), ua.QualifiedName("Axes", ns))
    for axis, telemetry in axes.items():
        node = await folder.add_object(node_id(ns, f"Axes.{axis}"), ua.QualifiedName(axis, ns))
        for name, (kind, unit) in AXIS_VARIABLES.items():
            await _variable(space, node, f"Axes.{axis}.{name}", name, kind, unit)
        for name, (key, unit) in AXIS_LIMITS.items():
            await _variable(space, node, f"Axes.{axis}.{name}", name, _DOUBLE, unit,
                            float(telemetry["limits"][key]))
        await _variable(space, node, f"Axes.{axis}.Modes", "Modes", _DOUBLE,
                        "rad/s, the design modes", [float(m) for m in telemetry["modes"]])
    for method in methods.all:
        await root.add_method(node_id(ns, method.name), ua.QualifiedName(method.name, ns),
                              methods.callback(method), [a.ua() for a in method.inputs],
                              [a.ua() for a in method.outputs])
    for name, fields in EVENTS.items():
        space.events[name] = await server.create_custom_event_type(
            ns, name, ua.ObjectIds.BaseEventType, list(fields))
    return space


async def _variable(space: Space, parent: Node, ident: str, name: str, kind: ua.VariantType,
                    unit: str | None, value: Any = None) -> None:
    """A read-only variable (its description: the unit) under ``parent``."""
    if value is None:
        value = ua.get_default_value(kind)
    node = await parent.add_variable(node_id(space.namespace, ident),
                                     ua.QualifiedName(name, space.namespace),
                                     ua.Variant(value, kind))
    if unit:
        await node.write_attribute(ua.AttributeIds.Description,
                                   ua.DataValue(ua.Variant(ua.LocalizedText(unit))))
    space.variables[ident] = (node.nodeid, kind)


def values(telemetry: Mapping[str, Any] | None) -> dict[str, Any]:
    """The variables' values in a telemetry reply (None: the daemon did not answer)."""
    if telemetry is None:
        return {"Daemon.Connected": False, "Daemon.State": "unreachable"}
    current = telemetry.get("current") or {}
    last = telemetry.get("last_move") or {}
    found: dict[str, Any] = {
        "Daemon.Connected": True, "Daemon.State": telemetry["state"],
        "Daemon.Held": telemetry.get("held") or "",
        "Daemon.CurrentJob": current.get("job", ""),
        "Daemon.CurrentJobName": current.get("name", ""),
        "Daemon.Progress": float(current.get("progress", 0.0)),
        "Daemon.QueueLength": int(telemetry["queue"]),
        "Daemon.LastJob": last.get("job", ""), "Daemon.LastJobStatus": last.get("status", ""),
        "Daemon.LastMoveDuration": _number(last.get("duration")),
        "Daemon.LastResidualSway": _number(last.get("residual_sway"))}
    for axis, state in telemetry["axes"].items():
        for name in ("Position", "Velocity", "Sway"):
            found[f"Axes.{axis}.{name}"] = _number(state.get(name.lower()))
        found[f"Axes.{axis}.State"] = state["state"]
    return found


def _number(value: Any) -> float:
    """A reply's number as a Double; null (not known) as NaN."""
    return float("nan") if value is None else float(value)


async def publish(server: Server, space: Space, new: Mapping[str, Any],
                  old: Mapping[str, Any]) -> None:
    """Write the values that changed (a subscriber is told of those only)."""
    for ident, value in new.items():
        if ident in space.variables and not _same(old.get(ident), value):
            nodeid, kind = space.variables[ident]
            await server.write_attribute_value(nodeid, ua.DataValue(ua.Variant(value, kind)))


def _same(a: Any, b: Any) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)
