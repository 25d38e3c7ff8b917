"""Reading config and job files: only regular files, numbers of any size refused by key path,
plain scalars typed by the YAML 1.2 core schema, and default job names that are valid."""

from __future__ import annotations

import contextlib
import errno
import os
import threading

import pytest
import yaml

from cfstream.errors import ConfigError
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import parse_config
from cfstream.streamer.jobs import load_job, parse_job_text
from cfstream.textfile import read_text
from cfstream.yamlfile import MAX_INT_DIGITS, parse_yaml

CONFIG_TEXT = """\
period: 0.035
axes:
  trolley:
    limits: {v_max: 0.339, a_max: 0.678}
    modes: [1.45, 2.61]
    drive: {kind: plant, accel_limit: 0.678}
"""
HUGE = "1" + "0" * 400  # beyond the float range (1.8e308)


@pytest.fixture(scope="module")
def config():
    return parse_config(parse_yaml(CONFIG_TEXT, "c"), "c")


def config_with(line: str, replacing: str = "period: 0.035"):
    return parse_config(parse_yaml(CONFIG_TEXT.replace(replacing, line), "c.yaml"), "c.yaml")


def refusal(call) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        call()
    return info.value


# -- huge integers ----------------------------------------------------------------------------

@pytest.mark.parametrize("sign", ["", "-"])
def test_a_huge_integer_is_refused_by_its_key_path(config, sign):
    error = refusal(lambda: parse_job_text(f"axis: trolley\ndistance: {sign}{HUGE}\n", config,
                                           "job.yaml"))
    assert error.key == "distance"
    assert str(error) == "distance: must be finite, got an integer of 401 digits (job.yaml)"


@pytest.mark.parametrize(("kind", "key"), [("plant", "accel_limit"), ("can", "heartbeat_period")])
def test_a_huge_integer_in_a_drive_setting_is_refused_by_its_key_path(kind, key):
    """The drives validate their own settings (drivers/ cannot use the schema's checks)."""
    from cfstream.streamer.loop.axes import open_drives

    settings = ("kind: plant, accel_limit: " + HUGE if kind == "plant" else
                "kind: can, interface: virtual, channel: huge, node_id: 5, "
                "scale: {counts_per_metre: 1000}, heartbeat_period: " + HUGE)
    drive = "{" + settings + "}"
    config = config_with(f"drive: {drive}", "drive: {kind: plant, accel_limit: 0.678}")
    with pytest.raises(ConfigError) as info, open_drives(config):
        pass
    assert info.value.key == f"axes.trolley.drive.{key}"
    assert "an integer of 401 digits" in str(info.value)


def test_a_huge_integer_in_the_journal_is_no_position():
    from cfstream.streamer.daemon.journal import replay

    state = replay([{"event": "done", "job": "1", "positions": {"trolley": int(HUGE)}}])
    assert state.positions == {}


@pytest.mark.parametrize(
    ("line", "replacing", "key"),
    [
        (f"period: {HUGE}", "period: 0.035", "period"),
        (f"v_max: {HUGE}", "v_max: 0.339", "axes.trolley.limits.v_max"),
        (f"modes: [1.45, {HUGE}]", "modes: [1.45, 2.61]", "axes.trolley.modes[1]"),
        (f"period: 0.035\nrealtime: {{cpu_affinity: [{HUGE}]}}", "period: 0.035",
         "realtime.cpu_affinity[0]"),
    ],
)
def test_a_huge_integer_in_a_config_is_refused_by_its_key_path(line, replacing, key):
    error = refusal(lambda: config_with(line, replacing))
    assert error.key == key and "must be finite, got an integer of 401 digits" in str(error)


def test_a_whole_number_key_is_bounded_even_without_a_limit_of_its_own():
    # the watchdog's window would overflow the C size of its deque when the loop starts
    error = refusal(lambda: config_with("period: 0.035\nwatchdog: {missed_window: 1" + "0" * 20
                                        + "}"))
    assert error.key == "watchdog.missed_window" and "must be <= 2147483647" in str(error)


def test_an_integer_too_long_to_convert_is_a_parse_error_with_its_line(config):
    text = f"axis: trolley\ndistance: 1{'0' * MAX_INT_DIGITS}\n"
    error = refusal(lambda: parse_job_text(text, config, "job.yaml"))
    assert error.key == "job.yaml"
    assert f"integer of {MAX_INT_DIGITS + 1} digits is too long" in str(error)
    assert "line 2, column 11" in str(error)


def test_cli_refuses_a_huge_distance_in_one_line(tmp_path, repo_root, capsys):
    job = tmp_path / "big.yaml"
    job.write_text(f"axis: trolley\ndistance: {HUGE}\n")
    code = main(["plan", "--config", str(repo_root / "config.yaml"), str(job)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().splitlines() == [f"cfstream plan: distance: must be finite, got an "
                                        f"integer of 401 digits ({job})"]


# -- YAML 1.2 core schema ---------------------------------------------------------------------

@pytest.mark.parametrize(
    ("scalar", "value"),
    [
        ("1:30", "1:30"), ("-1:30", "-1:30"), ("0x2", "0x2"), ("0b11", "0b11"), ("0o7", "0o7"),
        ("1_0", "1_0"), ("1_0.5", "1_0.5"), ("yes", "yes"), ("No", "No"), ("on", "on"),
        ("OFF", "OFF"), ("y", "y"), ("tRue", "tRue"), ("2002-12-14", "2002-12-14"),
        ("=", "="), (".nAn", ".nAn"),
        ("010", 10), ("+7", 7), ("-0", 0), ("12", 12),
        ("1.5", 1.5), ("-.5", -0.5), ("1.", 1.0), ("1e-3", 0.001), ("2E+2", 200.0),
        ("+.inf", float("inf")), ("-.INF", float("-inf")),
        ("true", True), ("True", True), ("TRUE", True), ("false", False), ("FALSE", False),
        ("~", None), ("null", None), ("NULL", None), ("", None),
    ],
)
def test_plain_scalars_follow_the_yaml_1_2_core_schema(scalar, value):
    parsed = parse_yaml(f"k: {scalar}\n", "s")["k"]
    assert parsed == value and type(parsed) is type(value)


def test_nan_is_still_a_float():
    assert parse_yaml("k: .NaN\n", "s")["k"] != parse_yaml("k: .NaN\n", "s")["k"]


def test_the_loader_stays_a_safe_loader():
    """Replacing the resolvers and constructors kept the unsafe tags out, and left
    PyYAML's own SafeLoader as it was."""
    error = refusal(lambda: parse_yaml('k: !!python/object/apply:os.system ["true"]\n', "s"))
    assert "could not determine a constructor" in str(error)
    assert yaml.safe_load("k: 0x2\n") == {"k": 2}


@pytest.mark.parametrize("tagged", ["!!int 0x10", "!!int 1:30", "!!float 1_0", "!!bool yes"])
def test_a_tagged_scalar_must_have_the_core_form_too(tagged):
    error = refusal(lambda: parse_yaml(f"k: {tagged}\n", "s.yaml"))
    assert "is not a YAML 1.2" in str(error) and "line 1" in str(error)


@pytest.mark.parametrize("scalar", ["1:30", "0x2", "0b11", "0o7", "1_0"])
def test_a_yaml_1_1_number_is_refused_by_the_number_check(config, scalar):
    error = refusal(lambda: parse_job_text(f"axis: trolley\ndistance: {scalar}\n", config, "j"))
    assert error.key == "distance" and f"must be a number, got text '{scalar}'" in str(error)


def test_a_yaml_1_1_boolean_is_refused_by_the_flag_check():
    error = refusal(lambda: config_with("period: 0.035\nrealtime: {sched_fifo: yes}"))
    assert error.key == "realtime.sched_fifo" and "got text 'yes'" in str(error)


# -- only regular files -----------------------------------------------------------------------

@contextlib.contextmanager
def releasing_readers(fifo, opener=os.open):
    """While inside, any reader blocked on ``fifo`` is soon released with an end of file (a
    writer opens and closes it), so a test of a reader that blocks fails instead of hanging."""
    stop = threading.Event()

    def release():
        while not stop.wait(0.02):
            try:
                os.close(opener(fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError as exc:
                if exc.errno != errno.ENXIO:  # ENXIO: no reader yet
                    return

    thread = threading.Thread(target=release, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


@pytest.fixture()
def fifo(tmp_path):
    path = tmp_path / "fifo.yaml"
    os.mkfifo(path)
    with releasing_readers(path):
        yield path


def test_a_fifo_is_refused_before_it_is_opened(fifo, monkeypatch):
    opened = []
    real_open = os.open
    monkeypatch.setattr(os, "open", lambda path, *a, **k: opened.append(path) or
                        real_open(path, *a, **k))
    error = refusal(lambda: read_text(fifo, "job"))
    assert not opened
    assert error.key == str(fifo) and error.reason == "job is a FIFO, not a regular file"


def test_a_fifo_swapped_in_after_the_check_is_refused_without_blocking(tmp_path, monkeypatch):
    fifo = tmp_path / "fifo.yaml"  # no writer ever comes: a blocking open would never return
    os.mkfifo(fifo)
    regular = os.stat(__file__)
    real_stat = os.stat
    monkeypatch.setattr(os, "stat", lambda path, *a, **k: regular if str(path) == str(fifo)
                        else real_stat(path, *a, **k))
    errors = []
    reader = threading.Thread(target=lambda: errors.append(
        refusal(lambda: read_text(fifo, "config"))), daemon=True)
    reader.start()
    reader.join(5.0)
    blocked = reader.is_alive()
    if blocked:  # let the stuck reader go before failing
        with releasing_readers(fifo):
            reader.join(5.0)
    assert not blocked, "read_text blocked opening a FIFO"
    assert errors[0].reason == "config is a FIFO, not a regular file"


@pytest.mark.parametrize("what", ["config", "job"])
def test_cli_refuses_a_fifo_in_one_line(fifo, repo_root, capsys, what):
    files = {"config": str(repo_root / "config.yaml"),
             "job": str(repo_root / "examples" / "jobs" / "trolley-4m.yaml"), what: str(fifo)}
    code = main(["plan", "--config", files["config"], files["job"]])
    err = capsys.readouterr().err
    assert code == 2
    assert err.strip().splitlines() == [f"cfstream plan: {fifo}: {what} is a FIFO, not a "
                                        f"regular file"]


def test_a_directory_is_refused_as_such(tmp_path):
    error = refusal(lambda: read_text(tmp_path, "job"))
    assert error.reason == "job is a directory, not a regular file"


def test_a_symlink_is_followed_unless_told_not_to(tmp_path):
    target = tmp_path / "real.yaml"
    target.write_text("axis: trolley\n")
    link = tmp_path / "link.yaml"
    link.symlink_to(target)
    assert read_text(link, "config") == "axis: trolley\n"
    error = refusal(lambda: read_text(link, "job", follow_symlinks=False))
    assert error.key == str(link) and error.reason == "job is a symbolic link, not a regular file"


def test_a_symlink_swapped_in_after_the_check_is_refused_at_the_open(tmp_path, monkeypatch):
    """The check sees a regular file (os.stat patched: the swap comes right after it);
    O_NOFOLLOW still refuses the link at the open, and its target is never read."""
    secret = tmp_path / "secret"
    secret.write_text("not for the spool\n")
    link = tmp_path / "job.yaml"
    link.symlink_to(secret)
    regular = os.stat(__file__)
    real_stat = os.stat
    monkeypatch.setattr(os, "stat", lambda path, *a, **k: regular if str(path) == str(link)
                        else real_stat(path, *a, **k))
    error = refusal(lambda: read_text(link, "job", follow_symlinks=False))
    assert error.reason == "job is a symbolic link, not a regular file"


# -- default job names ------------------------------------------------------------------------

@pytest.mark.parametrize(
    ("file_name", "name"),
    [
        ("trolley-4m.yaml", "trolley-4m"),
        ("my job!.yaml", "my-job-"),
        (".hidden.yaml", "hidden"),
        ("__x.y z.yml", "x.y-z"),
        ("ü-bahn.yaml", "bahn"),
        ("a" * 100 + ".yaml", "a" * 64),
        ("!!!.yaml", "job"),
    ],
)
def test_the_default_name_is_a_valid_one_made_from_the_stem(tmp_path, config, file_name, name):
    path = tmp_path / file_name
    path.write_text("axis: trolley\ndistance: 1\n")
    assert load_job(path, config).name == name


def test_a_job_from_no_file_is_called_job(config):
    assert parse_job_text("axis: trolley\ndistance: 1\n", config, "<submitted>").name == "job"


def test_an_explicit_bad_name_is_still_refused(tmp_path, config):
    path = tmp_path / "fine.yaml"
    path.write_text("name: my job!\naxis: trolley\ndistance: 1\n")
    error = refusal(lambda: load_job(path, config))
    assert error.key == "name" and "letters" in str(error)


def test_run_requires_its_job_in_the_usage_and_in_one_line(capsys):
    assert main(["run", "--help"]) == 0
    usage = capsys.readouterr().out
    assert " JOB.yaml\n" in usage and "[JOB.yaml]" not in usage  # required, not optional
    assert "without a job" not in usage
    code = main(["run", "--speed", "fast"])
    assert code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "cfstream run: the following arguments are required: JOB.yaml"]


@pytest.mark.parametrize(("text", "words"), [
    ("moves: []\n", "moves: must be a non-empty list, got an empty list"),
    ("axis: trolley\ndistance: [1]\n", "distance: must be a number, got a list"),
    ("axis: trolley\ndistance: {}\n", "distance: must be a number, got an empty mapping"),
])
def test_an_empty_collection_is_called_empty(config, text, words):
    assert words in str(refusal(lambda: parse_job_text(text, config, "job.yaml")))


def test_nesting_is_bounded_before_the_quadratic_scanner_runs():
    # Found by the fuzzer: a 6 KB job of 3000 nested lists took PyYAML 14 s to refuse (its
    # scanner slows with the square of the flow depth); now counted and refused first.
    with pytest.raises(ConfigError) as info:
        parse_yaml("axis: trolley\ndistance: " + "[" * 3000 + "]" * 3000 + "\n", "job.yaml")
    assert str(info.value) == "job.yaml: nested too deeply (more than 64 levels, at line 2)"
    assert parse_yaml("a: " + "[" * 64 + "]" * 64, "j")["a"] is not None
    with pytest.raises(ConfigError):
        parse_yaml("a: " + "[" * 65 + "]" * 65, "j")
    assert parse_yaml("name: '" + "[" * 100 + "'\n", "j") == {"name": "[" * 100}  # quoted


def test_a_key_that_does_not_print_is_shown_escaped_in_one_line(config):
    # Found by the fuzzer: a key holding a form feed split the one-line refusal in two; an
    # escape sequence would have written to the terminal.
    with pytest.raises(ConfigError) as info:
        parse_job_text("axis: trolley\ndistance: 1\n\"\\e[2J\\fx\": 1\n", config, "job.yaml")
    assert str(info.value).startswith("'\\x1b[2J\\x0cx': unknown key")
    assert str(info.value).isprintable()
