"""Outputs written faster or streamed keep their bytes: timeseries.csv against numpy.savetxt."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest

from experiments.loop import COLUMNS
from experiments.outputs.tables import TimeseriesWriter, format_rows, write_timeseries


def _rows(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = rng.normal(size=(n, len(COLUMNS))) * 10.0 ** rng.integers(-12, 12, size=(n, 1))
    rows[:, 0] = np.arange(n) * 1e-3
    if n > 4:
        rows[1, 2], rows[2, 2], rows[3, 2], rows[4, 2] = np.nan, np.inf, -np.inf, -0.0
        rows[:, 5] = 0.0
    return rows


def _savetxt(rows: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savetxt(buf, rows, fmt="%.10g", delimiter=",", header=",".join(COLUMNS), comments="")
    return buf.getvalue()


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 1000])
def test_write_timeseries_bytes_equal_savetxt(tmp_path, n):
    rows = _rows(n, seed=n)
    path = tmp_path / "timeseries.csv"
    write_timeseries(path, SimpleNamespace(records=rows[None]))
    assert path.read_bytes() == _savetxt(rows)
    assert format_rows(rows).count("\n") == n


def test_streamed_timeseries_equals_the_file_written_at_the_end(tmp_path):
    rows = _rows(2000, seed=1)
    path = tmp_path / "timeseries.csv"
    writer = TimeseriesWriter(path)
    for k in (0, 1, 33, 34, 500, 500, 1999):  # frames see growing prefixes of the rows
        writer.on_frame(None, rows[:k])
    writer.finish(SimpleNamespace(records=rows[None]))
    assert path.read_bytes() == _savetxt(rows)


def test_streamed_timeseries_rewritten_when_the_result_is_cut_shorter(tmp_path):
    rows = _rows(300, seed=2)
    path = tmp_path / "timeseries.csv"
    writer = TimeseriesWriter(path)
    writer.on_frame(None, rows[:250])
    writer.finish(SimpleNamespace(records=rows[None, :200]))  # trimmed (a diverged run)
    assert path.read_bytes() == _savetxt(rows[:200])
