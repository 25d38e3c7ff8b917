"""The command line's frame: the verb table, --version, no verb, and what a verb imports."""

from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import cfstream
import cfstream.streamer.cli
from cfstream.streamer.cli.main import VERBS, main

ROOT = Path(__file__).resolve().parents[3]
JOB = ROOT / "examples" / "jobs" / "trolley-4m.yaml"
#: The CLI's modules that are not verbs.
SUPPORT = {"main", "args", "progress", "stepwise"}
#: What a client verb has no use for: the math, the drives' buses, the validator, plotting.
HEAVY = {"numpy", "scipy", "pydantic", "can", "canopen", "yaml", "matplotlib"}


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_the_verb_table_is_each_verb_modules_first_docstring_line():
    modules = {info.name for info in pkgutil.iter_modules(cfstream.streamer.cli.__path__)}
    assert set(VERBS) == modules - SUPPORT  # a new verb module is listed, a listed one exists
    for verb, summary in VERBS.items():
        doc = importlib.import_module(f"cfstream.streamer.cli.{verb}").__doc__
        assert doc.strip().splitlines()[0] == summary, verb


def test_version_prints_the_package_version(capsys):
    code, out, err = run(capsys, "--version")
    assert (code, out, err) == (0, f"cfstream {cfstream.__version__}\n", "")


def test_no_verb_prints_the_usage_and_every_verb_on_stderr_and_exits_2(capsys):
    code, out, err = run(capsys)
    assert code == 2 and out == ""
    assert err.startswith("usage: cfstream [-h] [--version] COMMAND ...")
    for verb, summary in VERBS.items():
        assert f"\n  {verb} " in err and summary.split()[0] in err
    assert "required" not in err  # argparse's "the following arguments are required"


def test_help_lists_the_verbs_on_stdout(capsys):
    code, out, err = run(capsys, "--help")
    assert code == 0 and err == "" and "commands:" in out and "\n  resume " in out


def test_an_unknown_verb_is_one_line_and_exit_2(capsys):
    code, out, err = run(capsys, "bogus")
    assert (code, out) == (2, "")
    assert len(err.splitlines()) == 1 and "invalid choice: 'bogus'" in err


def modules_after(tmp_path: Path, *argv: str) -> tuple[int, set[str]]:
    """The exit code of ``cfstream argv`` run in a fresh interpreter, and every module it had
    imported by then."""
    script = ("import json, sys\n"
              "from cfstream.streamer.cli.main import main\n"
              "code = main(sys.argv[1:])\n"
              "print(json.dumps([code, sorted(sys.modules)]))\n")
    done = subprocess.run([sys.executable, "-c", script, *argv], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60, check=True)
    code, modules = json.loads(done.stdout.splitlines()[-1])
    return code, set(modules)


@pytest.mark.parametrize("argv", [
    ("status",), ("status", "--json"), ("submit", str(JOB)), ("cancel",), ("cancel", "7"),
    ("stop",), ("resume",),
])
def test_a_client_verb_imports_only_what_it_uses(tmp_path, argv):
    """No daemon listens on the empty state directory: the verb gets as far as connecting
    (exit 1, "cannot reach the daemon") with none of the heavy libraries loaded."""
    code, modules = modules_after(tmp_path, *argv, "--state-dir", str(tmp_path))
    assert code == 1
    assert {name.partition(".")[0] for name in modules} & HEAVY == set()
    verbs = {name for name in modules if name.startswith("cfstream.streamer.cli.")}
    assert verbs == {"cfstream.streamer.cli.main",
                     f"cfstream.streamer.cli.{argv[0]}"}


@pytest.mark.parametrize("argv", [("--version",), ("--help",), ()])
def test_the_verb_list_imports_no_verb(tmp_path, argv):
    _, modules = modules_after(tmp_path, *argv)
    assert {name for name in modules if name.startswith("cfstream.streamer.cli.")} == {
        "cfstream.streamer.cli.main"}
    assert {name.partition(".")[0] for name in modules} & HEAVY == set()


def test_a_verbs_help_configures_that_verb_only(tmp_path):
    code, modules = modules_after(tmp_path, "plan", "--help")
    assert code == 0 and "cfstream.streamer.cli.plan" in modules
    assert not {f"cfstream.streamer.cli.{verb}" for verb in VERBS if verb != "plan"} & modules
