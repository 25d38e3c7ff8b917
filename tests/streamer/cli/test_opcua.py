"""``cfstream opcua``'s refusals before anything is served (exit 2, one line naming the key),
and ``--hash-password``."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
import yaml

from cfstream.streamer.cli.main import main
from cfstream.streamer.passwords import check_password


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def files(tmp_path):
    """A settings file with a certificate, key and users file beside it (not real PEM:
    nothing here gets as far as loading them), the secrets mode 0600."""
    for name in ("cert.pem", "key.pem"):
        (tmp_path / name).write_text("x")
    (tmp_path / "key.pem").chmod(0o600)
    users = tmp_path / "users.yaml"
    users.write_text("users: {}\n")
    users.chmod(0o600)
    return tmp_path


def settings(files, **security):
    tree = {"security": {"certificate": "cert.pem", "private_key": "key.pem",
                         "users_file": "users.yaml", **security}}
    path = files / "opcua.yaml"
    path.write_text(yaml.safe_dump(tree))
    return str(path)


def test_the_settings_are_required(capsys):
    code, _, err = run(capsys, "opcua")
    assert code == 2
    assert err == "cfstream opcua: --config: the gateway's settings file is required\n"


@pytest.mark.parametrize(("security", "key"), [
    ({"anonymus": True}, "security.anonymus"),
    ({"policies": ["Basic128"]}, "security.policies[0]"),
    ({"policies": []}, "security.policies"),
    ({"certificate": None}, "security.certificate"),
    ({"anonymous": "yes"}, "security.anonymous"),
    ({"client_certificates": [{"certificate": "c.pem", "role": "admin"}]},
     "security.client_certificates[0].role"),
])
def test_invalid_settings_are_one_line_naming_the_key(capsys, files, security, key):
    code, out, err = run(capsys, "opcua", "--config", settings(files, **security))
    assert code == 2 and out == ""
    assert err.startswith(f"cfstream opcua: {key}: ") and err.count("\n") == 1


@pytest.mark.parametrize("endpoint", ["http://127.0.0.1:4840", "opc.tcp://127.0.0.1",
                                      "opc.tcp://:4840/x", "opc.tcp://h:99999/x"])
def test_a_bad_endpoint_is_refused(capsys, files, endpoint):
    path = Path(settings(files))
    path.write_text(yaml.safe_dump({**yaml.safe_load(path.read_text()), "endpoint": endpoint}))
    code, _, err = run(capsys, "opcua", "--config", str(path))
    assert code == 2 and err.startswith("cfstream opcua: endpoint: ")


@pytest.mark.parametrize("name", ["key.pem", "users.yaml"])
@pytest.mark.parametrize("mode", [0o640, 0o604, 0o620])
def test_a_secret_others_may_read_refuses_to_start(capsys, files, name, mode):
    (files / name).chmod(mode)
    code, _, err = run(capsys, "opcua", "--config", settings(files))
    key = "security.private_key" if name == "key.pem" else "security.users_file"
    assert code == 2
    assert err == (f"cfstream opcua: {key}: {name} is readable or writable by group or "
                   f"others (mode {mode:04o}); chmod 600 it\n")


def test_a_password_in_the_clear_is_refused(capsys, files):
    (files / "users.yaml").write_text("users: {plc1: {role: operator, password: secret}}\n")
    code, _, err = run(capsys, "opcua", "--config", settings(files))
    assert code == 2 and err.startswith("cfstream opcua: users.plc1.password: must be a hash")


def test_hash_password_prints_a_hash_of_stdin(capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO("crane-op-pw\n"))
    code, out, _ = run(capsys, "opcua", "--hash-password")
    stored = out.strip()
    assert code == 0 and stored.startswith("scrypt$16384$8$1$")
    assert check_password("crane-op-pw", stored) and not check_password("crane-op-p", stored)
    monkeypatch.setattr("sys.stdin", io.StringIO("crane-op-pw\n"))
    assert run(capsys, "opcua", "--hash-password")[1].strip() != stored  # salted


def test_an_empty_password_is_refused(capsys, monkeypatch):
    monkeypatch.setattr("sys.stdin", io.StringIO("\n"))
    code, _, err = run(capsys, "opcua", "--hash-password")
    assert code == 2 and err == "cfstream opcua: password: must not be empty\n"
