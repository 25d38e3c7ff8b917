"""The report command: a reduced run writes every figure and a summary with claims beside ours;
without matplotlib it exits 2 with the install hint."""

from __future__ import annotations

import builtins

import pytest

from cfstream.sim.paper.benchmark import VERDICTS, verdict
from cfstream.streamer.cli.main import main

FIGURES = (5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 22, 23, 24)


def test_reduced_report_writes_all_figures_and_the_summary(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    assert main(["report", "--out", str(tmp_path), "--points", "9"]) == 0
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert [int(name[3:5]) for name in pngs] == list(FIGURES)
    summary = (tmp_path / "summary.md").read_text()
    rows = [line for line in summary.splitlines() if line.startswith("| ") and "---" not in line]
    assert [row.split("|")[1].strip() for row in rows[1:]] == [str(f) for f in FIGURES]
    assert "U = 2 V / alpha" in summary
    cells = {row.split("|")[1].strip(): [c.strip() for c in row.split("|")[2:-1]]
             for row in rows[1:]}
    for figure, (_, _, _, word, why) in cells.items():
        assert word in VERDICTS and why, figure
        assert (word == "agree") == why.startswith("every part holds"), figure
    assert "cut" not in cells["17"][1] and "25 %" in cells["17"][1]  # Fig. 17 quoted whole
    flagged = summary.splitlines()[-1]
    assert flagged.startswith("Where our numbers disagree")
    assert all((f"Fig. {f} (" in flagged) == (w[3] != "agree") for f, w in cells.items())
    progress = capsys.readouterr().err.splitlines()
    assert "[1/10] fig5_switch_times" in progress[0] and "done" in progress[-1]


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
