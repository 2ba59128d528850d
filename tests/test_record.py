"""The recorder (osn.record): rows on disk as they come, a resumed run's CSV cut back to its checkpoint, the last
10 % and the means a summary gives."""
import math

import pytest

from osn import record
from osn.errors import UsageError


def row(i, loss=0.5, **extra):
    return {"frame": i, "name": f"{i:06d}", "loss": loss, "status": "updated", "seconds": 0.1, "epe": float(i), **extra}


def test_each_row_is_on_disk_before_the_run_ends(tmp_path):
    path = tmp_path / "metrics.csv"
    with record.Recorder(path, total=3, quiet=True) as r:
        r.add(row(0))
        r.add(row(1, loss=math.nan))
        on_disk = record.read_csv(path)
    assert [x["epe"] for x in on_disk] == [0.0, 1.0] and math.isnan(on_disk[1]["loss"])
    assert on_disk[0]["name"] == "000000" and on_disk[0]["status"] == "updated"   # text stays text


def test_a_resumed_run_keeps_the_rows_up_to_its_checkpoint_and_appends(tmp_path):
    path = tmp_path / "metrics.csv"
    with record.Recorder(path, quiet=True) as r:
        for i in range(3):
            r.add(row(i))
    with record.Recorder(path, keep=1, quiet=True) as r:    # rows 1-2 came after the checkpoint: played again
        r.add(row(1, epe=7.0))
    assert [x["epe"] for x in record.read_csv(path)] == [0.0, 7.0]
    with pytest.raises(UsageError, match="2 rows, but the checkpoint is at frame 5"):
        record.Recorder(path, keep=5, quiet=True)


@pytest.mark.parametrize("n", [1, 9, 10, 11, 25])
def test_the_last_10_percent_is_at_least_one_row_and_rounds_up(n):
    rows = [row(i) for i in range(n)]
    assert record.last(rows) == rows[-math.ceil(n / 10):] and record.last([]) == []


def test_the_summary_means_skip_the_frame_index_and_ignore_what_is_not_finite():
    rows = [row(i, loss=math.nan if i == 3 else 1.0) for i in range(20)]
    s = record.summary(rows)
    assert s["frames"] == 20 and "frame" not in s["mean"]
    assert s["mean"]["loss"] == 1.0 and s["mean"]["epe"] == pytest.approx(9.5)
    assert s["mean_last_10pct"]["epe"] == pytest.approx(18.5)
    assert record.summary([{"frame": 0, "loss": math.nan, "seconds": 1.0}])["mean"]["loss"] is None   # JSON null


def test_the_first_10_percent_is_as_long_as_the_last():
    rows = [row(i) for i in range(25)]
    assert record.first(rows) == rows[:3] and len(record.first(rows)) == len(record.last(rows))
