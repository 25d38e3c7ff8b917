"""The plan command: JSON contract and one-line errors with exit code 2."""

from __future__ import annotations

import json

import pytest

from streamer.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


CRANE = ("--modes", "1.45", "2.61", "--accel", "0.678", "--distance", "4")


def test_plan_json_has_the_contract_keys(capsys):
    code, out, _ = run(capsys, "plan", *CRANE, "--velocity-limit", "0.339", "--json")
    assert code == 0
    data = json.loads(out)
    for key in ("profile", "switch_times", "levels", "accel", "duration", "fuel",
                "peak_velocity", "distance", "residual"):
        assert key in data
    assert data["switch_times"][0] == 0.0
    assert data["switch_times"] == sorted(data["switch_times"])
    assert set(data["levels"]) <= {-1, 0, 1}
    assert data["peak_velocity"] == pytest.approx(0.339)
    assert data["distance"] == pytest.approx(4.0)
    assert len(data["residual"]) == 2 and max(data["residual"]) < 1e-9


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (("--fuel", "nan"), "fuel"),
        (("--fuel", "-1"), "fuel"),
        (("--fuel", "12"), "fuel"),
        (("--fuel", "1", "--profile", "nope"), "--profile"),
        (("--fuel", "inf"), "fuel"),
    ],
)
def test_bad_values_exit_2_with_one_line_naming_the_parameter(capsys, argv, names):
    code, out, err = run(capsys, "plan", *CRANE, *argv)
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert names in err
    assert "Traceback" not in err


def test_bad_mode_is_named(capsys):
    code, _, err = run(capsys, "plan", "--modes", "1.45", "0", "--accel", "1",
                       "--distance", "1", "--fuel", "1")
    assert code == 2 and "modes" in err
