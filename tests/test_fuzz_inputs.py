"""The input fuzzers (tests/fuzz_support.py), a short run: hostile config and job files,
command-line numbers and crane parameters end in exit 0 or a one-line refusal, never a
traceback. bench/fuzz_inputs.py is the long run (``--cases 100000``)."""

from __future__ import annotations

import pytest
from fuzz_support import FUZZERS, Tally, scratch, timed
from hypothesis import HealthCheck, Phase, given, settings

#: Cases per fuzzer in CI (a few seconds each); the bench runs hundreds of thousands.
CASES = 60


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_no_hostile_input_gets_a_traceback(name):
    tally = Tally()
    with scratch() as directory:
        @settings(max_examples=CASES, deadline=None, database=None,
                  phases=[Phase.explicit, Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(FUZZERS[name](directory))
        def check(case):
            outcome = timed(tally, case)
            assert outcome.finding is None, outcome.finding

        check()
    assert tally.cases >= CASES // 2  # the strategies did generate (not filtered away)
    assert set(tally.exits) <= {"0", "1", "2", "3"}
