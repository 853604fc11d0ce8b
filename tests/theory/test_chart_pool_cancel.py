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
        def __init__(self, n, mp_context=None, **kw):  # kw: the workers' initializer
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


def _children(pid: int) -> set[int]:
    """The live processes whose parent is ``pid`` (Linux /proc)."""
    import os

    kids = set()
    for d in os.listdir("/proc"):
        try:
            with open(f"/proc/{d}/stat") as f:
                stat = f.read()
        except (OSError, ValueError):
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state ppid ...
        if fields[1] == str(pid) and fields[0] != "Z":
            kids.add(int(d))
    return kids


@pytest.mark.skipif(not __import__("os").path.isdir("/proc/self"), reason="needs Linux /proc")
def test_workers_end_when_the_chart_process_is_killed(tmp_path):
    """Bug caught: ``kill -9`` (or SIGTERM) of ``legjax chart`` left its spawned workers
    blocked on the pool's queue for ever, holding the command's stdout and stderr open: a
    pipe (here ``communicate()``, in a shell ``| tee``) never reached its end. Workers must
    exit within a few seconds of their parent."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = Path(__file__).parent.parent.parent
    env = dict(os.environ, PYTHONPATH=str(root), LEGJAX_CPU_DEVICES="1")
    argv = [sys.executable, "-m", "legjax", "chart", str(root / "configs/chart_m1.toml"), "-q",
            "-o", str(tmp_path / "c.nc"), "--set", "chart.workers=2", "--set",
            "chart.vbar.num=8", "--set", "chart.alpha.num=8", "--set", "chart.nx=401"]  # fmt: skip
    p = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while len(workers := _children(p.pid)) < 2:  # the workers (and a resource tracker)
            assert p.poll() is None and time.monotonic() < deadline, p.stderr.read()
            time.sleep(0.1)
        time.sleep(1.0)  # the workers run their first rows
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        p.communicate(timeout=20)  # EOF on both pipes: every worker has exited
    finally:
        p.kill()
    deadline = time.monotonic() + 10  # their files are closed; the exit itself may lag
    while left := {pid for pid in workers if _running(pid)}:
        assert time.monotonic() < deadline, f"workers {left} outlived their parent"
        time.sleep(0.1)


def _running(pid: int) -> bool:
    """``pid`` exists and is no zombie (an orphan waits for pid 1 or a subreaper to reap)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False
