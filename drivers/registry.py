"""Finding the drive class a config's ``kind`` names: the built-ins first, then the entry
points of the ``cfstream.drivers`` group (third-party drives, :mod:`cfstream.drivers.base`).

Nothing is imported before its kind is asked for, so a missing optional dependency of one
backend never breaks another (the python-can registry pattern). A third-party entry point that
takes a built-in's name is ignored, with a warning; one that cannot be loaded, or loads
something that is not a :class:`~cfstream.drivers.base.Drive`, is a ConfigError naming the
config's ``kind`` key.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from cfstream.drivers.base import Drive
from cfstream.errors import ConfigError

if TYPE_CHECKING:
    from importlib.metadata import EntryPoint

log = logging.getLogger(__name__)

#: The entry point group third-party drives register in (cfstream registers its own there too).
GROUP = "cfstream.drivers"

#: The built-in drives: kind -> (module, class), imported when used.
DRIVERS: dict[str, tuple[str, str]] = {
    "plant": ("cfstream.drivers.plant", "PlantDrive"),
    "can": ("cfstream.drivers.can", "CanDrive"),
}


def drive_kinds() -> tuple[str, ...]:
    """Every kind a config may name: the built-ins, then the installed third-party ones."""
    return (*DRIVERS, *sorted(_third_party()))


def is_drive_kind(kind: str) -> bool:
    """Whether ``kind`` names a drive (the installed entry points are read only for a kind
    that is not built in)."""
    return kind in DRIVERS or kind in _third_party()


def create_drive(settings: Mapping[str, Any], *, period: float, key: str) -> Drive:
    """Instantiate the drive named by ``settings['kind']`` (default ``plant``) from its config
    section ``key`` (e.g. ``axes.trolley.drive``)."""
    cls = drive_class(settings.get("kind", "plant"), key=f"{key}.kind")
    rest = {name: value for name, value in settings.items() if name != "kind"}
    return cls.from_settings(rest, period=period, key=key)


def drive_class(kind: object, *, key: str) -> type[Drive]:
    """The class of drive ``kind``; ConfigError naming ``key`` when there is none to load."""
    third_party = _third_party()  # read for a built-in too: it warns of one shadowing it
    if isinstance(kind, str) and kind in DRIVERS:
        module_name, class_name = DRIVERS[kind]
        cls: type[Drive] = getattr(importlib.import_module(module_name), class_name)
        return cls
    points = third_party.get(kind, []) if isinstance(kind, str) else []
    if not points:
        known = ", ".join((*DRIVERS, *sorted(third_party)))
        raise ConfigError(key, f"unknown drive {kind!r}; known: {known}")
    if len(points) > 1:
        raise ConfigError(key, f"drive {kind!r} is registered by several distributions: "
                               f"{', '.join(_origin(p) for p in points)}")
    point = points[0]
    try:
        loaded = point.load()
    except Exception as exc:  # whatever a third party's import raises
        raise ConfigError(key, f"drive {kind!r} ({_origin(point)}) cannot be loaded: "
                               f"{type(exc).__name__}: {exc}") from None
    if not (isinstance(loaded, type) and issubclass(loaded, Drive)):
        raise ConfigError(key, f"drive {kind!r} ({_origin(point)}) is not a subclass of "
                               f"cfstream.drivers.base.Drive")
    return loaded


def _third_party() -> dict[str, list[EntryPoint]]:
    """The group's entry points by name, without cfstream's own registrations of its
    built-ins; one taking a built-in's name is left out with a warning. (importlib.metadata
    is imported here: 20 ms that a config naming a built-in does not pay.)"""
    from importlib.metadata import entry_points

    found: dict[str, list[EntryPoint]] = {}
    for point in entry_points(group=GROUP):
        if point.name in DRIVERS:
            if point.value != ":".join(DRIVERS[point.name]):
                log.warning("drive entry point %r (%s) ignored: %r is a built-in drive",
                            point.name, _origin(point), point.name)
            continue
        found.setdefault(point.name, []).append(point)
    return found


def _origin(point: EntryPoint) -> str:
    """``module:attr from distribution-version``, to name an entry point in a message."""
    dist = point.dist
    return point.value + (f" from {dist.name} {dist.version}" if dist is not None else "")
