"""The spool: arrival order, temporary names left alone, files refused before parsing."""

from __future__ import annotations

import os

import pytest

from profiles.errors import ConfigError
from streamer.schema import MAX_FILE_BYTES
from streamer.spool import Spool, is_temporary, safe_name


def _drop(spool, name, text="axis: trolley\ndistance: 1.0\n"):
    staging = os.path.join(spool.root, f".staging-{name}")
    with open(staging, "w") as handle:
        handle.write(text)
    os.rename(staging, os.path.join(spool.incoming, name))


def test_arrivals_come_in_rename_order_without_temporary_names(tmp_path):
    spool = Spool(str(tmp_path))
    for name in ("b.yaml", "a.yaml", ".c.yaml", "d.yaml.tmp", "e.yaml~", "f.part"):
        _drop(spool, name)
    names = [arrival.name for arrival in spool.arrivals()]
    # b was renamed in first; equal change times (coarse clock) fall back to the name
    assert set(names) == {"a.yaml", "b.yaml"}
    stamps = {n: os.stat(os.path.join(spool.incoming, n)).st_ctime_ns for n in names}
    assert names == sorted(names, key=lambda n: (stamps[n], n))


@pytest.mark.parametrize("name", [".x.yaml", "x.tmp", "x.part", "x.partial", "x.swp", "x~"])
def test_temporary_names(name):
    assert is_temporary(name)


def test_reading_refuses_what_cannot_be_a_job(tmp_path):
    spool = Spool(str(tmp_path))
    _drop(spool, "notes.txt")
    _drop(spool, "huge.yaml", "#" * (MAX_FILE_BYTES + 1))
    os.symlink("/etc/passwd", os.path.join(spool.incoming, "link.yaml"))
    reasons = {}
    for arrival in spool.arrivals():
        with pytest.raises(ConfigError) as caught:
            spool.read(arrival.path)
        reasons[arrival.name] = str(caught.value)
    assert "not a job file name" in reasons["notes.txt"]
    assert "larger than" in reasons["huge.yaml"]
    assert "not a regular file" in reasons["link.yaml"]


def test_a_job_travels_from_incoming_through_queue_to_done_or_failed(tmp_path):
    spool = Spool(str(tmp_path))
    _drop(spool, "move.yaml")
    [arrival] = spool.arrivals()
    queued = spool.enqueue(arrival.path, "000003")
    assert queued == os.path.join(spool.queue, "000003-move.yaml") and os.path.exists(queued)
    final = spool.finish(queued, done=True, result={"status": "done"})
    assert final == os.path.join(spool.done, "000003-move.yaml")
    assert os.path.exists(final) and os.path.exists(final + ".result.json")
    assert spool.arrivals() == [] and os.listdir(spool.queue) == []

    _drop(spool, "bad.yaml", "axis: [")
    [arrival] = spool.arrivals()
    final = spool.finish(arrival.path, done=False, note="rejected: bad", job_id="000004")
    assert final == os.path.join(spool.failed, "000004-bad.yaml")
    with open(final + ".error") as handle:
        assert handle.read() == "rejected: bad\n"


def test_submitted_names_are_made_harmless(tmp_path):
    assert safe_name("../../etc/cron.d/x") == "x.yaml"
    assert safe_name("a b;c.yml") == "a_b_c.yml"
    assert safe_name("...") == "job.yaml"
    spool = Spool(str(tmp_path))
    path = spool.write_submitted("axis: trolley\n", "../evil", "000009")
    assert path == os.path.join(spool.queue, "000009-evil.yaml")
    assert [n for n in os.listdir(spool.queue) if n.startswith(".")] == []
