"""``--log-can`` and an earlier log: a run refused before its drive is enabled (bad suffix, an
interface that cannot hand back our frames, a target refused at plan time) leaves the file as
it was; the file is made at enable, and then holds the traffic from the moment the bus opened.
A FIFO, a socket or a directory put at the path after the check is refused at enable, at once,
before anything is asked of the drive."""

from __future__ import annotations

import logging
import os
import socket
import stat
import struct
import threading
import time

import can
import can.io.mf4
import pytest
import yaml
from can_support import (
    CAN_VIRTUAL_CONFIG,
    MULTICAST_LIKE_BACKEND,
    NODE_ID,
    RPDO1,
    SDO_REQUEST,
    can_settings,
    hand_driven,
    ids,
    sniffer,
    unique_channel,
)

from cfstream.errors import ConfigError
from cfstream.streamer.cli.main import main
from cfstream.streamer.loop import axes

EARLIER = b"(1.0) vcan0 205#0F00000020A10700\n"  # a candump line from an earlier run
SETPOINTS = (0.02, 0.04, 0.04) + (0.0,) * 8
# SDO upload request (0x40) of position actual, 0x6064 sub 0: what position_at_rest asks
POSITION_UPLOAD = bytes([0x40, 0x64, 0x60, 0x00])


def earlier_log(tmp_path, name="bus.log"):
    path = tmp_path / name
    path.write_bytes(EARLIER)
    return path


def build(channel=None, **overrides):
    return hand_driven(can_settings(channel or unique_channel(), **overrides))


def test_an_unknown_suffix_is_refused_and_the_file_kept(tmp_path):
    path = earlier_log(tmp_path, "bus.unknown")
    with build() as drive, pytest.raises(ConfigError, match=r"^--log-can: .*\.unknown"):
        drive.record_traffic(str(path))
    assert path.read_bytes() == EARLIER


def test_a_format_whose_writer_is_not_installed_is_refused_and_the_file_kept(
        tmp_path, monkeypatch):
    # python-can's MF4 writer raises NotImplementedError without asammdf: it was a traceback
    monkeypatch.setattr(can.io.mf4, "asammdf", None)
    path = earlier_log(tmp_path, "bus.mf4")
    with build() as drive, pytest.raises(ConfigError, match=r"^--log-can: .*asammdf"):
        drive.record_traffic(str(path))
    assert path.read_bytes() == EARLIER


def test_a_format_whose_writer_opens_the_file_itself_is_refused_and_the_file_kept(tmp_path):
    # python-can's SqliteWriter takes a name, not an open file: its open could not be checked
    path = earlier_log(tmp_path, "bus.db")
    with build() as drive, pytest.raises(ConfigError, match=r"^--log-can: .*SqliteWriter"):
        drive.record_traffic(str(path))
    assert path.read_bytes() == EARLIER


def test_a_character_device_under_a_log_name_is_written_in_place(tmp_path):
    path = tmp_path / "bus.asc"
    path.symlink_to(os.devnull)  # a name python-can has a writer for, a device behind it
    with build() as drive:
        drive.record_traffic(str(path))
        drive.enable()
        for v in SETPOINTS:
            drive.write(v)
            drive.read()
    assert path.is_symlink() and stat.S_ISCHR(os.stat(os.devnull).st_mode)


def test_a_path_that_is_a_directory_is_refused_naming_log_can_before_any_enable(tmp_path,
                                                                                capsys):
    directory = tmp_path / "bus.log"
    directory.mkdir()
    code = main(["run", str(_job(tmp_path, "target: 1.0\nvelocity_limit: 0.2\n")), "--config",
                 str(_config(tmp_path)), "--speed", "fast", "--log-can", str(directory)])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.splitlines() == [f"cfstream run: --log-can: {directory} is a directory"]


def test_an_interface_that_cannot_hand_back_our_frames_keeps_the_file(tmp_path, monkeypatch):
    monkeypatch.setitem(can.interfaces.BACKENDS, "udp_multicast", MULTICAST_LIKE_BACKEND)
    path = earlier_log(tmp_path)
    with (build(interface="udp_multicast") as drive,
          pytest.raises(ConfigError, match=r"^--log-can: the traffic log records")):
        drive.record_traffic(str(path))
    assert path.read_bytes() == EARLIER


def test_a_drive_closed_before_enable_keeps_an_earlier_log(tmp_path):
    # what a target job refused at plan time does: the bus is open, the position read by SDO
    path = earlier_log(tmp_path)
    with build() as drive:
        drive.record_traffic(str(path))
        assert drive.position_at_rest() == pytest.approx(0.0)
        assert path.read_bytes() == EARLIER
    assert path.read_bytes() == EARLIER


def test_a_drive_closed_before_enable_writes_what_it_heard_to_a_new_log(tmp_path):
    path = tmp_path / "bus.log"
    with build() as drive:
        drive.record_traffic(str(path))
        drive.position_at_rest()
        assert not path.exists()  # made at enable, or at close when there was no file
    frames = list(can.LogReader(str(path)))
    assert any(f.arbitration_id == SDO_REQUEST and bytes(f.data[:4]) == POSITION_UPLOAD
               for f in frames)
    assert RPDO1 not in ids(frames)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_enable_replaces_an_earlier_log_with_all_the_traffic_since_the_bus_opened(
        tmp_path, suffix):
    path = earlier_log(tmp_path, f"bus{suffix}")
    with build() as drive:
        drive.record_traffic(str(path))
        drive.position_at_rest()  # before enable: heard, kept in memory, written at enable
        drive.enable()
        for v in SETPOINTS:
            drive.write(v)
            drive.read()  # paces the ticks; the log, not the feedback, is under test here
    frames = list(can.LogReader(str(path)))
    rpdos = [struct.unpack("<Hi", f.data) for f in frames if f.arbitration_id == RPDO1]
    assert rpdos[:len(SETPOINTS)] == [(0x0F, round(v * 100_000)) for v in SETPOINTS]
    nmt = [bytes(f.data) for f in frames if f.arbitration_id == 0]
    # PRE-OPERATIONAL for the position read, again at enable, OPERATIONAL, STOPPED at close
    assert nmt == [bytes([0x80, NODE_ID])] * 2 + [bytes([0x01, NODE_ID]),
                                                  bytes([0x02, NODE_ID])]
    upload = next(i for i, f in enumerate(frames) if f.arbitration_id == SDO_REQUEST
                  and bytes(f.data[:4]) == POSITION_UPLOAD)
    assert upload < ids(frames).index(RPDO1)


def test_a_log_that_cannot_be_made_at_enable_refuses_it_before_any_sdo(tmp_path, caplog):
    directory = tmp_path / "logs"
    directory.mkdir()
    path = directory / "bus.log"
    channel = unique_channel()
    with sniffer(channel) as capture, build(channel) as drive:
        drive.record_traffic(str(path))
        directory.rmdir()  # gone between the check and enable
        before = len(capture.snapshot())
        with pytest.raises(ConfigError, match=r"^--log-can: cannot write .*bus\.log"):
            drive.enable()
        time.sleep(0.05)  # the sniffer hears a frame a moment after it is sent
        assert SDO_REQUEST not in ids(capture.snapshot()[before:])  # nothing asked of it
        with caplog.at_level(logging.WARNING, logger="cfstream.drivers.can"):
            drive.close()
    assert not directory.exists()
    assert "traffic log not written" in caplog.text


def _put(path, kind):
    """A FIFO (``fifo+reader``: with a reader, whose open works, which ``fifo`` alone blocks),
    a socket or a directory at ``path``; the reader's descriptor, if any."""
    if kind == "directory":
        path.mkdir()
    elif kind == "socket":
        server = socket.socket(socket.AF_UNIX)
        server.bind(str(path))
        server.close()
    else:
        os.mkfifo(path)
        return os.open(path, os.O_RDONLY | os.O_NONBLOCK) if kind == "fifo+reader" else None
    return None


def _unless_it_blocks(work, fifo, timeout=30.0):
    """``work()`` in a thread, the exception it raised (None if none). If it blocks (in the
    open of the FIFO ``fifo``, as python-can's own open did), a reader is opened to let it go
    on, and the test fails instead of hanging the suite."""
    outcome = []

    def run():
        try:
            work()
        except Exception as exc:  # handed to the test to judge
            outcome.append(exc)
        else:
            outcome.append(None)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # left open: the writer may write on
        thread.join(timeout)
        pytest.fail(f"blocked on {fifo}")
    return outcome[0]


#: what _put makes: its name in the refusal, its file type
PUT = {"fifo": ("a FIFO", stat.S_IFIFO), "fifo+reader": ("a FIFO", stat.S_IFIFO),
       "socket": ("a socket", stat.S_IFSOCK), "directory": ("a directory", stat.S_IFDIR)}


@pytest.mark.parametrize("kind", list(PUT))
def test_a_fifo_put_at_the_path_after_the_check_is_refused_at_enable_without_blocking(
        tmp_path, kind):
    path = tmp_path / "bus.asc"
    channel = unique_channel()
    reader = None
    try:
        with sniffer(channel) as capture, build(channel) as drive:
            drive.record_traffic(str(path))
            reader = _put(path, kind)  # between the check and enable
            before = len(capture.snapshot())
            error = _unless_it_blocks(drive.enable, path)
            time.sleep(0.05)  # the sniffer hears a frame a moment after it is sent
            assert SDO_REQUEST not in ids(capture.snapshot()[before:])  # nothing asked of it
            assert not drive.enabled
        written = os.stat(path).st_mode
    finally:
        if reader is not None:
            os.close(reader)
    name, file_type = PUT[kind]
    assert isinstance(error, ConfigError)
    assert str(error) == f"--log-can: {path} is {name}, not a regular file"
    assert stat.S_IFMT(written) == file_type  # closed, the drive wrote no log in its place


def test_cfstream_run_refuses_a_fifo_put_at_the_log_after_the_check_in_one_line(
        tmp_path, capsys, monkeypatch):
    path = tmp_path / "bus.log"

    def check_then_swap(name, option):
        axes_check(name, option)
        os.mkfifo(name)

    axes_check = axes.check_writable
    monkeypatch.setattr(axes, "check_writable", check_then_swap)
    job = _job(tmp_path, "target: 1.0\nvelocity_limit: 0.2\n")
    codes = []
    error = _unless_it_blocks(lambda: codes.append(main([
        "run", str(job), "--config", str(_config(tmp_path)), "--speed", "fast",
        "--log-can", str(path)])), path)
    out, err = capsys.readouterr()
    assert error is None and codes == [2] and out == ""
    assert err.splitlines() == [f"cfstream run: --log-can: {path} is a FIFO, not a regular file"]
    assert path.is_fifo()


def _config(tmp_path):
    """The virtual-bus CAN config on a channel of its own."""
    tree = yaml.safe_load(CAN_VIRTUAL_CONFIG.read_text())
    tree["axes"]["trolley"]["drive"]["channel"] = unique_channel()
    config = tmp_path / "config.yaml"
    config.write_text(yaml.safe_dump(tree))
    return config


def _job(tmp_path, move):
    job = tmp_path / "job.yaml"
    job.write_text("axis: trolley\n" + move)
    return job


def test_cfstream_run_refused_at_plan_time_keeps_an_earlier_log(tmp_path, capsys):
    job = _job(tmp_path, "target: 40.0\nvelocity_limit: 0.5\n")  # beyond v_max
    path = earlier_log(tmp_path)
    code = main(["run", str(job), "--config", str(_config(tmp_path)), "--speed", "fast",
                 "--log-can", str(path)])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and len(err.splitlines()) == 1 and "v_max" in err
    assert path.read_bytes() == EARLIER
