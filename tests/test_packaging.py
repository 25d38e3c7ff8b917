"""The plain install (``pip install .``, not editable) as .ci/check-install checks it: the
cfstream namespace alone, every module installed and importable from outside the repository,
its version as the metadata says, py.typed and the EDS files there; and each way an install
can be wrong is reported."""

import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

CI = Path(__file__).resolve().parents[1] / ".ci"

pytestmark = pytest.mark.slow  # a build and a fresh interpreter importing every module


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A plain install of the working tree, built once for the module."""
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, str(CI / "plain_install.py"), str(target)], check=True)
    return target


def check_install(site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(CI / "check-install"), str(site)],
                          capture_output=True, text=True)


def test_a_plain_install_is_cfstream_alone_complete_and_importable(site: Path) -> None:
    checked = check_install(site)
    assert checked.returncode == 0, checked.stdout + checked.stderr
    assert "provides cfstream alone, complete and importable" in checked.stdout
    assert (site / "cfstream" / "py.typed").is_file()
    assert not (site / "profiles").exists()


def _generic_package(site: Path) -> None:
    (site / "profiles").mkdir()
    (site / "profiles" / "__init__.py").write_text("")


def _module_failing_import(site: Path) -> None:
    (site / "cfstream" / "streamer" / "logs.py").write_text("raise ImportError('probe')\n")


def _entry_point_to_nothing(site: Path) -> None:
    (entry_points,) = site.glob("cfstream-*.dist-info/entry_points.txt")
    entry_points.write_text(entry_points.read_text().replace(
        "[cfstream.drivers]\n", "[cfstream.drivers]\nghost = cfstream.drivers.ghost:Ghost\n"))


def _version_unlike_the_metadata(site: Path) -> None:
    init = site / "cfstream" / "__init__.py"
    init.write_text(init.read_text().replace("__version__ = ", "__version__ = '0.0.0' or ", 1))


@pytest.mark.parametrize(("doctor", "reported"), [
    (_generic_package, ["a top-level 'profiles' besides cfstream", "import profiles works"]),
    (lambda site: (site / "cfstream" / "py.typed").unlink(),
     ["cfstream/py.typed is not installed"]),
    (lambda site: (site / "cfstream" / "drivers" / "cia402_drive.eds").unlink(),
     ["cfstream/drivers/cia402_drive.eds is not installed"]),
    (lambda site: shutil.rmtree(site / "cfstream" / "sim" / "paper"),
     ["cfstream/sim/paper/report.py is not installed", "cfstream/sim/paper/__init__.py"]),
    (lambda site: (site / "cfstream" / "streamer" / "ghost.py").write_text(""),
     ["cfstream/streamer/ghost.py is installed but not in the repository"]),
    (_module_failing_import, ["import cfstream.streamer.logs fails: ImportError('probe')"]),
    (_entry_point_to_nothing, ["entry point cfstream.drivers: ghost = cfstream.drivers.ghost:"
                               "Ghost does not load: ModuleNotFoundError"]),
    (_version_unlike_the_metadata, ["cfstream.__version__ is 0.0.0, the metadata's",
                                    "python -m cfstream --version printed 'cfstream 0.0.0'"]),
], ids=["generic-top-level", "no-py.typed", "no-eds", "missing-subpackage", "stale-module",
        "import-error", "entry-point", "version"])
def test_a_wrong_install_is_reported(site: Path, tmp_path: Path,
                                     doctor: Callable[[Path], None],
                                     reported: list[str]) -> None:
    wrong = tmp_path / "site"
    shutil.copytree(site, wrong)
    doctor(wrong)
    checked = check_install(wrong)
    assert checked.returncode == 1, checked.stdout + checked.stderr
    for words in reported:
        assert words in checked.stdout, checked.stdout
