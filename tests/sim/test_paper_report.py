"""The report command: a reduced run writes every figure and a summary with claims beside ours;
without matplotlib it exits 2 with the install hint."""

from __future__ import annotations

import builtins

import pytest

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
