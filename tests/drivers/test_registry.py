"""Drives by kind: the built-ins, and third-party drives from the ``cfstream.drivers`` entry
point group, each loaded only when a config asks for it.

A third-party distribution is faked as an installed one would look on sys.path: a module and
a ``*.dist-info`` directory whose entry_points.txt registers it."""

from __future__ import annotations

import json
import logging
import sys
import textwrap
from importlib.metadata import entry_points
from pathlib import Path

import pytest
import yaml

from cfstream.drivers.plant import PlantDrive
from cfstream.drivers.registry import DRIVERS, GROUP, create_drive, drive_kinds
from cfstream.errors import ConfigError
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import parse_config
from cfstream.streamer.loop.axes import open_drives

KEY = "axes.trolley.drive"

#: A whole third-party drive: a trolley that follows its setpoints exactly.
TINY_DRIVE = '''
from cfstream.drivers.base import Drive, Feedback
from cfstream.errors import ConfigError


class TinyDrive(Drive):
    kind = "tiny"

    def __init__(self, period):
        self.period, self.position, self.velocity = period, 0.0, 0.0

    @classmethod
    def from_settings(cls, settings, *, period, key):
        for name in settings:
            raise ConfigError(f"{key}.{name}", "unknown key (the tiny drive has none)")
        return cls(period)

    def _enable(self):
        pass

    def _disable(self):
        self.velocity = 0.0

    def _write(self, velocity):
        self.velocity = velocity
        self.position += velocity * self.period

    def _read(self):
        return Feedback(self.position, self.velocity)

    @property
    def fault(self):
        return None


class NotADrive:
    pass
'''


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """``install(name, entry_points, **modules)``: a distribution ``name`` on sys.path whose
    ``cfstream.drivers`` group holds ``entry_points`` ({kind: "module:attr"}), with the
    modules' sources beside it. The modules are forgotten after the test."""
    modules: list[str] = []

    def install(name: str, points: dict[str, str], **sources: str) -> None:
        root = tmp_path / name
        info = root / f"{name.replace('-', '_')}-1.0.dist-info"  # as a wheel names it
        info.mkdir(parents=True)
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
        lines = "".join(f"{kind} = {value}\n" for kind, value in points.items())
        (info / "entry_points.txt").write_text(f"[{GROUP}]\n{lines}")
        for module, source in sources.items():
            (root / f"{module}.py").write_text(textwrap.dedent(source))
            modules.append(module)
        monkeypatch.syspath_prepend(str(root))

    yield install
    for module in modules:
        sys.modules.pop(module, None)


def config_with(repo_root: Path, tmp_path: Path, kind: str) -> Path:
    """config.yaml with the trolley's drive replaced by ``{kind: kind}``, as a file."""
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["drive"] = {"kind": kind}
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


def test_the_group_lists_the_built_ins_and_they_are_not_third_party():
    listed = {p.name: p.value for p in entry_points(group=GROUP)}
    assert listed == {kind: ":".join(where) for kind, where in DRIVERS.items()}
    assert drive_kinds() == ("plant", "can")


def test_a_third_party_drive_runs_a_job_end_to_end(installed, repo_root, tmp_path, capsys):
    installed("tiny-drive", {"tiny": "tiny_drive:TinyDrive"}, tiny_drive=TINY_DRIVE)
    code = main(["run", str(repo_root / "examples" / "jobs" / "trolley-4m.yaml"), "--config",
                 str(config_with(repo_root, tmp_path, "tiny")), "--speed", "fast", "--json"])
    result = json.loads(capsys.readouterr().out)
    assert code == 0 and result["status"] == "done", result
    assert result["final_position_error"] == pytest.approx(0.0, abs=1e-9)
    assert result["axes"]["trolley"]["position"] == pytest.approx(4.0, abs=1e-9)
    assert result["max_deflection"] is None and result["residual_vibration"] is None


def test_the_config_names_the_installed_kinds(installed, repo_root):
    installed("tiny-drive", {"tiny": "tiny_drive:TinyDrive"}, tiny_drive=TINY_DRIVE)
    tree = yaml.safe_load((repo_root / "config.yaml").read_text())
    tree["axes"]["trolley"]["drive"] = {"kind": "tinny"}
    with pytest.raises(ConfigError, match="must be one of plant, can, tiny, got 'tinny'") as info:
        parse_config(tree, "test-config")
    assert info.value.key == f"{KEY}.kind"


def test_only_the_kind_asked_for_is_imported(installed, repo_root, tmp_path, capsys):
    installed("two-drives", {"tiny": "tiny_drive:TinyDrive", "heavy": "heavy_drive:Heavy"},
              tiny_drive=TINY_DRIVE, heavy_drive="raise RuntimeError('imported')\n")
    code = main(["run", str(repo_root / "examples" / "jobs" / "trolley-4m.yaml"), "--config",
                 str(config_with(repo_root, tmp_path, "tiny")), "--speed", "fast"])
    assert code == 0, capsys.readouterr().err
    assert "tiny_drive" in sys.modules and "heavy_drive" not in sys.modules


def test_a_built_in_is_not_shadowed_and_the_shadow_is_named(installed, caplog):
    installed("impostor", {"plant": "tiny_drive:TinyDrive"}, tiny_drive=TINY_DRIVE)
    with caplog.at_level(logging.WARNING, logger="cfstream.drivers.registry"):
        drive = create_drive({"kind": "plant", "accel_limit": 0.678}, period=0.035, key=KEY)
    assert type(drive) is PlantDrive
    assert ("drive entry point 'plant' (tiny_drive:TinyDrive from impostor 1.0) ignored: "
            "'plant' is a built-in drive") in caplog.text
    assert "tiny_drive" not in sys.modules


@pytest.mark.parametrize(("points", "message"), [
    ({"tiny": "missing_module:TinyDrive"},
     "drive 'tiny' (missing_module:TinyDrive from broken 1.0) cannot be loaded: "
     "ModuleNotFoundError: No module named 'missing_module'"),
    ({"tiny": "tiny_drive:Absent"}, "cannot be loaded: AttributeError"),
    ({"tiny": "tiny_drive:NotADrive"},
     "drive 'tiny' (tiny_drive:NotADrive from broken 1.0) is not a subclass of "
     "cfstream.drivers.base.Drive"),
])
def test_a_third_party_drive_that_is_no_drive_is_a_config_error(installed, points, message):
    installed("broken", points, tiny_drive=TINY_DRIVE)
    with pytest.raises(ConfigError) as info:
        create_drive({"kind": "tiny"}, period=0.035, key=KEY)
    assert info.value.key == f"{KEY}.kind"
    assert message in str(info.value)


def test_a_broken_third_party_drive_stops_cfstream_run_naming_key_and_file(
        installed, repo_root, tmp_path, capsys):
    installed("broken", {"tiny": "tiny_drive:NotADrive"}, tiny_drive=TINY_DRIVE)
    config = config_with(repo_root, tmp_path, "tiny")
    code = main(["run", str(repo_root / "examples" / "jobs" / "trolley-4m.yaml"), "--config",
                 str(config), "--speed", "fast"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"{KEY}.kind" in err and str(config) in err and "not a subclass" in err


def test_one_kind_from_two_distributions_is_refused(installed):
    installed("tiny-drive", {"tiny": "tiny_drive:TinyDrive"}, tiny_drive=TINY_DRIVE)
    installed("tiny-fork", {"tiny": "tiny_fork:TinyDrive"}, tiny_fork=TINY_DRIVE)
    with pytest.raises(ConfigError, match="registered by several distributions") as info:
        create_drive({"kind": "tiny"}, period=0.035, key=KEY)
    assert "tiny-drive 1.0" in str(info.value) and "tiny-fork 1.0" in str(info.value)


def test_an_unknown_kind_names_every_known_one(installed, crane_config):
    installed("tiny-drive", {"tiny": "tiny_drive:TinyDrive"}, tiny_drive=TINY_DRIVE)
    with pytest.raises(ConfigError, match="unknown drive 'nope'; known: plant, can, tiny"):
        create_drive({"kind": "nope"}, period=0.035, key=KEY)
    with open_drives(crane_config) as drives:  # the built-in still builds as before
        assert type(drives["trolley"]) is PlantDrive
