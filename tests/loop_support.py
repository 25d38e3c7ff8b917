"""Helpers shared by the streaming loop's tests: a hook that acts once at a given cycle."""

from __future__ import annotations

from collections.abc import Callable


class Inject:
    """An on_cycle hook that does ``action`` once, at cycle ``at``."""

    def __init__(self, at: int, action: Callable[[], object]) -> None:
        self.at, self.action, self.cycle = at, action, 0

    def __call__(self) -> None:
        if self.cycle == self.at:
            self.action()
        self.cycle += 1
