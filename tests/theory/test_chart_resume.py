"""An interrupted chart loses nothing: each finished vbar row is kept in ``OUT.parts/``
(``chart.chart_store``, the sweeps' ``SweepStore``) and a rerun computes only the rows it
lacks. The reference is the same chart computed without interruption (every cell is
computed alone, so the result must not depend on where the run stopped)."""

import numpy as np
import pytest
from conftest import TINY_CHART

from legjax import cli
from legjax.cube import store
from legjax.theory import chart

THREE_ROWS = TINY_CHART.replace("vbar = [0.5, 0.9]", "vbar = [0.3, 0.5, 0.9]")


def _cfg(tmp_path, text=THREE_ROWS):
    path = tmp_path / "chart.toml"
    path.write_text(text)
    return path


def _stop_after(rows: int):
    def progress(done, total):
        if done >= rows:
            raise KeyboardInterrupt

    return progress


def _count_cells(monkeypatch) -> list:
    calls: list = []
    real = chart.classify

    def counting(*a, **k):
        calls.append(a[1])
        return real(*a, **k)

    monkeypatch.setattr(chart, "classify", counting)
    return calls


def _same(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_a_resumed_chart_computes_only_the_missing_rows_and_equals_an_uninterrupted_one(
    tmp_path, monkeypatch
):
    """Bugs caught: finished rows recomputed on resume, lost, put in the wrong place, or
    changed by the round trip through the store (the signature labels, a bool read back as
    an int). Stopped after 2 of 3 rows; the rerun must classify the 2 cells of row 3 only."""
    cfg = chart.load_chart_config(_cfg(tmp_path))
    full = chart.run_chart(cfg)
    out = tmp_path / "c.nc"
    with pytest.raises(KeyboardInterrupt):
        chart.run_chart(cfg, progress=_stop_after(2), store=chart.chart_store(out, cfg))
    assert chart.chart_store(out, cfg).done() == {0, 1}
    calls = _count_cells(monkeypatch)
    resumed = chart.run_chart(cfg, store=chart.chart_store(out, cfg))
    assert calls == [0.9, 0.9]  # row 3 (vbar 0.9), its two alphas
    _same(resumed, full)


def test_the_cli_resumes_a_chart_and_removes_its_rows_when_done(tmp_path, monkeypatch,
                                                                capsys):  # fmt: skip
    """Bugs caught: `legjax chart` ignoring the rows of an interrupted run (recomputing a
    chart of hours from scratch), or leaving OUT.parts/ behind once the chart is written."""
    path, out = _cfg(tmp_path), tmp_path / "c.nc"
    cfg = chart.load_chart_config(path)
    with pytest.raises(KeyboardInterrupt):
        chart.run_chart(cfg, progress=_stop_after(1), store=chart.chart_store(out, cfg))
    calls = _count_cells(monkeypatch)
    assert cli.main(["chart", str(path), "-o", str(out), "-v"]) == 0
    assert "resuming" in capsys.readouterr().err
    assert sorted(calls) == [0.5, 0.5, 0.9, 0.9]
    assert not store.parts_dir(out).exists()
    import legjax

    _same(legjax.open_cube(out), chart.run_chart(cfg))


def test_rows_of_another_chart_config_are_refused_in_one_line(tmp_path, capsys):
    """Bug caught: a rerun with another config (here nx) mixing the old config's rows into
    the new chart. Expected: exit 2, one line naming --overwrite; --overwrite discards them."""
    path, out = _cfg(tmp_path), tmp_path / "c.nc"
    cfg = chart.load_chart_config(path)
    with pytest.raises(KeyboardInterrupt):
        chart.run_chart(cfg, progress=_stop_after(1), store=chart.chart_store(out, cfg))
    capsys.readouterr()
    assert cli.main(["chart", str(path), "-o", str(out), "--set", "chart.nx=13"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--overwrite" in err
    args = ["chart", str(path), "-o", str(out), "-q", "--set", "chart.nx=13", "--overwrite"]
    assert cli.main(args) == 0


def test_an_unreadable_row_is_computed_again(tmp_path, monkeypatch):
    """Bug caught (found in review): a truncated row file (a power loss before the data
    reached the disk) ending every rerun in a traceback. Expected: that row is classified
    again, the others read, and the chart equals an uninterrupted one."""
    cfg = chart.load_chart_config(_cfg(tmp_path))
    out = tmp_path / "c.nc"
    chart.run_chart(cfg, store=chart.chart_store(out, cfg))  # every row stored
    chart.chart_store(out, cfg).path(1).write_bytes(b"")
    calls = _count_cells(monkeypatch)
    again = chart.run_chart(cfg, store=chart.chart_store(out, cfg))
    assert calls == [0.5, 0.5]
    monkeypatch.undo()
    _same(again, chart.run_chart(cfg))


def _reproduce_sets(rows: int) -> list[str]:
    """Reproduce's quick chart overrides for a chart of ``rows`` x 2 cells, in-process."""
    return [f"chart.vbar.num={rows}", "chart.alpha.num=2", "chart.nx=11", "chart.n_max=10",
            "chart.workers=1"]  # fmt: skip


def test_reproduce_keeps_a_finished_chart_until_the_run_is_done(tmp_path, monkeypatch):
    """Bug caught (found in review): reproduce deleting a chart's rows as soon as that chart
    was computed, so a run stopped in a later panel recomputed every chart (hours for the
    full M3 chart). Expected: a second build of the same panel classifies nothing."""
    from legjax import reproduce

    monkeypatch.setattr(reproduce, "QUICK_CHART", _reproduce_sets(2))
    reproduce._chart(tmp_path, True, 1, {})
    assert len(list(tmp_path.glob(".chart-*.nc.parts"))) == 1
    calls = _count_cells(monkeypatch)
    reproduce._chart(tmp_path, True, 1, {})
    assert calls == []


def test_reproduce_recomputes_a_chart_whose_rows_another_build_wrote(tmp_path, monkeypatch,
                                                                     caplog):  # fmt: skip
    """Reproduce's hidden row stores are its own cache: rows of another legjax build (refused
    by the store, ``store.check_build``) are discarded with a warning and the chart is
    computed again, every cell (bug caught: the rerun failing with advice to pass an
    --overwrite that reproduce does not have, or reusing the old build's rows)."""
    from legjax import _version, reproduce

    monkeypatch.setattr(reproduce, "QUICK_CHART", _reproduce_sets(2))
    monkeypatch.setattr(_version, "build_id", lambda: "aaaa")
    reproduce._chart(tmp_path, True, 1, {})
    monkeypatch.setattr(_version, "build_id", lambda: "bbbb")
    calls = _count_cells(monkeypatch)
    reproduce._chart(tmp_path, True, 1, {})
    assert len(calls) == 4 and "computing the chart again" in caplog.text


def test_a_failing_cell_is_named_and_the_rows_before_it_are_kept(tmp_path, monkeypatch):
    """Bug caught: a cell that raises (an OverflowError crashed the M3 chart at (0.8, 2.5))
    surfaced as a bare traceback with no cell in it, so that neither the user nor a bug
    report could rerun it. The error names the cell and the ``classify`` call that reruns it;
    the rows finished before it stay in the store."""
    cfg = chart.load_chart_config(_cfg(tmp_path))
    real = chart.classify

    def failing(mech, v, a, **kw):
        if v == 0.9:
            raise OverflowError("integer division result too large for a float")
        return real(mech, v, a, **kw)

    monkeypatch.setattr(chart, "classify", failing)
    out = tmp_path / "c.nc"
    with pytest.raises(chart.ChartCellError) as e:
        chart.run_chart(cfg, store=chart.chart_store(out, cfg))
    msg = str(e.value)
    assert f"(vbar, alpha) = (0.9, {float(cfg.alpha[0])!r})" in msg
    assert "OverflowError: integer division" in msg and f"classify({cfg.mechanism}, 0.9," in msg
    assert chart.chart_store(out, cfg).done() == {0, 1}


def test_rows_from_a_pool_of_workers_equal_those_computed_here(tmp_path):
    """The worker-pool path of ``run_chart`` (spawned processes, rows arriving in any order):
    bugs caught are a row put in another row's place, a field lost in the pickling back,
    and a row not saved to the store. The reference is the same chart in this process."""
    here = chart.run_chart(chart.load_chart_config(_cfg(tmp_path)))
    cfg = chart.load_chart_config(_cfg(tmp_path), ["chart.workers=2"])
    out = tmp_path / "pool.nc"
    pooled = chart.run_chart(cfg, store=chart.chart_store(out, cfg))
    _same(here, pooled)
    assert pooled.attrs["workers"] == 2 and chart.chart_store(out, cfg).done() == {0, 1, 2}


def test_reproduce_logs_the_rows_of_a_long_chart(tmp_path, monkeypatch, caplog):
    """The full M3 chart runs for over an hour inside one figure of ``legjax reproduce``,
    whose bar counts figures: the chart's rows are logged (``progress.throttled``, at most a
    line a minute; here every call, EVERY_S = 0). Bug caught: no sign of life for hours."""
    from legjax import progress, reproduce

    monkeypatch.setattr(reproduce, "QUICK_CHART", _reproduce_sets(3))
    monkeypatch.setattr(progress, "EVERY_S", 0.0)
    caplog.set_level("INFO", logger="legjax")
    reproduce._chart(tmp_path, True, 1, {})
    lines = [m for m in caplog.messages if m.startswith("Fig. 4A (the M1 chart): ")]
    assert [m.split(": ")[1].split(" (")[0] for m in lines] == ["1/3 rows", "2/3 rows"]
