"""The machine the daemon drives: the configuration in force and the drives opened from it.

The two change together: a reload (SIGHUP, between jobs) closes the old drives, opens the new
config's and adopts the new config only once they are open and restored; a config or drives
that fail are refused and the old ones opened again. Drives are always given the last known
axis positions when they open, and the positions are read back from them between moves. The
axes' sway tracker (:class:`~cfstream.streamer.loop.sway.SwayTracker`) lives as long as the
machine: a job starts from the sway the one before left, and a reload keeps it for every axis
whose modes it does not change.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
from collections.abc import Callable, Mapping
from typing import Any

from cfstream.drivers.base import SupportsRestorePosition
from cfstream.errors import CfstreamError
from cfstream.streamer.config import Config, read_config
from cfstream.streamer.daemon.validation import internal_error
from cfstream.streamer.loop.sway import SwayTracker

log = logging.getLogger("cfstream.daemon")

OpenDrives = Callable[[Config], contextlib.AbstractContextManager[Any]]


class Machine:
    """The config read from ``config_path`` and, between :meth:`open` and :meth:`close`, its
    open and enabled drives by axis (``drives``; empty while closed).

    ``open_drives`` is the streamer's drive opener (injected so the daemon stays small).
    Reading the config here refuses an invalid one (InputError) before anything is opened.
    """

    def __init__(self, config_path: str, open_drives: OpenDrives) -> None:
        self.config_path = config_path
        self._open_drives = open_drives
        self.config, self.config_digest = self._load_config()  # InputError: refused here
        self.sway = SwayTracker(self.config)
        self.drives: Mapping[str, Any] = {}
        self._drives_cm: contextlib.ExitStack | None = None

    def _load_config(self) -> tuple[Config, str]:
        """The validated config and the sha256 of the very text validated (read once)."""
        config, text = read_config(self.config_path)
        return config, hashlib.sha256(text.encode()).hexdigest()

    def open(self, positions: dict[str, float]) -> None:
        """Open the drives of the config in force (see :meth:`_open_and_restore`)."""
        self._open_and_restore(self.config, positions)

    def _open_and_restore(self, config: Config, positions: dict[str, float]) -> None:
        """Open (and enable) the drives of ``config``, giving them the last known
        ``positions`` (updated from their feedback once they are ready); a failure on the
        way disables and closes them again before anything else opens."""
        with contextlib.ExitStack() as stack:
            self.drives = stack.enter_context(self._open_drives(config))
            stack.callback(setattr, self, "drives", {})  # forgotten as they close
            for axis, drive in self.drives.items():
                if axis in positions and isinstance(drive, SupportsRestorePosition):
                    drive.restore_position(positions[axis])
            self.update_positions(positions)
            self._drives_cm = stack.pop_all()

    def close(self) -> None:
        """Disable and close the drives, if open."""
        cm, self._drives_cm = self._drives_cm, None
        if cm is not None:
            cm.close()

    def update_positions(self, positions: dict[str, float]) -> None:
        """Update the known ``positions`` from the drives' feedback (between moves)."""
        for axis, drive in self.drives.items():
            feedback = drive.read()
            if feedback is not None:
                positions[axis] = float(feedback.position)

    def reload(self, positions: dict[str, float]) -> bool:
        """SIGHUP: read the config again and reopen the drives from it (given ``positions``,
        as :meth:`open`); whether the new config is now in force. An invalid one, or one
        whose drives fail to open, is refused and logged, and the old config's drives are
        opened again."""
        try:
            config, digest = self._load_config()
        except Exception as exc:  # a bug in validation must not take the daemon down either
            _refuse_reload(exc, "validating the configuration")
            return False
        old = self.config
        self.close()
        try:
            self._open_and_restore(config, positions)
        except Exception as exc:
            _refuse_reload(exc, "opening the drives")
            self._open_and_restore(old, positions)
            return False
        self.config, self.config_digest = config, digest
        self.sway = self.sway.reconfigured(config)
        log.info("configuration reloaded from %s (sha256 %s)", self.config_path, digest[:12])
        return True


def _refuse_reload(exc: Exception, doing: str) -> None:
    """Log why a reload was refused; an unexpected error (a bug) with its traceback."""
    if isinstance(exc, CfstreamError):
        log.error("reload refused, keeping the old configuration: %s", exc)
    else:
        log.error("reload refused, keeping the old configuration: %s", internal_error(exc, doing),
                  exc_info=exc)
