"""The report command: a reduced run writes every figure and a summary with claims beside ours;
without matplotlib it exits 2 with the install hint."""

from __future__ import annotations

import builtins

import pytest

from cfstream.profiles.planner import AUTO_FAMILIES
from cfstream.profiles.sampler import SAMPLER_RULE
from cfstream.sim.paper import report
from cfstream.sim.paper.benchmark import VERDICTS, verdict
from cfstream.sim.paper.front import CASES, front
from cfstream.streamer.cli.main import main

FIGURES = (5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 22, 23, 24)


def test_reduced_report_writes_all_figures_and_the_summary(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert main(["report", "--out", str(tmp_path), "--points", "9"]) == 0
    pngs = sorted(p.name for p in tmp_path.glob("fig*.png"))
    assert [int(name[3:5]) for name in pngs] == list(FIGURES)
    assert (tmp_path / "front.png").stat().st_size > 0
    summary = (tmp_path / "summary.md").read_text()
    claims = summary.split("\n## The front")[0]  # the front's tables follow the claims'
    rows = [line for line in claims.splitlines() if line.startswith("| ") and "---" not in line]
    assert [row.split("|")[1].strip() for row in rows[1:]] == [str(f) for f in FIGURES]
    assert "U = 2 V / alpha" in summary
    cells = {row.split("|")[1].strip(): [c.strip() for c in row.split("|")[2:-1]]
             for row in rows[1:]}
    for figure, (_, _, _, word, why) in cells.items():
        assert word in VERDICTS and why, figure
        assert (word == "agree") == why.startswith("every part holds"), figure
    assert "cut" not in cells["17"][1] and "25 %" in cells["17"][1]  # Fig. 17 quoted whole
    flagged = next(line for line in summary.splitlines()
                   if line.startswith("Where our numbers disagree"))
    assert summary.splitlines().index(flagged) == summary.splitlines().index(rows[-1]) + 2
    assert all((f"Fig. {f} (" in flagged) == (w[3] != "agree") for f, w in cells.items())
    progress = capsys.readouterr().err.splitlines()
    assert "[1/11] fig5_switch_times" in progress[0] and "done" in progress[-1]
    assert any("[11/11] front" in line for line in progress)


def test_the_summary_s_front_lists_every_family_on_both_boxes_and_places_auto_on_it(tmp_path):
    """The front section: for issue 16's box and the second crane's, a row per family (the
    ones auto offers and bang-coast-bang), auto's choice marked, and no family both faster
    than it and within the tolerance (the figures are worked out, not written in)."""
    pytest.importorskip("matplotlib")
    found = [front(case) for case in CASES]
    text = report.summary([], SAMPLER_RULE, 9, found)
    assert "## The front" in text
    for f in found:
        assert f.case.label in text
        assert [r.profile for r in f.rows] == [*AUTO_FAMILIES, "bang-coast-bang"]
        assert f.chosen in AUTO_FAMILIES and not f.beaten_by
        assert f"| {f.chosen} (auto) |" in text
        bcb = f.rows[-1]
        assert bcb.worst > 10 * f.case.tolerance  # blind to sway: far off the tolerance
        assert min(r.worst for r in f.rows) <= f.case.tolerance
    assert text.count("on the front, yes") == len(CASES)


def test_without_matplotlib_exits_2_with_the_install_hint(tmp_path, capsys, monkeypatch):
    real_import = builtins.__import__

    def no_matplotlib(name, *args, **kwargs):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_matplotlib)
    assert main(["report", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'cfstream[plot]'" in err[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(("argv", "names"), [
    (("--points", "6"), "--points"),
    (("--points", "100000"), "--points"),
])
def test_bad_points_exit_2_naming_them(tmp_path, capsys, argv, names):
    assert main(["report", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and names in err[0]


def test_an_out_that_is_a_file_exits_2_naming_out(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    taken = tmp_path / "taken"
    taken.write_text("not a directory")
    assert main(["report", "--out", str(taken), "--points", "7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cfstream report: --out:")


def test_a_verdict_follows_the_parts_of_a_claim():
    assert verdict({"a": True, "b": True}) == ("agree", "every part holds: a; b")
    word, why = verdict({"a": True, "b": False})
    assert word == "partly" and why.startswith("not borne out: b") and "holds: a" in why
    assert verdict({"a": False})[0] == "disagree"


def test_the_figures_the_paper_quotes_wrongly_for_our_model_are_flagged(tmp_path):
    """Figs. 11, 17 and 23: our numbers (BCB 10.8x CF's residual, not 4x; CF 13 % longer,
    not 25 %; the undamped crane's rises) are not the paper's, and the summary says so."""
    pytest.importorskip("matplotlib")
    from cfstream.profiles.sampler import SAMPLER_RULE, setpoints
    from cfstream.sim.paper import benchmark, crane
    ctx = benchmark.Context(str(tmp_path), 9, lambda _: None)
    entries = [benchmark.fig11_mode_errors(ctx), *benchmark.ratio_sweep(ctx),
               crane.fig23_payload_change(ctx, setpoints, SAMPLER_RULE)]
    found = {e.figure: e for e in entries}
    assert found["11"].verdict == "partly" and "4x the residual" in found["11"].why
    assert found["17"].verdict == "partly" and "25 % longer" in found["17"].why
    assert found["17"].numbers["cf_longer"] < 0.2
    assert found["23"].verdict == "partly" and "CF below 1.5 cm" in found["23"].why
