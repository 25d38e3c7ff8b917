"""The plan command: JSON contract and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cfstream.errors import PlanError
from cfstream.profiles.planner import MoveRequest, plan
from cfstream.streamer.cli.main import main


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
        (("--fuel", "nan"), "--fuel"),  # a flag's bad number is named by the flag
        (("--fuel", "-1"), "--fuel"),
        (("--fuel", "inf"), "--fuel"),
        (("--velocity-limit", "0"), "--velocity-limit"),
        (("--fuel", "1", "--accel", "-0.5"), "--accel"),
        (("--fuel", "1", "--distance", "0"), "--distance"),
        (("--fuel", "1", "--modes", "2.61", "2.61"), "--modes"),
        (("--fuel", "12"), "fuel"),  # too much for 4 m: the planner's parameter
        (("--fuel", "1", "--profile", "nope"), "argument --profile"),  # argparse's words
    ],
)
def test_bad_values_exit_2_with_one_line_naming_the_parameter(capsys, argv, names):
    code, out, err = run(capsys, "plan", *CRANE, *argv)
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert err.startswith(f"cfstream plan: {names}: ")
    assert "Traceback" not in err


def test_bad_mode_is_named(capsys):
    code, _, err = run(capsys, "plan", "--modes", "1.45", "0", "--accel", "1",
                       "--distance", "1", "--fuel", "1")
    assert code == 2 and "modes" in err


PAPER = ("--modes", "1.4142135623730951", "6.222539674441618", "--accel", "0.5",
         "--distance", "20")


def test_table_names_the_seed_multiples_and_shows_residuals_per_mode(capsys):
    code, out, _ = run(capsys, "plan", *PAPER, "--fuel", "6")
    assert code == 0
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.strip()}
    assert rows["m"][2] == "1" and rows["n"][2] == "1"  # t3 = 1.5 T2, t5 = 1.5 T1
    assert "V(w)" in out and "5% insens." in out
    assert "duration       22.26" in out


def test_multi_mode_json_carries_factors_and_insensitivity(capsys):
    code, out, _ = run(capsys, "plan", *PAPER, "--fuel", "6", "--profile", "multi-mode",
                       "--json")
    assert code == 0
    data = json.loads(out)
    assert data["profile"] == "multi-mode"
    assert data["duration"] == pytest.approx(19.84, abs=0.005)
    assert sorted((f["name"], f["multiple"]) for f in data["factors"]) == [("k1", 0), ("k2", 3)]
    assert len(data["insensitivity"]) == 2 and all(v > 0 for v in data["insensitivity"])
    assert max(data["residual"]) < 1e-9


def test_robust_shows_insensitivity_with_and_without(capsys):
    box = ("--modes-percent", "10", "--residual-tolerance", "0.05")
    code, out, _ = run(capsys, "plan", *PAPER, "--fuel", "3", "--profile", "multi-mode",
                       "--robust", "1.4142", *box)
    assert code == 0
    assert "profile        robust" in out
    assert "without robust" in out and "(robust)" in out
    code, out, _ = run(capsys, "plan", *PAPER, "--fuel", "3", "--profile", "multi-mode",
                       "--robust", "1.4142135623730951", "--json", *box)
    data = json.loads(out)
    assert data["profile"] == "robust" and data["worst_residual"] <= 0.05
    assert data["insensitivity"][0] > data["insensitivity_without_robust"][0]
    assert data["duration"] > data["duration_without_robust"]


@pytest.mark.parametrize(
    "argv",
    [("--profile", "multi-mode", "--robust", "2.0"), ("--robust", "1.4142135623730951")],
)
def test_bad_robust_modes_exit_2_naming_robust(capsys, argv):
    code, out, err = run(capsys, "plan", *PAPER, "--fuel", "3", *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("cfstream plan: robust:")


def test_multi_mode_too_much_fuel_states_the_limit(capsys):
    code, _, err = run(capsys, "plan", *PAPER, "--fuel", "12", "--profile", "multi-mode")
    assert code == 2 and "largest fuel that works is" in err


def test_a_reader_that_goes_away_is_no_traceback():
    # ``cfstream plan --json | head -1``: the pipe closes before the plan is printed.
    child = subprocess.Popen([sys.executable, "-m", "cfstream", "plan", *CRANE,
                              "--velocity-limit", "0.339", "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    child.stdout.close()  # long before the interpreter has imported the planner
    _, err = child.communicate(timeout=60)
    assert child.returncode == 141
    assert b"Traceback" not in err and b"Exception ignored" not in err


@pytest.mark.parametrize("profile", ["closed-form", "multi-mode", "bang-coast-bang"])
def test_accel_times_fuel_underflowing_to_zero_is_refused_naming_the_distance(capsys, profile):
    # 1e-200 * 1e-200 is 0 in double precision: t9 = 2 x_d / (accel U) is infinite, a
    # refusal (PlanError, exit 2), not a ZeroDivisionError. The CLI refuses such numbers by
    # their range first; the planner, which the API calls with any numbers, still must.
    request = MoveRequest(distance=4.0, alpha=1e-200, modes=(1.45, 2.61), fuel=1e-200)
    with pytest.raises(PlanError) as info:
        plan(profile, request)
    assert info.value.key == "distance"
    assert "too long" in str(info.value) and "overflows" in str(info.value)
    code, out, err = run(capsys, "plan", "--modes", "1.45", "2.61", "--fuel", "1e-200",
                         "--accel", "1e-200", "--distance", "4", "--profile", profile)
    assert (code, out) == (2, "") and len(err.strip().splitlines()) == 1
    assert err.startswith("cfstream plan: --fuel: must be in")


ROOT = Path(__file__).resolve().parents[3]
CONFIG = ("--config", str(ROOT / "config.yaml"))
JOB = str(ROOT / "examples/jobs/trolley-4m.yaml")
HOME = str(ROOT / "examples/jobs/trolley-home.yaml")


@pytest.mark.parametrize("command", ["plan", "simulate", "run"])
@pytest.mark.parametrize("flags, key", [
    (("--modes", "1e6"), "--modes"),  # the config's 35 ms stream: Nyquist is 89.8 rad/s
    (("--profile", "multi-mode", "--modes", "1.45", "95", "--robust", "95"), "--modes"),
    (("--profile", "multi-mode", "--robust", "1e6"), "robust"),
    (("--axis", "nope"), "--axis"),  # no other flag: run used to ignore it and move
])
def test_flags_over_a_job_are_checked_as_the_job_is(capsys, command, flags, key):
    extra = ("--speed", "fast") if command == "run" else ()
    code, out, err = run(capsys, command, JOB, *CONFIG, *flags, *extra)
    assert code == 2 and out == "" and len(err.splitlines()) == 1
    assert err.startswith(f"cfstream {command}: {key}:")


def test_axis_without_a_job_or_config_is_refused(capsys):
    code, _, err = run(capsys, "plan", "--axis", "trolley", "--modes", "1", "2", "--accel", "1",
                       "--distance", "4", "--fuel", "1")
    assert code == 2 and err.startswith("cfstream plan: --axis:")


@pytest.mark.parametrize("command", ["plan", "simulate"])
def test_a_target_job_ending_at_the_assumed_start_names_target(capsys, command):
    code, _, err = run(capsys, command, HOME, *CONFIG)
    assert code == 2 and err.startswith(f"cfstream {command}: target:")


def test_a_daemon_client_starts_without_importing_scipy(tmp_path):
    """scipy takes about half a second to import; cfstream status/submit/cancel need none of
    it, so the modules every command imports load it only when it is used."""
    probe = ("import sys\nfrom cfstream.streamer.cli.main import main\n"
             f"main(['status', '--state-dir', {str(tmp_path)!r}])\n"
             "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          cwd=ROOT, check=False)
    assert done.stdout.strip() == "[]", done.stderr


@pytest.mark.parametrize(("flags", "words"), [
    # B12: a mode of 5e-324 rad/s overflowed the multi-mode search (OverflowError)
    (("--profile", "multi-mode", "--modes", "5e-324", "2.61", "--distance", "2", "--accel",
      "0.678", "--fuel", "1"), "--modes: must be in [0.001, 1e+06] rad/s, got 5e-324"),
    (("--modes", "1.45", "--accel", "0.678", "--fuel", "1", "--distance", "1e30"),
     "--distance: must be in [-100000, 100000] m"),
    (("--modes", "1.45", "--accel", "1e300", "--fuel", "1", "--distance", "1"),
     "--accel: must be in [0.0001, 100] m/s^2"),
    (("--modes", "1.45", "--accel", "1", "--velocity-limit", "1e9", "--distance", "1"),
     "--velocity-limit: must be in [1e-06, 20] m/s"),
    (("--modes", "1.45", "--accel", "1", "--fuel", "1e-300", "--distance", "1"),
     "--fuel: must be in [1e-09, 100000] s"),
    ((JOB, *CONFIG, "--cable-length", "1e300"), "--cable-length: must be in [0.01, 1000] m"),
    ((JOB, *CONFIG, "--payload-mass", "1e-300"),
     "--payload-mass: must be 0 or in [0.001, 1e+07] kg"),
    ((JOB, *CONFIG, "--modes-percent", "10", "--residual-tolerance", "1e300"),
     "--residual-tolerance: must be in (0, 10] m"),
])
def test_numbers_out_of_their_sane_range_are_refused_naming_the_flag(capsys, flags, words):
    code, out, err = run(capsys, "plan", *flags)
    assert (code, out) == (2, "")
    assert err == f"cfstream plan: {words}\n" or (err.startswith(f"cfstream plan: {words}")
                                                  and len(err.splitlines()) == 1)


def test_a_too_short_move_is_told_to_lengthen_not_to_shorten(capsys):
    # The refusal of a 1e-9 m move once advised "more fuel, more acceleration or a shorter
    # distance", each of which makes it worse; the advice given must make it plannable.
    job = ("plan", JOB, *CONFIG, "--distance", "1e-9")
    code, _, err = run(capsys, *job)
    assert code == 2 and "give a longer distance or less acceleration" in err
    assert run(capsys, *job[:-1], "1e-7")[0] == 0  # a longer distance
    assert run(capsys, *job, "--accel", "1e-4")[0] == 0  # less acceleration
    for worse in (("--accel", "5"), ("--fuel", "1")):  # what the old advice said
        assert run(capsys, *job, *worse)[0] == 2
