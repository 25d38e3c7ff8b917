"""The HMI's password file and sessions, and the scrypt hashes behind them."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from cfstream.errors import ConfigError
from cfstream.streamer.hmi import access
from cfstream.streamer.hmi.access import Access, read_password_file, write_password_file
from cfstream.streamer.passwords import check_password, hash_password


def test_a_hash_checks_its_password_only():
    stored = hash_password("s3cret")
    assert stored.startswith("scrypt$16384$8$1$") and "s3cret" not in stored
    assert check_password("s3cret", stored)
    assert not check_password("s3cret ", stored)
    assert hash_password("s3cret") != stored  # salted
    for broken in ("", "plain", stored.replace("scrypt", "md5"), stored[:-4] + "!!!!",
                   "scrypt$1073741824$8$1$AAAA$AAAA"):  # 1 TiB of memory: matches nothing
        assert not check_password("s3cret", broken), broken


def test_the_password_file_is_written_0600_and_refused_when_others_may_read_it(tmp_path):
    path = str(tmp_path / "hmi.password")
    write_password_file(path, "s3cret")
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert check_password("s3cret", read_password_file(path))
    os.chmod(path, 0o640)
    with pytest.raises(ConfigError) as refused:
        read_password_file(path)
    assert refused.value.key == "--password-file" and "chmod 600" in str(refused.value)
    os.chmod(path, 0o600)
    with open(path, "a") as stream:
        stream.write("scrypt$1$1$1$AA$AA\n")
    with pytest.raises(ConfigError, match="one scrypt"):
        read_password_file(path)
    with pytest.raises(ConfigError, match="No such file"):
        read_password_file(str(tmp_path / "missing"))
    with pytest.raises(ConfigError, match="empty"):
        write_password_file(path, "")


def test_a_password_file_is_written_through_outfile(tmp_path):
    # checked first (a FIFO or a directory refused naming the flag: a FIFO would block),
    # then a hidden temporary renamed onto it: an old file readable by others is replaced by
    # one that is not, and no temporary is left beside it
    path = tmp_path / "pw"
    path.write_text("old")
    path.chmod(0o644)
    write_password_file(str(path), "s3cret")
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert check_password("s3cret", read_password_file(str(path)))
    assert os.listdir(tmp_path) == ["pw"]
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "folder").mkdir()
    for name, kind in (("fifo", "is a FIFO"), ("folder", "is a directory")):
        with pytest.raises(ConfigError) as refused:
            write_password_file(str(tmp_path / name), "s3cret")
        assert refused.value.key == "--set-password" and kind in str(refused.value)


def test_set_password_from_stdin_and_a_bad_file_is_one_line_exit_2(tmp_path):
    path = tmp_path / "pw"
    done = subprocess.run([sys.executable, "-m", "cfstream", "hmi", "--set-password",
                           str(path)], input="a b c\n", text=True, capture_output=True)
    assert done.returncode == 0, done.stderr
    assert check_password("a b c", read_password_file(str(path)))
    path.chmod(0o644)
    served = subprocess.run([sys.executable, "-m", "cfstream", "hmi", "--password-file",
                             str(path), "--port", "1"], text=True, capture_output=True,
                            timeout=60)
    assert served.returncode == 2
    assert len(served.stderr.strip().splitlines()) == 1 and "--password-file" in served.stderr
    fast = subprocess.run([sys.executable, "-m", "cfstream", "hmi", "--rate", "50"],
                          text=True, capture_output=True, timeout=60)
    assert fast.returncode == 2 and fast.stderr.strip() == \
        "cfstream hmi: --rate: 50 is not between 1 and 20 (per second)"


def test_sessions_lapse_and_are_bounded(monkeypatch):
    # every session on the test's clock: one made on the machine's monotonic clock lapses
    # after the test's sessions or before them depending on the machine's uptime (it failed
    # past 8.3 h of uptime)
    clock = [1000.0]
    monkeypatch.setattr(access.time, "monotonic", lambda: clock[0])
    gate = Access(hash_password("pw"))
    assert gate.login("nope") is None
    token, session = gate.login("pw")
    assert gate.session(token) is session and gate.session("other") is None
    token, _ = gate.login("pw")
    clock[0] += access.SESSION_S + 1
    assert gate.session(token) is None
    monkeypatch.setattr(access, "MAX_SESSIONS", 3)
    tokens = [gate.login("pw")[0] for _ in range(5)]
    assert sum(gate.session(t) is not None for t in tokens) == 3
    gate.logout(tokens[-1])
    assert gate.session(tokens[-1]) is None
    assert not Access(None).enabled and Access(None).login("") is None
