"""How the daemon validates a job, and how it words a bug met while validating.

A job is validated when it arrives (from ``incoming/`` or the control socket), again when a
restart finds it still queued, and again when a reload changes the config. A bug met while
validating a job or a config is refused like invalid input, in words that say it is a bug.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping

from cfstream.errors import InputError
from cfstream.streamer.config import Config
from cfstream.streamer.daemon.spool import Spool, job_id_of
from cfstream.streamer.jobs import Job, parse_job_text
from cfstream.streamer.loop.sequence import prepare_sequence

log = logging.getLogger("cfstream.daemon")


def validate_job(spool: Spool, path: str, text: str | None, config: Config,
                 positions: Mapping[str, float]) -> Job:
    """Read the job in ``path`` (unless its ``text`` is given), validate it under ``config``
    and check its plan (every step) against the limits (from the known ``positions``);
    InputError for every refusal.

    Any other exception is a bug in validation. It must not take the daemon down: a
    restart would meet the same file again, and anyone who may submit could keep the
    service down. It is logged with its traceback and refused like invalid input.
    """
    try:
        job = parse_job_text(spool.read(path) if text is None else text, config,
                             _job_source(path))
        prepare_sequence(job, config, positions)
    except InputError:
        raise
    except Exception as exc:
        name = os.path.basename(path)
        log.error("job file %s: unexpected error while validating", name, exc_info=exc)
        raise InputError(name, internal_error(exc, "validating")) from exc
    return job


def internal_error(exc: Exception, doing: str) -> str:
    """One line saying honestly that ``exc`` is a bug met while ``doing``, not bad input."""
    return (f"internal error while {doing}: {type(exc).__name__}: {' '.join(str(exc).split())}"
            " (a bug; see the daemon's log)")


def _job_source(path: str) -> str:
    """The source a job is validated under: its spool name without the ``<id>-`` prefix."""
    name = os.path.basename(path)
    _, _, rest = name.partition("-")
    return rest if job_id_of(name) is not None and rest else name
