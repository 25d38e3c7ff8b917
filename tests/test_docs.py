"""The docs' shell commands run and print what the docs show; their links lead somewhere.

Every command in a fenced ``sh`` block of README.md and docs/*.md is run here, block by
block, each block in a fresh copy of the repository (so a block may write files and start a
daemon in it, but cannot lean on another block) with this interpreter's venv first on PATH
and as ``.venv``. A command must exit 0, or the code its ``# exits N`` comment gives; a
command ending in ``&`` runs in the background (the block's whole process group is ended
afterwards). When a ``text`` block follows an ``sh`` block directly, its lines must appear in
the block's output (stdout and stderr) in that order, numbers equal to the last digit shown,
except the figures of lines that start with a label in VOLATILE (timing of this machine) and
a real-time run's measured duration (at least its planned one: the last cycle wakes up as
late as the machine lets it, milliseconds under load). A real-time run that missed cycles (a
busy machine: the drive held a setpoint through them) ends with other figures than the docs
show; then only the words of its lines are compared.

A ``pycon`` block (the Python API's example) runs as a doctest in a fresh copy too.

Commands that cannot run here are listed in NOT_RUN with the reason; a listed one that the
docs no longer show fails, and so does one that looks like it cannot run (UNRUNNABLE_WORDS)
but is not listed. Commands are split at `` && `` first, so an install step can be listed
while the move after it runs.
"""

from __future__ import annotations

import doctest
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))
VENV = Path(sys.prefix)

#: Commands (or parts of one between ``&&``) shown in the docs but not run, and why.
NOT_RUN: dict[str, str] = {
    "python3 -m venv .venv": "the install: .ci/run runs it on a fresh machine (and this test runs "
                             "in the venv it made)",
    ".venv/bin/pip install -e '.[test,plot]'": "the install: .ci/run runs it",
    ".venv/bin/python -m pytest": "the test suite itself: .ci/run runs it",
    "sudo ip link add dev vcan0 type vcan": "needs root and a kernel with vcan; tests/vcan/run "
                                            "runs the SocketCAN path (in a VM where needed)",
    "sudo ip link set up vcan0": "needs root and vcan, as above",
    "cfstream emulate --config examples/config-vcan.yaml": "needs vcan0, as above; runs until "
                                                           "Ctrl-C",
    "cfstream run examples/jobs/trolley-4m.yaml --config examples/config-vcan.yaml --log-can "
    "bus.log": "needs vcan0 and the emulator above",
    "python3 -m venv /opt/cfstream/.venv": "a system install under /opt (root)",
    "/opt/cfstream/.venv/bin/pip install /path/to/cfstream": "a system install under /opt",
    "install -D -m 0644 deploy/config.yaml /etc/cfstream/config.yaml": "writes /etc (root)",
    "install -D -m 0644 deploy/cfstream.sysusers /usr/lib/sysusers.d/cfstream.conf":
        "writes /usr/lib (root)",
    "systemd-sysusers": "creates a system user (root)",
    "install -D -m 0644 deploy/cfstream.service /etc/systemd/system/cfstream.service":
        "writes /etc (root)",
    "systemctl daemon-reload": "needs systemd as init and root",
    "systemctl enable --now cfstream": "needs systemd as init and root",
    "usermod -aG cfstream alice": "changes a system user (root)",
    "install -d -m 0750 -o cfstream-opcua -g cfstream-opcua /etc/cfstream/opcua":
        "writes /etc (root)",
    "install -D -m 0644 deploy/cfstream-opcua.service "
    "/etc/systemd/system/cfstream-opcua.service": "writes /etc (root)",
    "systemctl enable --now cfstream-opcua": "needs systemd as init and root",
    "install -D -m 0644 deploy/cfstream-metrics.service "
    "/etc/systemd/system/cfstream-metrics.service": "writes /etc (root)",
    "systemctl enable --now cfstream-metrics": "needs systemd as init and root",
    ".venv/bin/python bench/bench_scheduler.py --seconds 30 --rounds 3":
        "a benchmark, not a test: minutes of wall-clock, figures of this machine",
    ".venv/bin/python bench/bench_profiles.py": "a benchmark, not a test (minutes)",
    ".venv/bin/python bench/stop_shaped.py": "a benchmark, not a test (minutes, real-time "
                                              "runs included)",
    ".venv/bin/python bench/kill_invariant.py --cycles 500 --seed 2027":
        "a benchmark, not a test: 500 kill cycles, about half an hour",
    ".venv/bin/python -m pytest tests/streamer/daemon/test_no_move_without_request.py "
    "tests/streamer/daemon/test_disk.py": "tests: the suite runs them",
    "/opt/cfstream/.venv/bin/cfstream hmi --set-password /etc/cfstream/hmi.password":
        "writes /etc (root), into a system install under /opt",
    "install -D -m 0644 deploy/cfstream-hmi.service /etc/systemd/system/cfstream-hmi.service":
        "writes /etc (root)",
    "systemctl enable --now cfstream-hmi": "needs systemd as init and root",
    ".venv/bin/python bench/hmi_load.py --rounds 6 --pages 5 --rates 20,10":
        "a benchmark, not a test: minutes of real-time moves, figures of this machine",
    "apt-get install chromium firefox-esr": "installs system packages (root); .ci/run does",
    ".venv/bin/python -m pytest tests/streamer/hmi/test_browser.py": "tests: the suite runs them",
    ".venv/bin/python -m pytest tests/streamer/hmi/test_browser.py -k firefox":
        "tests: the suite runs them",
}
#: First words of commands that cannot run in a test; such a command must be in NOT_RUN.
UNRUNNABLE_WORDS = ("sudo", "systemctl", "journalctl", "systemd-sysusers", "install", "usermod",
                    "pip", "apt", "apt-get", "modprobe", "ip")
#: Output lines starting with these show figures of the machine they ran on: only their words
#: are compared.
VOLATILE = ("lateness", "missed cycles")
#: A real-time run's duration line: its first figure is measured on this machine's clock.
REALTIME_DURATION = re.compile(r"^\s*duration\s.*\(planned .*, realtime\)\s*$")
#: A summary line saying how many cycles a run missed.
MISSED = re.compile(r"^\s*missed cycles\s+(\d+) of", re.M)
#: Seconds a block may take (the longest runs a 15 s move in real time).
BLOCK_TIMEOUT = 240
#: Blocks run at once: most wait on a clock or a daemon; more would load the real-time runs.
WORKERS = 2

FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)
EXITS = re.compile(r"\s+#\s*exits\s+(\d+)\s*$")
COMMENT = re.compile(r"\s+#.*$")
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


@dataclass(frozen=True)
class Command:
    text: str  # as shown, comments removed
    parts: tuple[str, ...]  # the ``&&`` parts that run here
    exit_code: int
    background: bool


@dataclass(frozen=True)
class Block:
    doc: str
    line: int
    commands: tuple[Command, ...]
    output: str | None = field(default=None)

    @property
    def id(self) -> str:
        return f"{self.doc}:{self.line}"

    @property
    def runnable(self) -> tuple[Command, ...]:
        return tuple(c for c in self.commands if c.parts)


def _commands(body: str) -> list[tuple[str, int]]:
    """The block's commands (continuation lines joined, comment lines dropped), each with the
    exit code its ``# exits N`` comment asks for (default 0)."""
    joined, pending = [], ""
    for raw in body.splitlines():
        line = pending + raw.strip()
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        pending = ""
        if line and not line.startswith("#"):
            joined.append(line)
    found = []
    for line in joined:
        wanted = EXITS.search(line)
        found.append((COMMENT.sub("", line).strip(), int(wanted.group(1)) if wanted else 0))
    return found


def _parse(doc: Path) -> list[Block]:
    text = doc.read_text()
    fences = list(FENCE.finditer(text))
    blocks = []
    for i, fence in enumerate(fences):
        if fence.group(1) != "sh":
            continue
        output = None
        after = fences[i + 1] if i + 1 < len(fences) else None
        if (after is not None and after.group(1) == "text"
                and not text[fence.end():after.start()].strip()):
            output = after.group(2)
        commands = []
        for shown, code in _commands(fence.group(2)):
            background = shown.endswith("&") and not shown.endswith("&&")
            parts = tuple(p.strip() for p in shown.rstrip("&").split(" && "))
            commands.append(Command(shown, tuple(p for p in parts if p not in NOT_RUN), code,
                                    background))
        blocks.append(Block(str(doc.relative_to(ROOT)), text.count("\n", 0, fence.start()) + 1,
                            tuple(commands), output))
    return blocks


BLOCKS = [block for doc in DOCS for block in _parse(doc)]
#: (doc, line, text) of every ``pycon`` block.
PYCON = [(str(doc.relative_to(ROOT)), doc.read_text().count("\n", 0, m.start()) + 1,
          m.group(2)) for doc in DOCS for m in FENCE.finditer(doc.read_text())
         if m.group(1) == "pycon"]


def _all_parts() -> list[str]:
    return [p.strip() for b in BLOCKS for c in b.commands
            for p in c.text.rstrip("&").split(" && ")]


def _script(block: Block) -> str:
    """The block as one bash script that stops at the first command exiting otherwise than
    the docs say, naming it."""
    lines = ["set -u"]
    for n, command in enumerate(block.runnable, 1):
        run = " && ".join(command.parts)
        if command.background:
            lines.append(f"{run} &")
            continue
        lines.append(run)
        lines.append(f'rc=$?; if [ "$rc" != {command.exit_code} ]; then echo "@@ command {n} '
                     f'exited $rc, the docs say {command.exit_code}" >&2; exit 99; fi')
    return "\n".join(lines) + "\n"


def _copy_repository(where: Path) -> Path:
    """The repository's files (no caches, no venv) under ``where``, with this venv as .venv."""
    copy = where / "repo"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(
        ".git", ".venv", "__pycache__", "*.egg-info", ".*_cache", "build", "dist"))
    (copy / ".venv").symlink_to(VENV, target_is_directory=True)
    return copy


def _end_group(pgid: int) -> None:
    """End what the block left running (its daemon, say): SIGTERM, then SIGKILL after 10 s."""
    for sig, grace in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline:
            try:
                os.killpg(pgid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def run_block(block: Block, where: Path) -> tuple[int, str]:
    """Run the block in a fresh copy of the repository: (bash's exit code, output)."""
    cwd = _copy_repository(where)
    env = {**os.environ, "PATH": f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}"}
    env.pop("STATE_DIRECTORY", None)
    proc = subprocess.Popen(["bash", "-c", _script(block)], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=BLOCK_TIMEOUT)
    except subprocess.TimeoutExpired:
        _end_group(proc.pid)
        output, _ = proc.communicate()
        return -1, f"{output}\n@@ timed out after {BLOCK_TIMEOUT} s"
    finally:
        _end_group(proc.pid)
    return proc.returncode, output


def _words_and_numbers(line: str) -> tuple[str, list[str]]:
    words = " ".join(NUMBER.sub("#", line).split())
    return words, NUMBER.findall(line)


def _same_number(shown: str, actual: str) -> bool:
    """Equal to the last digit shown (rounding may differ by one unit there)."""
    a, b = float(shown), float(actual)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    mantissa = re.split(r"[eE]", shown)[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    unit = 10.0 ** -decimals if decimals else 0.0
    return abs(a - b) <= max(unit, 1e-9 * abs(a)) + 1e-15


def _matches(shown: str, actual: str, *, words_only: bool) -> bool:
    shown_words, shown_numbers = _words_and_numbers(shown)
    actual_words, actual_numbers = _words_and_numbers(actual)
    if shown_words != actual_words:
        return False
    if words_only or shown.strip().startswith(VOLATILE):
        return True
    if REALTIME_DURATION.match(shown):  # measured, then planned
        return (float(actual_numbers[0]) >= float(actual_numbers[1])
                and _same_number(shown_numbers[1], actual_numbers[1]))
    return all(_same_number(s, a) for s, a in zip(shown_numbers, actual_numbers, strict=True))


def missing_lines(shown: str, output: str) -> list[str]:
    """The shown lines not found in ``output`` in order (blank lines and ``...`` skipped);
    only their words when a run in ``output`` missed cycles."""
    actual = output.splitlines()
    busy = any(int(n) for n in MISSED.findall(output))
    at, missing = 0, []
    for line in shown.splitlines():
        if not line.strip() or line.strip() == "...":
            continue
        found = next((i for i in range(at, len(actual))
                      if _matches(line, actual[i], words_only=busy)), None)
        if found is None:
            missing.append(line)
        else:
            at = found + 1
    return missing


@pytest.fixture(scope="module")
def block_results(request: pytest.FixtureRequest,
                  tmp_path_factory: pytest.TempPathFactory) -> dict[str, Future]:
    """Every selected block run at once, a few at a time: most of their time is spent
    waiting on the clock (real-time moves) or on the daemon."""
    selected = {item.callspec.params["block"].id for item in request.session.items
                if getattr(item, "originalname", "") == "test_doc_commands"}
    with ThreadPoolExecutor(WORKERS) as pool:
        yield {b.id: pool.submit(run_block, b, tmp_path_factory.mktemp("docs"))
               for b in BLOCKS if b.id in selected and b.runnable}


@pytest.mark.parametrize("block", BLOCKS, ids=lambda b: b.id)
def test_doc_commands(block: Block, block_results: dict[str, Future]) -> None:
    if not block.runnable:
        assert all(not c.parts for c in block.commands)
        return  # every command in it is in NOT_RUN, checked below
    rc, output = block_results[block.id].result()
    assert rc == 0, f"{block.id}: the block failed:\n{_script(block)}\n--- output:\n{output}"
    if block.output is not None:
        missing = missing_lines(block.output, output)
        assert not missing, (f"{block.id}: the output shown differs; not found (in order):\n"
                             + "\n".join(missing) + f"\n--- actual output:\n{output}")


@pytest.mark.parametrize(("doc", "line", "text"), PYCON, ids=[f"{d}:{n}" for d, n, _ in PYCON])
def test_doc_python_examples(doc: str, line: int, text: str, tmp_path: Path,
                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(_copy_repository(tmp_path))
    test = doctest.DocTestParser().get_doctest(text, {}, f"{doc}:{line}", doc, line)
    report: list[str] = []
    result = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS).run(test, out=report.append)
    assert result.attempted >= 2
    assert result.failed == 0, "".join(report)


def test_every_not_run_command_is_still_shown() -> None:
    shown = set(_all_parts())
    stale = [command for command in NOT_RUN if command not in shown]
    assert not stale, f"in NOT_RUN but no longer in the docs: {stale}"


def test_no_unlisted_command_that_cannot_run() -> None:
    unlisted = [part for part in _all_parts()
                if part.split()[0] in UNRUNNABLE_WORDS and part not in NOT_RUN]
    assert not unlisted, f"cannot run here, list them in NOT_RUN with the reason: {unlisted}"


def test_readme_two_commands_are_cis() -> None:
    """README's install-and-demo and test commands, and .ci/run doing the same."""
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    install = ("python3 -m venv .venv && .venv/bin/pip install -e '.[test,plot]' && "
               ".venv/bin/cfstream run examples/jobs/trolley-4m.yaml")
    assert f"```sh\n{install}\n```" in readme
    assert "```sh\n.venv/bin/python -m pytest\n```" in readme
    assert "python3 -m venv .venv\n" in ci
    assert ".venv/bin/pip install --quiet -e '.[test,plot]'\n" in ci
    assert "\n.venv/bin/python -m pytest\n" in ci


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def _anchors(doc: Path) -> set[str]:
    text = FENCE.sub("", doc.read_text())
    return {_slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", text, re.M)}


@pytest.mark.parametrize("doc", DOCS, ids=lambda d: str(d.relative_to(ROOT)))
def test_relative_links_lead_somewhere(doc: Path) -> None:
    broken = []
    for target in LINK.findall(FENCE.sub("", doc.read_text())):
        if re.match(r"[a-z]+:", target):
            continue  # https:, mailto:
        path, _, anchor = target.partition("#")
        resolved = (doc.parent / path).resolve() if path else doc
        if not resolved.exists():
            broken.append(f"{target}: no such file")
        elif anchor and resolved.suffix == ".md" and anchor not in _anchors(resolved):
            broken.append(f"{target}: no heading #{anchor}")
    assert not broken, f"{doc.name}: " + "; ".join(broken)


def test_docs_show_commands() -> None:
    """The parser finds the docs' commands (a broken fence pattern would pass everything)."""
    assert len(BLOCKS) >= 20
    assert PYCON and all(">>> import cfstream" in text for _, _, text in PYCON)
    assert any("cfstream run examples/jobs/my-crane-out.yaml" in c.text
               for b in BLOCKS for c in b.commands)
