"""The project's one exception tree.

It lives in the lowest layer so that every layer (profiles <- sim <- drivers <- streamer) can
raise and catch the same classes without importing upward.

    CfstreamError
    +-- InputError        bad user input (exit code 2); carries the parameter or key path
    |   +-- ConfigError   a config or job file key is wrong
    |   +-- PlanError     a move cannot be planned (infeasible fuel, bad modes, ...)
    |   +-- ModelError    a plant model cannot be built from the given parameters
    +-- DriveError        the drive failed or reported a fault
    +-- WatchdogTrip      the watchdog stopped a move (exit code 3)
"""

from __future__ import annotations

from collections.abc import Iterable


class CfstreamError(Exception):
    """Base of every error cfstream raises on purpose."""


class InputError(CfstreamError):
    """Invalid input: nothing moved. ``key`` names the parameter or key path at fault."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}" if key else message)
        self.key = key
        self.reason = message


class ConfigError(InputError):
    """A configuration or job file is invalid; ``key`` is the dotted key path.

    ``others``: the further errors found in the same validation, each a ConfigError (the CLI
    reports the first, in one line; a notebook may list them all).
    """

    def __init__(self, key: str, message: str, others: Iterable[ConfigError] = ()) -> None:
        super().__init__(key, message)
        self.others = tuple(others)


class PlanError(InputError):
    """The requested move cannot be planned as asked."""


class ModelError(InputError):
    """A plant model cannot be built from the given parameters."""


class DriveError(CfstreamError):
    """The drive failed, timed out, or reported a fault."""


class WatchdogTrip(CfstreamError):
    """The watchdog tripped; a controlled stop follows. ``reason`` is a short cause."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class SwayError(CfstreamError):
    """A move may not start: its load sways more than the axis's residual_tolerance and no
    cancelling motion can be planned (nothing moved). The message names the amplitude."""
