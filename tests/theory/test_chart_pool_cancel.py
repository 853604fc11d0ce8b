"""The chart's worker pool stops handing out rows as soon as the run fails or is stopped:
the rows still queued are cancelled, not run (and their results thrown away) before the
error or the interrupt is reported. The pool is a thread pool here (the same
``concurrent.futures`` interface as the spawned processes, but in this process, so the cells
it runs can be counted); the reference is the row count: the rows that started before the
stop (at most one per worker plus the one that finished) against all of them."""

import concurrent.futures as cf
import threading
import types

import pytest
from conftest import TINY_CHART

from legjax.theory import chart

VBARS = [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]  # 8 rows for 2 workers


def _pool(monkeypatch):
    """A thread pool in place of the process pool; rows after the first block until the
    pool is shut down (so no row can finish, and free a worker, in between)."""
    release = threading.Event()

    class Threads(cf.ThreadPoolExecutor):
        def __init__(self, n, mp_context=None):
            super().__init__(n)

        def shutdown(self, wait=True, *, cancel_futures=False):
            if cancel_futures:
                super().shutdown(wait=False, cancel_futures=True)
            release.set()  # the rows that run may finish now
            super().shutdown(wait=wait, cancel_futures=cancel_futures)

    pool = types.SimpleNamespace(ProcessPoolExecutor=Threads, as_completed=cf.as_completed)
    monkeypatch.setattr(chart, "cf", pool)
    return release


@pytest.mark.parametrize("stop", ["interrupt", "failing cell"])
def test_queued_rows_are_cancelled_when_the_pooled_chart_stops(tmp_path, monkeypatch, stop):
    """Bug caught: only a failing cell (``ChartCellError``) cancelled the queue; a Ctrl-C or
    kill -INT that reached this process alone (the workers run on), or any other error,
    left the ``with`` block's shutdown to run all 8 rows of the queue first (a full chart:
    hours) and keep none of them. The first row finishes (interrupt: then the progress
    callback raises KeyboardInterrupt) or fails; at most 3 rows may have started."""
    text = TINY_CHART.replace("vbar = [0.5, 0.9]", f"vbar = {VBARS}")
    path = tmp_path / "chart.toml"
    path.write_text(text)
    cfg = chart.load_chart_config(path, ["chart.workers=2"])
    release, real, rows = _pool(monkeypatch), chart.classify, set()

    def cell(mech, v, a, **kw):
        rows.add(v)
        if v != VBARS[0]:
            assert release.wait(60), "a row never released: the pool was not shut down"
        elif stop == "failing cell":
            raise OverflowError("a bug")
        return real(mech, v, a, **kw)

    def progress(done, total):
        if stop == "interrupt" and done >= 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(chart, "classify", cell)
    store = chart.chart_store(tmp_path / "c.nc", cfg)
    with pytest.raises(KeyboardInterrupt if stop == "interrupt" else chart.ChartCellError):
        chart.run_chart(cfg, progress=progress, store=store)
    assert VBARS[0] in rows and len(rows) <= 3, sorted(rows)
    kept = {0} if stop == "interrupt" else set()  # rows finished after the stop: not kept
    assert chart.chart_store(tmp_path / "c.nc", cfg).done() == kept
