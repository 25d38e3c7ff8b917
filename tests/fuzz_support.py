"""Fuzzers of cfstream's outside input: hostile config and job files, command-line numbers,
crane parameters, the own crane's hoist and uncertainty. Each case runs what a user would run
(the CLI in-process, or the loader and the plan-time checks that ``run`` passes before it
enables a drive) and is judged by one rule: exit 0, or a refusal in ONE line (exit 2; 1 for a
drive's own failure; a trip, exit 3, may print warnings before its line), never an exception
escaping, never a traceback printed, never minutes or gigabytes.

Used by tests/test_fuzz_inputs.py (a short run in CI, asserting) and bench/fuzz_inputs.py
(the long run: cases, exit-code histogram, tracebacks found). The strategies are hypothesis's;
what makes a value hostile is listed in :data:`HOSTILE_NUMBERS` and :func:`hostile_values`.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import os
import re
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from hypothesis import strategies as st

from cfstream.errors import CfstreamError
from cfstream.streamer.cli.main import main
from cfstream.streamer.config import parse_config
from cfstream.streamer.jobs import parse_job
from cfstream.streamer.loop.runner import prepare
from cfstream.yamlfile import parse_yaml

ROOT = Path(__file__).resolve().parents[1]
PAPER_CONFIG = ROOT / "config.yaml"
CAN_CONFIG = ROOT / "examples/config-can-virtual.yaml"
TWO_AXIS_CONFIG = ROOT / "examples/config-two-axis.yaml"
JOBS = [ROOT / "examples/jobs/trolley-4m.yaml", ROOT / "examples/jobs/trolley-4m-bcb.yaml",
        ROOT / "examples/jobs/trolley-home.yaml"]
#: The own crane: {crane: ...} modes and a hoist range, to which an uncertainty is added.
MY_CRANE_CONFIG = ROOT / "examples/config-my-crane.yaml"
MY_CRANE_JOB = ROOT / "examples/jobs/my-crane-out.yaml"
#: What an own-crane axis and its jobs may add: an uncertainty (crane ranges, or a percentage of
#: the modes), the hoist of a move (the empty hook), a tolerance.
CRANE_UNCERTAINTY = {"cable_length": [5.4, 6.6], "payload_mass": [300.0, 700.0]}
HOIST_JOBS = [{"cable_length": 4.0, "payload_mass": 0.0},
              {"payload_mass": 800.0, "residual_tolerance": 0.01,
               "uncertainty": {"modes_percent": 10}}]
#: A case taking longer than this (s) is a finding: an input must not buy minutes of work.
SLOW = 30.0

#: Numbers that broke something once, or sit on an edge: subnormal, huge, just past a bound.
HOSTILE_NUMBERS: list[Any] = [
    0, -0.0, 5e-324, -5e-324, 1e-300, 1e-9, 1e-7, 1e300, -1e300, 1e7, 1e8, 1e20, 1e100,
    2**53 + 1, 2**63, -(2**63), 10**400, -(10**400), math.inf, -math.inf, math.nan, 1, -1, 0.5,
    1e5, 1e6, 20.0, 20.000001, 100.0, 1e-4, 9.99e-5, 1e3, 1e-3, 65.535, 127, 128, 2**31,
]
#: Command-line spellings of numbers, good and hostile (argparse's float() takes them all).
NUMBER_TEXTS = [
    "0", "-0", "5e-324", "1e-300", "1e300", "1e309", "-1e309", "nan", "inf", "-inf", "1e7",
    "1e20", "1e100", "4", "-4", "0.678", "1.45", "2.61", "1e-9", "1e5", "100000.0001", "1_0",
    " 2 ", "0x10", "", "1e", "9" * 400, "-" + "9" * 400, "0.000000000001", "3.4e38", "NaN",
    "infinity", "+1", "1e-400",
]


def numbers() -> st.SearchStrategy[Any]:
    """Any number a file could hold, weighted to the hostile ones."""
    return st.one_of(st.sampled_from(HOSTILE_NUMBERS),
                     st.floats(allow_nan=True, allow_infinity=True),
                     st.integers(min_value=-(10**320), max_value=10**320),
                     st.floats(min_value=-1e6, max_value=1e6))


def number_texts() -> st.SearchStrategy[str]:
    """A number as typed on a command line, weighted to the hostile spellings."""
    return st.one_of(st.sampled_from(NUMBER_TEXTS),
                     st.floats(allow_nan=True, allow_infinity=True).map(repr),
                     st.integers(min_value=-(10**30), max_value=10**30).map(str),
                     st.text(alphabet="0123456789.e-+_x ", max_size=12))


def hostile_values() -> st.SearchStrategy[Any]:
    """What a key could be given instead of its value: numbers, text, null, booleans,
    containers, deep nesting."""
    leaf = st.one_of(numbers(), st.none(), st.booleans(), st.text(max_size=20),
                     st.sampled_from(["1e7", "yes", "0x10", "~", ".inf", "1:30", "\udcff"]))
    nested = st.recursive(leaf, lambda inner: st.lists(inner, max_size=3)
                          | st.dictionaries(st.text(max_size=8), inner, max_size=3),
                          max_leaves=8)
    deep = st.integers(1, 3000).map(lambda n: f"{_DEEP}{n}{_DEEP}")  # made by dump()
    # deep nesting is refused first, but costs its scan (about 0.5 s): one value in ten
    return st.one_of(*[leaf] * 7, nested, nested, deep)


#: Marks a value :func:`dump` writes as that many nested flow lists (too deep to build as a
#: tree: the dumper's recursion would give out before the loader's limit is reached).
_DEEP = "__deep__"
_DEEP_VALUE = re.compile(f"'?{_DEEP}(\\d+){_DEEP}'?")


def _paths(tree: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every key path of a parsed tree (containers and leaves), down to 12 levels (a deep
    value put in by an earlier change is changed as a whole)."""
    yield prefix
    if len(prefix) >= 12:
        return
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(tree, list):
        for i, value in enumerate(tree):
            yield from _paths(value, (*prefix, i))


@st.composite
def mutated(draw: st.DrawFn, base: Any) -> Any:
    """``base`` (a parsed config or job) with 1-3 hostile changes: a value replaced, a key
    dropped, an unknown key added."""
    tree = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(tree) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        *parents, last = path
        node = tree
        for part in parents:
            node = node[part]
        action = draw(st.sampled_from(["replace", "replace", "replace", "drop", "add"]))
        if action == "replace":
            node[last] = draw(hostile_values())
        elif action == "drop" and isinstance(node, dict):
            del node[last]
        elif action == "add" and isinstance(node, dict):
            node[draw(st.text(min_size=1, max_size=10))] = draw(hostile_values())
    return tree


def dump(tree: Any) -> str:
    """A tree as YAML text (a value PyYAML cannot write, a lone surrogate, as its repr)."""
    try:
        text = yaml.safe_dump(tree, allow_unicode=True, sort_keys=False, width=1_000_000)
    except (yaml.YAMLError, UnicodeError):  # repr is YAML's flow style too
        text = repr(tree)
    return _DEEP_VALUE.sub(lambda m: "[" * int(m[1]) + "1" + "]" * int(m[1]), text)


#: Hostile texts that are no mutation of a valid file.
RAW_TEXTS = [
    "", "---\n", "[" * 990 + "\n", "a: &a [1]\n" + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n"
        for i in range(9)),
    "!!python/object/apply:os.system ['true']\n", "period: !!float 1e7\n", "\x00\x01\x02",
    "period: 0.035\naxes: " + "{a: " * 500 + "}" * 500 + "\n", "x" * 70_000,
    "period: 0.035\nperiod: 0.035\n", "? [a, b]\n: 1\n", "period: 1e7\naxes: {}\n",
]


def texts(base: Path) -> st.SearchStrategy[str]:
    """YAML text for a file like ``base``: mostly mutations of it, some raw hostile text."""
    tree = yaml.safe_load(base.read_text())
    return st.one_of(mutated(tree).map(dump), mutated(tree).map(dump), mutated(tree).map(dump),
                     st.sampled_from(RAW_TEXTS), st.text(max_size=200))


# -- judging a case -------------------------------------------------------------------------

@dataclass
class Tally:
    """What the cases came to: exit codes, and the findings (tracebacks, lines, slowness)."""

    cases: int = 0
    exits: Counter[str] = field(default_factory=Counter)
    findings: list[str] = field(default_factory=list)
    slowest: float = 0.0

    def add(self, exit: str, finding: str | None, seconds: float) -> None:
        self.cases += 1
        self.exits[exit] += 1
        self.slowest = max(self.slowest, seconds)
        if finding is not None:
            self.findings.append(finding)


@dataclass(frozen=True)
class Outcome:
    """One case: the exit (a code, or the exception that escaped) and what was wrong."""

    exit: str
    finding: str | None
    case: str = ""  #: what was run, for a finding the outcome does not word itself (slowness)


def cli(argv: list[str]) -> Outcome:
    """``cfstream *argv`` in-process, judged: exit 0 quietly on stderr or with warnings, else
    exactly one line on stderr; no exception may escape ``main``."""
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except BaseException as exc:  # the finding itself: anything main let escape
        return Outcome(type(exc).__name__, _escaped(argv, exc), str(argv))
    lines = err.getvalue().splitlines()
    if "Traceback" in err.getvalue():
        return Outcome(str(code), f"{argv}: traceback printed:\n{err.getvalue()[-2000:]}")
    if code not in (0, 1, 2, 3):
        return Outcome(str(code), f"{argv}: exit {code}: {err.getvalue()[-500:]}")
    if code == 3:  # a trip: the summary, warnings, then the reason as the last line
        if not (lines and lines[-1].startswith(f"cfstream {argv[0]}: tripped: ")):
            return Outcome("3", f"{argv}: a trip not told last: {lines[-3:]}", str(argv))
    elif code != 0 and len(lines) != 1:
        return Outcome(str(code), f"{argv}: exit {code} with {len(lines)} lines: {lines[:3]}")
    return Outcome(str(code), None, str(argv))


def _escaped(argv: Any, exc: BaseException) -> str:
    text = "".join(traceback.format_exception(exc))
    return f"{argv}: {type(exc).__name__} escaped:\n{text[-3000:]}"


def loaded(config_text: str, job_text: str | None = None) -> Outcome:
    """The loader and the plan-time checks on text (no file): ``parse_config``, and with a
    job ``parse_job`` and ``prepare`` (plan, sample, check), as ``run`` does before it
    enables anything; only a CfstreamError refusal (one line) may come out."""
    try:
        config = parse_config(parse_yaml(config_text, "config.yaml"), "config.yaml")
        if job_text is not None:
            job = parse_job(parse_yaml(job_text, "job.yaml"), config, "job.yaml")
            prepare(job, config)
    except CfstreamError as exc:
        if "\n" in str(exc):
            return Outcome("2", f"refusal in several lines: {str(exc)[:300]!r}")
        return Outcome("2", None, config_text[:200] + (job_text or "")[:200])
    except BaseException as exc:
        return Outcome(type(exc).__name__, _escaped((config_text[:300], job_text), exc))
    return Outcome("0", None, config_text[:200] + (job_text or "")[:200])


def timed(tally: Tally, case: Callable[[], Outcome]) -> Outcome:
    """Run ``case``, add it to ``tally`` (a slow case is a finding too)."""
    start = time.perf_counter()
    outcome = case()
    seconds = time.perf_counter() - start
    finding = outcome.finding
    if finding is None and seconds > SLOW:
        finding = f"slow case: {seconds:.1f} s: {outcome.case[:500]}"
    tally.add(outcome.exit, finding, seconds)
    return outcome


@contextlib.contextmanager
def scratch() -> Iterator[Path]:
    """A directory for the case's files."""
    with tempfile.TemporaryDirectory(prefix="cfstream-fuzz-") as directory:
        yield Path(directory)


def written(directory: Path, name: str, text: str) -> str:
    path = directory / name
    path.write_bytes(text.encode("utf-8", "surrogateescape"))
    return os.fspath(path)


# -- the fuzzers: each a strategy of zero-argument cases --------------------------------------

def config_runs(directory: Path) -> st.SearchStrategy[Callable[[], Outcome]]:
    """A hostile config file, then ``cfstream run`` (fast) of a shipped job with it: refused in
    one line, or the move done (the in-process plant; the CAN emulator on the virtual bus)."""
    bases = st.sampled_from([PAPER_CONFIG, PAPER_CONFIG, PAPER_CONFIG, CAN_CONFIG])
    return st.tuples(bases, st.data()).map(lambda pair: _config_case(directory, *pair))


def _config_case(directory: Path, base: Path, data: st.DataObject) -> Callable[[], Outcome]:
    text = data.draw(texts(base))
    job = os.fspath(JOBS[0])
    return lambda: cli(["run", job, "--config", written(directory, "config.yaml", text),
                        "--speed", "fast"])


def job_plans(directory: Path) -> st.SearchStrategy[Callable[[], Outcome]]:
    """A hostile job against the paper's config: the loader with ``prepare`` (what ``run``
    checks before enabling), and ``cfstream plan`` of the file where that accepts it."""
    config = PAPER_CONFIG.read_text()

    def case(text: str) -> Callable[[], Outcome]:
        def run() -> Outcome:
            checked = loaded(config, text)
            if checked.exit != "0":  # the CLI adds its name to the one line: nothing more
                return checked
            return cli(["plan", written(directory, "job.yaml", text), "--config",
                        os.fspath(PAPER_CONFIG)])
        return run
    return st.one_of(*(texts(job) for job in JOBS)).map(case)


PLAN_FLAGS = ["--distance", "--accel", "--fuel", "--velocity-limit", "--modes", "--robust"]
SIMULATE_FLAGS = [*PLAN_FLAGS, "--payload-mass", "--period", "--plant-modes"]


@st.composite
def _argv(draw: st.DrawFn) -> list[str]:
    verb = draw(st.sampled_from(["plan", "plan", "plan", "simulate"]))
    argv = [verb]
    if draw(st.booleans()):
        argv += [os.fspath(JOBS[0]), "--config", os.fspath(PAPER_CONFIG)]
    else:
        argv += ["--modes", "1.45", "2.61", "--accel", "0.678", "--distance", "2"]
        argv += draw(st.sampled_from([["--fuel", "1"], ["--velocity-limit", "0.339"]]))
    if draw(st.booleans()):
        argv += ["--profile", draw(st.sampled_from(["closed-form", "multi-mode",
                                                    "bang-coast-bang"]))]
    flags = SIMULATE_FLAGS if verb == "simulate" else PLAN_FLAGS
    for flag in draw(st.lists(st.sampled_from(flags), min_size=1, max_size=3)):
        count = 2 if flag in ("--modes", "--plant-modes") and draw(st.booleans()) else 1
        if flag == "--plant-modes":
            argv += ["--plant", "three-mass"]
            count = 2
        argv += [flag, *(draw(number_texts()) for _ in range(count))]
    return argv


def cli_numbers() -> st.SearchStrategy[Callable[[], Outcome]]:
    """``plan`` and ``simulate`` with hostile numbers on their flags."""
    return _argv().map(lambda argv: lambda: cli(argv))


CRANE_KEYS = ["cable_length", "rigging_length", "hook_mass", "payload_mass", "gravity",
              "damping_ratio"]


def crane_params(directory: Path) -> st.SearchStrategy[Callable[[], Outcome]]:
    """Hostile crane values, in the config's ``modes: {crane: ...}`` and the plant drive's
    ``crane:`` (``cfstream simulate`` of the paper's job with them), and ``--payload-mass``."""
    crane = st.dictionaries(st.sampled_from(CRANE_KEYS), numbers(), min_size=1, max_size=6)
    tree = yaml.safe_load(PAPER_CONFIG.read_text())

    def case(values: dict[str, Any], where: str) -> Callable[[], Outcome]:
        changed = copy.deepcopy(tree)
        section = (changed["axes"]["trolley"]["modes"] if where == "modes"
                   else changed["axes"]["trolley"]["drive"])
        section["crane"] = values
        text = dump(changed)
        return lambda: cli(["simulate", os.fspath(JOBS[0]), "--config",
                            written(directory, "config.yaml", text)])

    payload = number_texts().map(lambda mass: lambda: cli(
        ["simulate", os.fspath(JOBS[0]), "--config", os.fspath(PAPER_CONFIG),
         "--payload-mass", mass]))
    return st.one_of(st.builds(case, crane, st.sampled_from(["modes", "drive"])), payload)


def hoist_plans(directory: Path) -> st.SearchStrategy[Callable[[], Outcome]]:
    """The own crane with an uncertainty, and its job with a hoist, an uncertainty or a
    tolerance (HOIST_JOBS), one of the two files mutated: the loader with ``prepare``, and
    ``cfstream plan`` of the files where that accepts them."""
    config = yaml.safe_load(MY_CRANE_CONFIG.read_text())
    config["axes"]["trolley"]["uncertainty"] = CRANE_UNCERTAINTY
    jobs = [{**yaml.safe_load(MY_CRANE_JOB.read_text()), **extra} for extra in HOIST_JOBS]

    def case(texts: tuple[str, str]) -> Callable[[], Outcome]:
        config_text, job_text = texts

        def run() -> Outcome:
            checked = loaded(config_text, job_text)
            if checked.exit != "0":
                return checked
            return cli(["plan", written(directory, "job.yaml", job_text), "--config",
                        written(directory, "config.yaml", config_text)])
        return run
    config_mutated = st.tuples(mutated(config).map(dump), st.sampled_from(jobs).map(dump))
    job_mutated = st.tuples(st.just(dump(config)), st.sampled_from(jobs).flatmap(mutated)
                            .map(dump))
    return st.one_of(config_mutated, job_mutated).map(case)


FUZZERS: dict[str, Callable[[Path], st.SearchStrategy[Callable[[], Outcome]]]] = {
    "config": config_runs,
    "job": job_plans,
    "cli-numbers": lambda _: cli_numbers(),
    "crane": crane_params,
    "hoist": hoist_plans,
}
