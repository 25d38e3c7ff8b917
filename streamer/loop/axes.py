"""Opening the configured axes' drives: built from their config sections, enabled, and
disabled again on the way out, whatever happens in between."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

from cfstream.drivers.base import Drive, SupportsTrafficLog
from cfstream.drivers.registry import create_drive
from cfstream.errors import ConfigError
from cfstream.outfile import check_writable
from cfstream.streamer.config import Config


@contextlib.contextmanager
def open_drives(config: Config, axes: Sequence[str] | None = None, *,
                traffic_log: str | None = None,
                enable: bool = True) -> Iterator[dict[str, Drive]]:
    """Yield ``{axis: Drive}`` for ``axes`` (default: all configured), enabled (with
    ``enable=False`` the caller enables them, e.g. once a plan has passed its checks).

    Each drive validates its own settings here (ConfigError naming the key path and the
    config file, like the config's own errors, before anything is enabled). ``traffic_log``
    (``--log-can``) is passed to every drive's ``record_traffic`` (a drive without
    SupportsTrafficLog is refused) and checked writable before any drive is enabled; with
    several axes each gets ``<log>.<axis>`` unless there is only one. On exit every drive is
    disabled and closed.
    """
    names = list(config.axes) if axes is None else list(axes)
    with contextlib.ExitStack() as stack:
        drives: dict[str, Drive] = {}
        for name in names:
            axis = config.axes[name]
            with config.naming_the_file():
                drive = create_drive(axis.drive, period=config.period, key=f"{axis.key}.drive")
            drives[name] = stack.enter_context(drive)
        for name, drive in drives.items():
            if traffic_log is not None:
                if not isinstance(drive, SupportsTrafficLog):
                    raise ConfigError("--log-can", f"the {drive.kind or 'selected'} drive has "
                                                   f"no bus to record")
                path = traffic_log if len(drives) == 1 else f"{traffic_log}.{name}"
                drive.record_traffic(path)  # refuses a suffix unknown, a bus that cannot
                check_writable(path, "--log-can")  # every axis's, before any is enabled
        if enable:
            for drive in drives.values():
                drive.enable()
        yield drives
