"""The daemon's machine: its config and the drives opened from it, swapped on a reload."""

from __future__ import annotations

import contextlib

from cfstream.streamer.daemon.machine import Machine


def test_drives_that_fail_after_opening_are_closed_before_the_old_ones_reopen(repo_root):
    """A reload whose new drive opens but then fails (restoring its position, here) must not
    leave it open and enabled while the old config's drives are opened again."""
    events = []

    class Drive:
        def __init__(self, name):
            self.name = name

        def restore_position(self, position):
            if self.name == "new":
                raise RuntimeError("restore failed")

        def read(self):
            return None

    names = iter(["old", "new", "old again"])

    @contextlib.contextmanager
    def open_drives(config):
        name = next(names)
        events.append(f"open {name}")
        try:
            yield {"trolley": Drive(name)}
        finally:
            events.append(f"close {name}")

    machine = Machine(str(repo_root / "config.yaml"), open_drives)
    positions = {"trolley": 1.0}
    machine.open(positions)
    assert machine.reload(positions) is False
    assert events == ["open old", "close old", "open new", "close new", "open old again"]
    assert machine._drives_cm is not None and machine.drives["trolley"].name == "old again"
    machine.close()
