"""The live progress line of ``cfstream run``: printed on a terminal by its own thread a few
times a second, while the control loop only hands it the latest state."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from typing import TextIO

from cfstream.streamer.loop.runner import Progress

#: Seconds between two refreshes of the live progress line.
PROGRESS_REFRESH = 0.25


@contextlib.contextmanager
def progress_line(stream: TextIO,
                  enabled: bool) -> Iterator[Callable[[Progress], None] | None]:
    """Yield the runner's progress callback (None when not ``enabled``); a thread prints the
    latest state on ``stream`` and clears the line on the way out."""
    if not enabled:
        yield None
        return
    latest: list[Progress | None] = [None]
    done = threading.Event()

    def show() -> None:
        while not done.wait(PROGRESS_REFRESH):
            if latest[0] is not None:
                stream.write("\r" + format_progress(latest[0]) + "\033[K")
                stream.flush()
        stream.write("\r\033[K")
        stream.flush()

    def keep(progress: Progress) -> None:  # called from the control loop: store only
        latest[0] = progress

    printer = threading.Thread(target=show, name="cfstream-progress", daemon=True)
    printer.start()
    try:
        yield keep
    finally:
        done.set()
        printer.join()


def format_progress(p: Progress) -> str:
    """One line: elapsed / total command time, then each axis's position, velocity, sway."""
    parts = [f"{p.t:6.2f} / {p.duration:.2f} s"]
    for name, s in p.axes.items():
        sway = "" if s.deflection is None else f"  sway {s.deflection * 100:+5.1f} cm"
        parts.append(f"{name} {s.position:8.4f} m  {s.velocity:+.3f} m/s{sway}")
    return "   ".join(parts)
