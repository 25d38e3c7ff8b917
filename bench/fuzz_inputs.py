"""Input fuzzing, the long run: hostile config and job files, command-line numbers, crane
parameters, the own crane's hoist and uncertainty (the fuzzers of tests/fuzz_support.py, whose
short run is tests/test_fuzz_inputs.py) through the CLI in-process and the plan-time checks.
Prints, per fuzzer and in total, the cases run, the exit-code histogram (an exception's name
where one escaped), the slowest case and the findings: tracebacks, refusals in more than one
line, cases slower than 30 s. The address space is capped (``--memory``, GB) so that an
allocation blow-up is a MemoryError found, not a machine brought down. Exits 1 when anything was
found.

    .venv/bin/python bench/fuzz_inputs.py [--cases 100000] [--only config job ...] [--seed N]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from fuzz_support import FUZZERS, Tally, scratch, timed
from hypothesis import HealthCheck, Phase, given, seed, settings

import cfstream.streamer  # noqa: F401  # before numpy: one BLAS thread, as cfstream runs

#: Share of the cases per fuzzer (the file fuzzers run whole commands; numbers are cheap).
WEIGHTS = {"config": 0.3, "job": 0.2, "cli-numbers": 0.3, "crane": 0.1, "hoist": 0.1}


#: Cases between two progress lines (a run cut short still tells what it did).
EVERY = 1000


def run(name: str, cases: int, random_seed: int) -> Tally:
    """``cases`` cases of the fuzzer ``name``, judged and counted (nothing is shrunk); a
    progress line every EVERY cases."""
    tally = Tally()
    start = time.perf_counter()
    with scratch() as directory:
        @seed(random_seed)
        @settings(max_examples=cases, deadline=None, database=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(FUZZERS[name](directory))
        def case(work):
            found = len(tally.findings)
            timed(tally, work)
            for finding in tally.findings[found:]:  # at once: a run cut short still shows it
                print("--- finding", finding, sep="\n", flush=True)
            if tally.cases % EVERY == 0:
                report(f"{name} ...", tally, time.perf_counter() - start)

        case()
    return tally


def report(name: str, tally: Tally, seconds: float) -> None:
    exits = ", ".join(f"{code}: {count}" for code, count in sorted(tally.exits.items()))
    print(f"{name:<12} {tally.cases:>7} cases in {seconds:7.1f} s  exits {{{exits}}}  "
          f"slowest {tally.slowest:.2f} s  findings {len(tally.findings)}", flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=100_000, help="cases in all")
    parser.add_argument("--only", nargs="+", choices=sorted(FUZZERS), help="these fuzzers")
    parser.add_argument("--seed", type=int, default=0, help="hypothesis seed (default 0)")
    parser.add_argument("--memory", type=float, default=4.0, help="address space cap, GB")
    args = parser.parse_args()
    limit = int(args.memory * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    names = args.only or list(WEIGHTS)
    total = Tally()
    weight = sum(WEIGHTS[n] for n in names)
    for name in names:
        start = time.perf_counter()
        tally = run(name, max(1, round(args.cases * WEIGHTS[name] / weight)), args.seed)
        report(name, tally, time.perf_counter() - start)
        total.cases += tally.cases
        total.exits.update(tally.exits)
        total.findings += tally.findings
        total.slowest = max(total.slowest, tally.slowest)
    exits = ", ".join(f"{code}: {count}" for code, count in sorted(total.exits.items()))
    tracebacks = sum(1 for f in total.findings if "escaped" in f or "traceback" in f)
    print(f"total: {total.cases} cases, exits {{{exits}}}, tracebacks found {tracebacks}, "
          f"other findings {len(total.findings) - tracebacks}, slowest {total.slowest:.2f} s")
    for finding in total.findings[:20]:
        print("---", finding, sep="\n")
    return 1 if total.findings else 0


if __name__ == "__main__":
    sys.exit(main())
