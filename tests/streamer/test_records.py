"""Records for cfstream identify: what is refused, by column and row."""

from __future__ import annotations

import numpy as np
import pytest

from cfstream.errors import InputError
from cfstream.streamer.records import Columns, read_record


def write(tmp_path, text):
    path = tmp_path / "r.csv"
    path.write_text(text)
    return str(path)


def rows(n=40, sway=lambda k: f"{0.01 * np.sin(k):.6f}"):
    return "".join(f"{k * 0.035!r},{k * 0.001!r},{sway(k)}\n" for k in range(n))


def test_a_good_record_reads(tmp_path):
    record = read_record(write(tmp_path, "t,position,deflection\n" + rows()))
    assert record.t.size == 40 and record.velocity is None
    assert record.period == pytest.approx(0.035)


@pytest.mark.parametrize(("text", "key", "words"), [
    ("t,x,deflection\n" + rows(), "position", "no such column"),
    ("t,position,deflection\n0.0,0,0\n0.035,0,nan\n" + rows(), "deflection", "row 3"),
    ("t,position,deflection\n0.0,0,0\n0.035,0,\n" + rows(), "deflection", "sway sensor"),
    ("t,position,deflection\n0.1,0,0\n0.05,0,0\n" + rows(), "t", "row 3"),
])
def test_bad_records_are_refused_naming_the_column(tmp_path, text, key, words):
    with pytest.raises(InputError, match=words) as caught:
        read_record(write(tmp_path, text))
    assert caught.value.key == key


def test_other_columns_and_an_uneven_grid(tmp_path):
    text = "time,x,y\n" + "".join(f"{t!r},0,{float(np.sin(t))!r}\n"
                                  for t in (0.0, 0.1, 0.2, 0.35, 0.4, 0.5) * 1)
    record = read_record(write(tmp_path, text), Columns("time", "x", "y"))
    np.testing.assert_allclose(np.diff(record.t), 0.1)
    np.testing.assert_allclose(record.sway[3], np.interp(0.3, [0.2, 0.35], np.sin([0.2, 0.35])))
