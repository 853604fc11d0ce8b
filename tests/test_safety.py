"""No silent data loss, bounded resources, nothing left behind (issue 12, items 2 and 3).

Every verb that writes a cube or chart (sweep, theory, chart) calls the output "up to date"
only when its kind, method and config hash all match; anything else is refused in one line
naming --overwrite (exit 2, file untouched). Two writers of one output: the second is refused
(OUT.lock). A failed start leaves nothing; a sweep that cannot fit on the disk is refused
before any work; --dry-run writes nothing.
"""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_CHART

import legjax
from legjax import cli, config, sweep
from legjax.cube import store
from legjax.engine import simulate

ROOT = Path(__file__).resolve().parents[1]

# vbar >= 0.5: the slowest cycle is 2 + 2 / 0.5 = 6 time units, inside the window.
SWEEP = """
[sweep]
vbar = [0.5, 0.9]
alpha = [-0.6]
ic = { num = 6, start = ["retraction"] }
[integrate]
transient = 0.0
window = 10.0
[run]
chunk_size = 4
"""


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _cfg(tmp_path, text=SWEEP, name="q.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _refused(capsys, needle="--overwrite") -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("legjax: error:"), err
    assert needle in err, err
    return err


def test_theory_and_sweep_never_replace_each_other(tmp_path, capsys):
    """Bug: a theory cube has its sweep's config hash, so `legjax theory q.toml -o q.nc`
    replaced the Euler cube silently and a later `legjax sweep` called the theory cube up to
    date. Kind and method now enter the comparison."""
    q, out = _cfg(tmp_path), tmp_path / "q.nc"
    assert cli.main(["sweep", str(q), "-o", str(out), "-q"]) == 0
    before = _digest(out)
    capsys.readouterr()
    assert cli.main(["theory", str(q), "-o", str(out), "-q"]) == 2
    assert "sweep (euler" in _refused(capsys)
    assert _digest(out) == before  # untouched
    assert cli.main(["sweep", str(q), "-o", str(out), "-q"]) == 0
    assert "up to date" in capsys.readouterr().out
    # --overwrite replaces it; then the sweep refuses the theory cube instead of trusting it
    assert cli.main(["theory", str(q), "-o", str(out), "-q", "--overwrite"]) == 0
    assert legjax.open_cube(out).attrs["method"] == "theory"
    capsys.readouterr()
    assert cli.main(["theory", str(q), "-o", str(out), "-q"]) == 0
    assert "up to date" in capsys.readouterr().out
    assert cli.main(["sweep", str(q), "-o", str(out), "-q"]) == 2
    assert "theory (theory" in _refused(capsys)
    assert legjax.open_cube(out).attrs["method"] == "theory"


def test_method_and_config_changes_are_refused(tmp_path, capsys):
    """Bug class: an output of another method or config called up to date, or replaced.
    An exact sweep over an Euler cube of the same grid, and a changed config, are refused.
    (Also: after its first chunk a sweep logs, at INFO on stderr, the time the other runs
    should take; -q would silence it.)"""
    q, out = _cfg(tmp_path), tmp_path / "q.nc"
    assert cli.main(["sweep", str(q), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "first chunk: 4 runs" in err and "for the other 8 runs" in err
    before = _digest(out)
    exact = _cfg(tmp_path, SWEEP.replace("[integrate]", '[integrate]\nmethod = "exact"'), "e.toml")
    assert cli.main(["sweep", str(exact), "-o", str(out), "-q"]) == 2
    _refused(capsys)
    theory_cfg = _cfg(tmp_path, SWEEP.replace("-0.6", "-0.5"), "t.toml")
    assert cli.main(["theory", str(theory_cfg), "-o", str(out), "-q"]) == 2
    _refused(capsys)
    assert _digest(out) == before


def test_chart_and_cubes_on_one_path(tmp_path, capsys):
    """Bug: `legjax chart -o X` replaced any X without a word. A chart over a sweep cube, a
    sweep over a chart and a chart of another config are refused; the same chart is up to
    date, whatever its worker count (how, not what)."""
    ch, q, out = _cfg(tmp_path, TINY_CHART, "c.toml"), _cfg(tmp_path), tmp_path / "x.nc"
    assert cli.main(["chart", str(ch), "-o", str(out), "-q"]) == 0
    before = _digest(out)
    capsys.readouterr()
    assert cli.main(["chart", str(ch), "-o", str(out), "-q", "--set", "chart.workers=2"]) == 0
    assert "up to date" in capsys.readouterr().out
    assert cli.main(["chart", str(ch), "-o", str(out), "-q", "--set", "chart.nx=13"]) == 2
    _refused(capsys)
    assert cli.main(["sweep", str(q), "-o", str(out), "-q"]) == 2
    assert "chart" in _refused(capsys)
    assert _digest(out) == before
    other = tmp_path / "s.nc"
    assert cli.main(["sweep", str(q), "-o", str(other), "-q"]) == 0
    capsys.readouterr()
    assert cli.main(["chart", str(ch), "-o", str(other), "-q"]) == 2
    _refused(capsys)


def test_a_file_that_is_no_cube_is_refused(tmp_path, capsys):
    """Bug class: an unrelated file at -o overwritten by a sweep."""
    out = tmp_path / "notes.nc"
    out.write_text("my notes\n")
    assert cli.main(["sweep", str(_cfg(tmp_path)), "-o", str(out), "-q"]) == 2
    assert "no legjax cube" in _refused(capsys)
    assert out.read_text() == "my notes\n"


def _popen_sweep(cfg_path, out):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "legjax", "sweep", str(cfg_path), "-o", str(out), "-q"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=ROOT,
    )  # fmt: skip


def test_concurrent_writers_second_is_refused(tmp_path):
    """Bug: two `legjax sweep -o X` at once interleaved their chunks and cubes. While one
    process (this one) holds OUT.lock, a second, real process is refused at once (exit 2,
    one line) and writes nothing."""
    slow = _cfg(tmp_path, SWEEP, "slow.toml")
    out = tmp_path / "x.nc"
    with store.output_lock(out):
        second = _popen_sweep(slow, out)
        _, err = second.communicate(timeout=120)
    assert second.returncode == 2, err
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and "another process" in lines[0], lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["slow.toml"]
    # a lock left by a SIGKILLed holder blocks nothing: tests/test_interrupt.py


def test_failed_start_leaves_nothing(tmp_path, monkeypatch):
    """Bug: a sweep that died in its set-up left a manifest.json (14 MB) behind. An error
    before the first chunk is stored leaves no manifest, no chunk folder, no lock, no
    partial cube and no folder made for the output."""

    def broken(*a, **k):
        raise RuntimeError("engine failed")

    monkeypatch.setattr(simulate, "run_chunk", broken)
    out = tmp_path / "new" / "deeper" / "x.nc"
    with pytest.raises(RuntimeError, match="engine failed"):
        cli.main(["sweep", str(_cfg(tmp_path)), "-o", str(out), "-q"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.toml"]


def test_sweep_that_cannot_fit_on_disk_is_refused_first(tmp_path, capsys, monkeypatch):
    """Bug: `--set sweep.vbar.num=100000 --set sweep.ic.num=100000` died in the grid set-up
    with a numpy MemoryError traceback. Now, before any work, the 2e10-run sweep is refused
    in one line with the figures, and nothing is written. Also with little free disk."""
    q, out = _cfg(tmp_path), tmp_path / "x.nc"
    huge = ["--set", "sweep.vbar={start=0.5, stop=1.0, num=100000}",
            "--set", "sweep.ic={num=100000}"]  # fmt: skip
    assert cli.main(["sweep", str(q), "-o", str(out), "-q", *huge]) == 2
    err = _refused(capsys, "of disk")
    assert "TB" in err and "free" in err
    monkeypatch.setattr(cli, "_free_disk", lambda out: 1000)
    assert cli.main(["sweep", str(q), "-o", str(out), "-q"]) == 2
    assert "1.0 KB is free" in _refused(capsys, "of disk")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.toml"]


def test_dry_run_counts_runs_and_writes_nothing(tmp_path, capsys):
    """Bug class: no way to see what a sweep will cost before it starts. --dry-run prints
    the run count (brute count: 2 starts x 3 alphas x 100000 vbar x 100000 ic = 6e10) and
    the estimates, exits 0, and writes nothing, in a moment and without allocating the
    grid."""
    q = _cfg(tmp_path)
    args = ["sweep", str(q), "-o", str(tmp_path / "x.nc"), "--dry-run",
            "--set", "sweep.vbar={start=0.5, stop=1.0, num=100000}",
            "--set", "sweep.alpha=[-0.6, -0.3, -0.1]",
            "--set", 'sweep.ic={num=100000, start=["retraction", "protraction"]}']  # fmt: skip
    assert cli.main(args) == 0
    text = capsys.readouterr().out
    assert f"{2 * 3 * 100000 * 100000:,} runs" in text
    assert "memory" in text and "disk" in text and "nothing was written" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.toml"]


def test_estimate_bounds_the_real_cube(tmp_path):
    """The cube-size estimate is an upper bound of the file actually written, and within a
    factor 2 of it once the runs dominate (6,000 runs: bug class, an estimate that
    misses a variable or counts bytes per run wrongly)."""
    big = (
        SWEEP.replace("ic = { num = 6,", "ic = { num = 500,")
        .replace('start = ["retraction"]', 'start = ["retraction", "protraction"]')
        .replace("chunk_size = 4", "chunk_size = 5000")
    )
    q, out = _cfg(tmp_path, big.replace("alpha = [-0.6]", "alpha = [-0.6, -0.4, -0.2]")), None
    cfg = config.load(q)
    out = tmp_path / "x.nc"
    assert cli.main(["sweep", str(q), "-o", str(out), "-q"]) == 0
    est = sweep.estimate(cfg)
    assert est.runs == 2 * 3 * 2 * 500
    size = out.stat().st_size
    assert size <= est.cube <= 2 * size, (size, est.cube)


def test_streamed_cube_equals_in_memory_cube_across_uneven_chunks(tmp_path):
    """Bug class: the region-by-region writer misplacing rows that straddle slice or grid
    boundaries. Chunks of 4 runs over slices of 6 (so chunks straddle slices) give the
    in-memory make_cube's values and coordinates exactly."""
    text = SWEEP.replace("alpha = [-0.6]", "alpha = [-0.6, -0.3]").replace(
        'start = ["retraction"]', 'start = ["retraction", "protraction"]'
    )
    cfg = config.load(_cfg(tmp_path, text))
    out = tmp_path / "x.nc"
    s = store.SweepStore(out, cfg, cfg.n_runs, 4)
    sweep.write_sweep(cfg, out, s)
    legjax.write_cube(sweep.run_sweep(cfg), tmp_path / "m.nc")
    a, b = legjax.open_cube(out), legjax.open_cube(tmp_path / "m.nc")
    assert set(a.variables) == set(b.variables)
    for name in a.variables:
        assert a[name].dims == b[name].dims, name
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_slabs_cover_every_flat_range():
    """The hyperslab decomposition behind region writes: for every range of a 3 x 4 x 5
    grid, the slabs select exactly the flat rows lo:hi in order (brute force over numpy's
    own flat indexing)."""
    from legjax.cube.io import slabs

    shape = (3, 4, 5)
    flat = np.arange(60).reshape(shape)
    for lo in range(60):
        for hi in range(lo + 1, 61):
            got = np.concatenate([flat[idx].ravel() for idx, _, _ in slabs(shape, lo, hi)])
            np.testing.assert_array_equal(got, np.arange(lo, hi))
