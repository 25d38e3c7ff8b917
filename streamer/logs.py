"""Log lines a person can read: one line per event on stderr, where systemd collects them.

Under systemd (``JOURNAL_STREAM`` names our stderr) each line starts with its syslog priority
(``<4>``) so the journal records the level and adds its own timestamp; on a terminal each line
carries the time and the level instead.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping

#: logging level -> syslog priority (sd-daemon(3) prefixes)
_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3,
             logging.CRITICAL: 2}


class _JournalFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        priority = _PRIORITY.get(record.levelno, 6)
        return f"<{priority}>{super().format(record)}".replace("\n", " | ")


class _TerminalFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return super().format(record).replace("\n", " | ")


def stderr_is_journal(environ: Mapping[str, str]) -> bool:
    """True when stderr is the journal stream systemd connected (``JOURNAL_STREAM=dev:ino``)."""
    value = environ.get("JOURNAL_STREAM", "")
    try:
        info = os.fstat(sys.stderr.fileno())
    except (OSError, ValueError):
        return False
    return bool(value) and value == f"{info.st_dev}:{info.st_ino}"


def configure_logging(environ: Mapping[str, str] | None = None,
                      level: int = logging.INFO) -> None:
    """Send the ``cfstream`` loggers' records to stderr, one line each."""
    env = os.environ if environ is None else environ
    handler = logging.StreamHandler(sys.stderr)
    if stderr_is_journal(env):
        handler.setFormatter(_JournalFormatter("%(message)s"))
    else:
        handler.setFormatter(_TerminalFormatter("%(asctime)s %(levelname)s %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)


def quiet_library_logs() -> None:
    """On the command line every failure is reported once, in cfstream's words (one line and
    the exit code); canopen's own records of the same events (an SDO abort, say) would print
    before it through Python's last-resort handler, used only while no logger on the way has
    a handler. A NullHandler on canopen's logger ends that, and nothing else: its records
    still propagate to the root, so the daemon (configure_logging) keeps them."""
    logging.getLogger("canopen").addHandler(logging.NullHandler())
