"""The gateway's methods, in the PLCopen spirit: MoveRelative, MoveAbsolute, SubmitJob (each
returns the job id), Cancel, Stop and Resume, each one request to the daemon.

An argument is checked here before anything is sent (its type, a finite number, a known axis,
the size of a job's text); the daemon then validates the job as it validates every job. A
refusal, here or by the daemon, is a Bad status code; its one-line reason goes to the log and
to the ``LastRefusal`` variable (an OPC UA status code carries no text). A daemon that is down,
or does not answer within the settings' ``request_timeout``, gives BadCommunicationError: no
call hangs.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any

from asyncua import ua

from cfstream.errors import CfstreamError, InputError
from cfstream.streamer.daemon.client import ask
from cfstream.streamer.daemon.control import DaemonUnreachable
from cfstream.textfile import MAX_FILE_BYTES

log = logging.getLogger("cfstream.opcua")


class Refused(Exception):
    """A call refused: its status code and one-line reason."""

    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


@dataclass(frozen=True)
class Argument:
    """One input or output argument: its name, type and description (uals/uacall show them)."""

    name: str
    kind: ua.VariantType
    description: str

    def ua(self) -> ua.Argument:
        argument = ua.Argument()
        argument.Name = self.name
        argument.DataType = ua.NodeId(ua.Int32(self.kind.value))
        argument.ValueRank = -1
        argument.Description = ua.LocalizedText(self.description)
        return argument


JOB_ID = Argument("JobId", ua.VariantType.String, "the daemon's id of the queued job")
AXIS = Argument("Axis", ua.VariantType.String, "the axis's name in the daemon's config")


@dataclass(frozen=True)
class Method:
    """A method's name, description, arguments and what it does."""

    name: str
    description: str
    inputs: tuple[Argument, ...]
    outputs: tuple[Argument, ...]
    run: Callable[[Sequence[Any]], Awaitable[list[Any]]]


class RateLimit:
    """A token bucket: ``rate`` calls per second, bursts of as many (written here: it is six
    lines, and asyncua has none)."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self._tokens = rate
        self._at = time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self._tokens = min(self.rate, self._tokens + (now - self._at) * self.rate)
        self._at = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


#: the methods a rate limit never holds back: stopping the machine
UNLIMITED = frozenset({"Stop", "Cancel"})


class Methods:
    """The methods on one daemon (``state_dir``); ``axes`` are the axis names it has,
    ``calls_per_second`` bounds the calls passed on to it (not Stop or Cancel), and
    ``refused`` is told each refusal's text (the LastRefusal variable)."""

    def __init__(self, state_dir: str, timeout: float, axes: Sequence[str],
                 calls_per_second: float, refused: Callable[[str], Awaitable[None]]) -> None:
        self.state_dir = state_dir
        self.timeout = timeout
        self.axes = tuple(axes)
        self._limit = RateLimit(calls_per_second)
        self._refused = refused
        self.all = (
            Method("MoveRelative", "move an axis by a distance (m) from where it is",
                   (AXIS, Argument("Distance", ua.VariantType.Double, "m, signed")), (JOB_ID,),
                   self.move_relative),
            Method("MoveAbsolute", "move an axis to a target position (m)",
                   (AXIS, Argument("Target", ua.VariantType.Double, "m")), (JOB_ID,),
                   self.move_absolute),
            Method("SubmitJob", "queue a job given as YAML text (a job file's content)",
                   (Argument("YamlText", ua.VariantType.String, "the job, as a job file"),),
                   (JOB_ID,), self.submit_job),
            Method("Cancel", "stop the running job (controlled stop) or drop a queued one; "
                   "an empty JobId: the running one",
                   (Argument("JobId", ua.VariantType.String, "a job id, or empty"),), (),
                   self.cancel),
            Method("Stop", "controlled stop of the running job; the queue is held", (), (),
                   self.stop),
            Method("Resume", "release the held queue (enables the drives again)", (), (),
                   self.resume))

    def callback(self, method: Method) -> Callable[..., Awaitable[Any]]:
        """asyncua's callback for ``method``: the arguments checked, the daemon asked, a
        refusal a Bad status code (never an exception: asyncua would answer
        BadUnexpectedError)."""

        async def call(_parent: ua.NodeId, *variants: ua.Variant) -> Any:
            try:
                if method.name not in UNLIMITED and not self._limit.take():
                    raise Refused(ua.StatusCodes.BadTooManyOperations,
                                  f"more than {self._limit.rate:g} calls per second")
                outputs = await method.run(arguments(method, variants))
            except Refused as exc:
                log.warning("opcua: %s refused: %s", method.name, exc.reason)
                await self._refused(f"{method.name}: {exc.reason}")
                return ua.StatusCode(ua.UInt32(exc.code))
            return [ua.Variant(value, out.kind)
                    for value, out in zip(outputs, method.outputs, strict=True)]

        return call

    # -- the methods ----------------------------------------------------------------------------

    async def move_relative(self, args: Sequence[Any]) -> list[Any]:
        axis, distance = self._axis(args[0]), _finite(args[1], "Distance")
        return [await self._submit(json.dumps({"axis": axis, "distance": distance}),
                                   "opcua-move-relative.yaml")]

    async def move_absolute(self, args: Sequence[Any]) -> list[Any]:
        axis, target = self._axis(args[0]), _finite(args[1], "Target")
        return [await self._submit(json.dumps({"axis": axis, "target": target}),
                                   "opcua-move-absolute.yaml")]

    async def submit_job(self, args: Sequence[Any]) -> list[Any]:
        text = args[0]
        if len(text.encode()) > MAX_FILE_BYTES:
            raise Refused(ua.StatusCodes.BadRequestTooLarge,
                          f"YamlText: larger than {MAX_FILE_BYTES} bytes")
        return [await self._submit(text, "opcua-job.yaml")]

    async def cancel(self, args: Sequence[Any]) -> list[Any]:
        await self._ask("cancel", **({"job": args[0]} if args[0] else {}))
        return []

    async def stop(self, _args: Sequence[Any]) -> list[Any]:
        await self._ask("stop")
        return []

    async def resume(self, _args: Sequence[Any]) -> list[Any]:
        await self._ask("resume")
        return []

    # -- talking to the daemon ------------------------------------------------------------------

    def _axis(self, name: str) -> str:
        if name not in self.axes:
            raise Refused(ua.StatusCodes.BadInvalidArgument,
                          f"Axis: no axis {name!r}; known: {', '.join(self.axes)}")
        return name

    async def _submit(self, text: str, name: str) -> str:
        # JSON is YAML 1.2: the arguments are quoted as values, never spliced into YAML
        reply = await self._ask("submit", text=text, name=name)
        return str(reply["job"])

    async def _ask(self, op: str, **fields: Any) -> dict[str, Any]:
        """One request to the daemon in a worker thread (the client blocks), bounded by the
        timeout; every refusal becomes :class:`Refused`."""
        try:
            return await asyncio.to_thread(ask, self.state_dir, op, timeout=self.timeout,
                                           **fields)
        except InputError as exc:
            raise Refused(ua.StatusCodes.BadInvalidArgument, str(exc)) from None
        except DaemonUnreachable as exc:  # down, or no answer within the timeout
            raise Refused(ua.StatusCodes.BadCommunicationError, str(exc)) from None
        except CfstreamError as exc:
            raise Refused(ua.StatusCodes.BadInvalidState, str(exc)) from None


#: the variant types an argument takes: a Double also as a Float (a PLC's REAL)
_ACCEPTED = {ua.VariantType.Double: (ua.VariantType.Double, ua.VariantType.Float),
             ua.VariantType.String: (ua.VariantType.String,)}


def arguments(method: Method, variants: Sequence[ua.Variant]) -> list[Any]:
    """The values of a call's arguments; Refused when they are not the method's in number
    and type (a scalar of the type each input states; an array is no scalar)."""
    if len(variants) < len(method.inputs):
        raise Refused(ua.StatusCodes.BadArgumentsMissing,
                      f"needs {len(method.inputs)} arguments, got {len(variants)}")
    if len(variants) > len(method.inputs):
        raise Refused(ua.StatusCodes.BadTooManyArguments,
                      f"takes {len(method.inputs)} arguments, got {len(variants)}")
    values = []
    for variant, argument in zip(variants, method.inputs, strict=True):
        if (variant.VariantType not in _ACCEPTED[argument.kind] or variant.is_array
                or variant.Value is None):
            raise Refused(ua.StatusCodes.BadTypeMismatch,
                          f"{argument.name}: must be a {argument.kind.name}, got "
                          f"{'an array of ' if variant.is_array else ''}"
                          f"{variant.VariantType.name}")
        values.append(float(variant.Value) if argument.kind == ua.VariantType.Double
                      else variant.Value)
    return values


def _finite(value: float, name: str) -> float:
    if not math.isfinite(value):
        raise Refused(ua.StatusCodes.BadInvalidArgument, f"{name}: must be finite, got {value}")
    return value
