"""cfstream: closed-form on-off commands for flexible systems, streamed as velocity setpoints.

The public API for notebooks and scripts is documented in :mod:`cfstream.api` (plan a command,
simulate it, load a config and a job, run a job on drives); its names are importable from here.
Importing ``cfstream`` loads none of it: a name is imported on first use (PEP 562), so the
``cfstream`` command's client verbs start without numpy, and ``cfstream.__version__`` costs
nothing.

>>> import cfstream
>>> p = cfstream.plan(distance=4.0, accel=0.678, modes=(1.45, 2.61), velocity_limit=0.339)
>>> round(cfstream.simulate(p, continuous=True).residual_vibration, 6)
0.00032
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.2.0"

__all__ = [
    "CfstreamError",
    "Config",
    "ConfigError",
    "Drive",
    "DriveError",
    "InputError",
    "Job",
    "JobResult",
    "ModelError",
    "Move",
    "OnOffCommand",
    "Plan",
    "PlanError",
    "Progress",
    "Sampling",
    "Simulation",
    "WatchdogTrip",
    "__version__",
    "load_config",
    "load_job",
    "plan",
    "plan_move",
    "run_job",
    "simulate",
]

if TYPE_CHECKING:  # what type checkers and editors see; at run time __getattr__ imports them
    from cfstream.api import (
        CfstreamError,
        Config,
        ConfigError,
        Drive,
        DriveError,
        InputError,
        Job,
        JobResult,
        ModelError,
        Move,
        OnOffCommand,
        Plan,
        PlanError,
        Progress,
        Sampling,
        Simulation,
        WatchdogTrip,
        load_config,
        load_job,
        plan,
        plan_move,
        run_job,
        simulate,
    )


def __getattr__(name: str) -> Any:
    """A public name of :mod:`cfstream.api`, imported on first use and kept."""
    if name in __all__:
        value = getattr(importlib.import_module("cfstream.api"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
