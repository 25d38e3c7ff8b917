"""The spool: arrival order, temporary names left alone, files refused before parsing."""

from __future__ import annotations

import os

import pytest

from cfstream.errors import ConfigError
from cfstream.streamer.daemon.spool import (
    NAME_MAX,
    FiledEnd,
    Spool,
    is_temporary,
    safe_name,
    shortened,
    spool_name,
)
from cfstream.textfile import MAX_FILE_BYTES


def _drop(spool, name, text="axis: trolley\ndistance: 1.0\n"):
    staging = os.path.join(spool.root, ".staging")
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
    final = spool.finish(queued, job_id="000003", done=True, result={"status": "done"})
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
    # pending (no restart admits it) until its acceptance is journalled; no temporary left
    assert os.listdir(spool.queue) == [".000009-evil.yaml.submitted"]
    assert spool.complete_submission(path)
    assert os.listdir(spool.queue) == ["000009-evil.yaml"]


#: names of every length near the limit: ASCII, 2- and 4-byte UTF-8, bytes that are not UTF-8
_LONG_NAMES = [stem * ((n - len(suffix)) // len(stem.encode())) + suffix
               for stem in ("a", "\u00e9", "\U0001f600")
               for n in (10, 200, 226, 231, 232, 240, 248, 249, 250, 255)
               for suffix in (".yaml", ".yml", ".txt", "")]
_LONG_NAMES += [os.fsdecode(b"\xff\xfe" * n + b".yaml") for n in (10, 113, 116, 125)]


@pytest.mark.parametrize("job_id", ["000001", "1234567"])
def test_every_name_the_spool_makes_fits_in_name_max(job_id):
    for name in _LONG_NAMES:
        made = spool_name(job_id, name)
        assert made == spool_name(job_id, name)  # deterministic
        assert made.startswith(f"{job_id}-")  # the job id keeps it unique
        longest = os.fsencode(f".{made}.result.json.tmp")  # its result's temporary
        assert len(longest) <= NAME_MAX, (name, len(longest))
        rest = made.removeprefix(f"{job_id}-")
        if len(os.fsencode(f".{job_id}-{name}.result.json.tmp")) <= NAME_MAX:
            assert rest == name  # a name that fits is kept as it is
        else:  # cut, marked, and a job still a job (nothing else one)
            head, _, suffix = rest.rpartition("~")
            assert name.startswith(head)
            assert suffix == next((s for s in (".yaml", ".yml") if name.endswith(s)), "")
        if "\udcff" not in name:  # UTF-8 in, UTF-8 out: never half a character
            os.fsencode(rest).decode("utf-8")


def test_long_names_pass_through_the_whole_spool(tmp_path):
    """The daemon's crash: a 232-255 byte job name could be queued (or not even that) but
    not filed, as the temporary of its result beside it passed NAME_MAX."""
    spool = Spool(str(tmp_path))
    for i, name in enumerate(_LONG_NAMES):
        _drop(spool, name)
        [arrival] = spool.arrivals()
        job_id = f"{i + 1:06d}"
        queued = spool.enqueue(arrival.path, job_id)
        final = spool.finish(queued, job_id=job_id, done=i % 2 == 0, note="failed: x",
                             result={"status": "x"})
        assert os.path.exists(final + ".result.json") and os.path.exists(final + ".error")
    assert len(os.listdir(spool.done)) + len(os.listdir(spool.failed)) == 3 * len(_LONG_NAMES)
    assert os.listdir(spool.queue) == [] == os.listdir(spool.incoming)


def test_a_name_from_before_is_shortened_when_filed(tmp_path):
    """A queue file named by a daemon that did not shorten (it crashed filing it)."""
    spool = Spool(str(tmp_path))
    old = os.path.join(spool.queue, "000328-" + "a" * 227 + ".yaml")
    with open(old, "w") as handle:
        handle.write("axis: trolley\n")
    final = spool.finish(old, job_id="000328", done=False, note="aborted: crash")
    assert os.path.basename(final) == "000328-" + "a" * 225 + "~.yaml"
    assert sorted(os.listdir(spool.failed)) == [os.path.basename(final),
                                                os.path.basename(final) + ".error"]


def test_shortened_keeps_a_job_a_job_and_anything_else_not_one():
    assert shortened("short.yaml", 80) == "short.yaml"
    assert shortened("x" * 100 + ".yml", 20) == "x" * 15 + "~.yml"
    assert shortened("x" * 100 + ".txt", 20) == "x" * 19 + "~"
    assert shortened("x.yaml" + "y" * 100, 12) == "x.yamlyyyyy~"  # never cut into a .yaml
    assert shortened("\u00e9" * 50, 10) == "\u00e9" * 4 + "~"  # 9 bytes: not half of one
    assert safe_name("x" * 100) == "x" * 79 + "~.yaml"


def test_a_job_file_gone_before_it_is_read_is_a_read_error_not_a_bug(tmp_path):
    spool = Spool(str(tmp_path))
    with pytest.raises(ConfigError) as refused:
        spool.read(os.path.join(spool.queue, "000001-gone.yaml"))
    assert refused.value.key == "000001-gone.yaml" and "cannot read the job" in str(refused.value)


def test_filed_end_reads_back_what_finish_filed(tmp_path):
    """What the daemon's start-up takes a job's end from when a crash came between filing it
    and journalling its end (test_recovery.py runs the real crash)."""
    spool = Spool(str(tmp_path))
    queued = [os.path.join(spool.queue, f"00000{i}-j.yaml") for i in (1, 2, 3)]
    for path in queued:
        with open(path, "w") as handle:
            handle.write("axis: trolley\n")
    assert [spool.filed_end(path, f"00000{i}") for i, path in enumerate(queued, 1)] == [
        None] * 3  # not filed yet
    result = {"status": "done", "duration": float("nan"), "axes": {"trolley": {"position": 1}}}
    spool.finish(queued[0], job_id="000001", done=True, result=result)
    spool.finish(queued[1], job_id="000002", done=False, note="tripped: lag: 0.2 m",
                 result={"status": "tripped"})
    spool.finish(queued[2], job_id="000003", done=False, note="cancelled: by request")
    done = spool.filed_end(queued[0], "000001")
    assert (done.status, done.reason, done.result["axes"]) == ("done", "", result["axes"])
    assert spool.filed_end(queued[1], "000002") == FiledEnd("tripped", "lag: 0.2 m",
                                                            {"status": "tripped"})
    assert spool.filed_end(queued[2], "000003") == FiledEnd("cancelled", "by request", None)
    assert spool.failed_jobs() == ["000002-j.yaml", "000003-j.yaml"]
    assert spool.highest_id() == 3
    with open(os.path.join(spool.done, "000001-j.yaml.result.json"), "w") as handle:
        handle.write("{torn")  # not as finish writes it: no end can be read from it
    assert spool.filed_end(queued[0], "000001") is None


def test_a_symlink_swapped_in_after_the_scan_is_refused_once_moved(tmp_path):
    """A writer may swap its file in incoming/ (group-writable) for a symlink between the
    scan and the move: what is checked is the entry moved into queue/, where only the daemon
    may write, so nothing can be swapped between that check and the read."""
    spool = Spool(str(tmp_path))
    secret = tmp_path / "secret.yaml"
    secret.write_text("axis: trolley\ndistance: 1.0\n")
    _drop(spool, "job.yaml")
    [arrival] = spool.arrivals()
    assert arrival.regular
    os.unlink(arrival.path)
    os.symlink(secret, arrival.path)
    queued = spool.enqueue(arrival.path, "000001")
    assert os.path.islink(queued)  # the link itself was moved, not what it points to
    with pytest.raises(ConfigError, match="not a regular file"):
        spool.read(queued)


def test_a_file_given_back_to_incoming_is_moved_in_one_rename_never_over_another(
        tmp_path, monkeypatch):
    """Found by the kill cycles: given back by a link and an unlink, a kill between the two
    left the job in queue/ and incoming/, and both were admitted and run."""
    spool = Spool(str(tmp_path))
    queued = os.path.join(spool.queue, "000001-job.yaml")
    with open(queued, "w") as handle:
        handle.write("axis: trolley\ndistance: 0.1\n")
    monkeypatch.setattr(os, "link", None)  # a rename alone: nothing else is called
    monkeypatch.setattr(os, "unlink", None)
    assert spool.give_back(queued, "job.yaml")
    assert os.listdir(spool.queue) == [] and os.listdir(spool.incoming) == ["job.yaml"]
    with open(queued, "w") as handle:
        handle.write("axis: trolley\ndistance: 0.2\n")
    assert not spool.give_back(queued, "job.yaml")  # a newer drop of that name stays
    assert os.path.exists(queued)
    with open(os.path.join(spool.incoming, "job.yaml")) as handle:
        assert "0.1" in handle.read()
