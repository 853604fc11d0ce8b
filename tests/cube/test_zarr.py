"""zarr output (issue 15, "zarr"): `legjax sweep -o OUT.zarr` grows a store chunk by chunk
that a reader can open at any time, resumes after a kill, is up to date only when complete,
and holds the NetCDF cube's values and attributes; theory cubes write .zarr too; info, plot,
compare and ``legjax.open_cube`` read it; without zarr, .zarr is refused in one line and
NetCDF sweeps still run."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_CHART, pair_sweep_toml

import legjax
from legjax import cli, config, sweep
from legjax.cube import io, reduce, zarrstore

ROOT = Path(__file__).resolve().parents[2]


# attributes that say when and how fast a file was made, not what it holds
WHEN = {"created", "history", "wall_time_s"}


def _cfg(tmp_path, window=60.0, name="q.toml") -> Path:
    p = tmp_path / name
    p.write_text(pair_sweep_toml(window=window))
    return p


def _same_values(a, b) -> None:
    """Every variable of ``b`` in ``a`` with the same dims and values (NaNs equal)."""
    for name in b.variables:
        assert a[name].dims == b[name].dims, name
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def _same_attrs(x: dict, y: dict) -> None:
    """Attribute dicts equal: same keys, values equal as arrays (zarr keeps JSON lists where
    NetCDF gives numpy arrays; NaN equals NaN)."""
    assert set(x) == set(y), set(x) ^ set(y)
    for k in x:
        a, b = np.asarray(x[k]), np.asarray(y[k])
        if a.dtype.kind in "fc" or b.dtype.kind in "fc":
            np.testing.assert_array_equal(a.astype(float), b.astype(float), err_msg=k)
        else:
            assert a.tolist() == b.tolist(), k


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """One config written both ways: ``q.nc`` with zarr and dask.array made unimportable
    (a NetCDF sweep must never need them), and ``q.zarr``."""
    tmp = tmp_path_factory.mktemp("zarr")
    q = _cfg(tmp)
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(sys.modules, "zarr", None)
        mp.setitem(sys.modules, "dask.array", None)
        assert cli.main(["sweep", str(q), "-o", str(tmp / "q.nc"), "-q"]) == 0
    assert cli.main(["sweep", str(q), "-o", str(tmp / "q.zarr"), "-q"]) == 0
    return q, tmp / "q.nc", tmp / "q.zarr"


def test_zarr_cube_has_the_netcdf_cubes_values_and_attributes(pair):
    """Bug class: a zarr cube that differs from the NetCDF one (a variable, dim, dtype, value
    or CF attribute lost or changed on the way, string labels read back as another type). The
    NetCDF cube is the reference (compliance-checker runs on it, tests/cube/test_cf.py); the
    zarr store adds only the ``done`` mask, all 1."""
    _, nc, zr = pair
    a, b = legjax.open_cube(zr), legjax.open_cube(nc)
    assert set(a.variables) == set(b.variables) | {"done"}
    assert a["done"].values.tolist() == [1] * a.sizes["chunk"]
    _same_values(a, b)
    for name in b.variables:
        assert a[name].dtype == b[name].dtype, name
        _same_attrs(a[name].attrs, b[name].attrs)
    keep = lambda d: {k: v for k, v in d.items() if k not in WHEN}  # noqa: E731
    _same_attrs(keep(a.attrs), keep(b.attrs))
    assert a.attrs["Conventions"] == "CF-1.11" and a.attrs["resumed_chunks"] == 0
    assert isinstance(a["start"].values[0], str)


def test_info_plot_compare_read_zarr(pair, tmp_path, capsys):
    """Bug: a verb that opens its cube as NetCDF only. info names the chunks done, compare
    of the zarr and NetCDF cubes of one config finds every distance 0, plot draws it."""
    _, nc, zr = pair
    assert cli.main(["info", str(zr)]) == 0
    out = capsys.readouterr().out
    assert "chunks done: 10 of 10 (complete)" in out and "status: ok 60" in out
    assert cli.main(["compare", str(zr), str(nc)]) == 0
    out = capsys.readouterr().out
    assert "w1 over 12 of 12 slices: max 0.00000" in out
    png = tmp_path / "q.png"
    assert cli.main(["plot", str(zr), "-o", str(png), "-q"]) == 0
    assert png.stat().st_size > 0


def test_complete_store_is_up_to_date_another_config_is_refused(pair, tmp_path, capsys):
    """Bug class: the rules of tests/test_safety.py broken for stores: a complete store of
    this config is up to date; one of another config is refused in one line naming
    --overwrite (the store untouched) and replaced with it; a NetCDF cube's theory as
    .zarr, and a chart's, are written (the same writer) and read back equal to the NetCDF
    ones (string labels as ``str``)."""
    q, _, zr = pair
    capsys.readouterr()
    assert cli.main(["sweep", str(q), "-o", str(zr), "-q"]) == 0
    assert "up to date" in capsys.readouterr().out
    other = tmp_path / "o.toml"
    other.write_text(q.read_text().replace("-0.3", "-0.4"))
    assert cli.main(["sweep", str(other), "-o", str(zr), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--overwrite" in err, err
    assert legjax.open_cube(zr).attrs["config_hash"] == config.load(q).hash()
    th_z, th_n = tmp_path / "t.zarr", tmp_path / "t.nc"
    assert cli.main(["theory", str(q), "-o", str(th_z), "-q"]) == 0
    assert cli.main(["theory", str(q), "-o", str(th_n), "-q"]) == 0
    a, b = legjax.open_cube(th_z), legjax.open_cube(th_n)
    _same_values(a, b)
    assert cli.main(["theory", str(q), "-o", str(th_z), "-q"]) == 0
    assert "up to date" in capsys.readouterr().out
    assert cli.main(["sweep", str(q), "-o", str(th_z), "-q"]) == 2  # a theory store
    assert "theory (theory" in capsys.readouterr().err
    ch = tmp_path / "c.toml"
    ch.write_text(TINY_CHART)
    for out in ("c.zarr", "c.nc"):
        assert cli.main(["chart", str(ch), "-o", str(tmp_path / out), "-q"]) == 0
    a, b = legjax.open_cube(tmp_path / "c.zarr"), legjax.open_cube(tmp_path / "c.nc")
    _same_values(a, b)
    assert a["signatures"].dtype == b["signatures"].dtype == object


def test_without_zarr_a_zarr_output_is_one_line(tmp_path, capsys, monkeypatch):
    """Bug: a missing optional package showing as a traceback, or after work was done. Every
    verb that writes or reads .zarr stops at once, exit 2, one line naming the extra."""
    monkeypatch.setitem(sys.modules, "zarr", None)
    q = _cfg(tmp_path)
    for argv in (["sweep", str(q), "-o", str(tmp_path / "x.zarr")],
                 ["theory", str(q), "-o", str(tmp_path / "t.zarr")]):  # fmt: skip
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "pip install 'legjax[zarr]'" in err, err
    (tmp_path / "y.zarr").mkdir()
    assert cli.main(["info", str(tmp_path / "y.zarr")]) == 2
    assert "legjax[zarr]" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.toml", "y.zarr"]


def _synthetic(rows: int, legs: int, seed: int) -> dict[str, np.ndarray]:
    """Engine results of ``rows`` runs of ``legs`` legs with random phases and cycle counts
    (so some phases are undefined)."""
    rng = np.random.default_rng(seed)
    phased = (rows, legs - 1)
    return {"phase": rng.uniform(0, 1, phased), "resultant": rng.uniform(0, 1, phased),
            "cycles": rng.integers(0, 3, phased), "undefined": np.zeros(phased, "i8"),
            "chatter": np.zeros(rows, "i8"), "x": np.zeros((rows, legs))}  # fmt: skip


NET = {"preset": "custom", "legs": ["front", "middle", "hind"], "reference": "hind",
       "couplings": [{"mechanism": 1, "from": "hind", "to": "middle", "alpha": -0.6},
                     {"mechanism": 2, "from": "middle", "to": "front", "alpha": 0.25}]}  # fmt: skip


@pytest.mark.parametrize("net, chunk_size", [(False, 3), (False, 10), (True, 4)])
def test_store_densities_appear_exactly_when_their_slices_are_done(tmp_path, net, chunk_size):
    """Bug class: a slice's density written from part of its runs, never written, or written
    into another slice, when chunks straddle slices (7 runs per pair slice: chunks of 3 split
    every slice over 3 chunks, of 10 over 2; a network's 6 runs per slice in chunks of 4) and
    finish in any order (a Dask executor's). Chunks of synthetic results are written in a
    shuffled order; after each, every slice all of whose chunks are done must hold the
    density of all its runs at once (``io.make_cube`` on the whole result, the reference),
    every other slice NaN; the finished store equals the reference in every variable."""
    ic = {"num": 6} if net else {"num": 7, "start": ["retraction"]}
    grid = {"vbar": [0.5, 0.7, 0.9], "alpha": [-0.6], "ic": ic}
    cfg = config.from_dict({"sweep": grid, "run": {"chunk_size": chunk_size},
                            **({"network": NET} if net else {})})  # fmt: skip
    store = zarrstore.ZarrSweepStore(tmp_path / "s.zarr", cfg, cfg.n_runs, chunk_size)
    store.create()
    results = _synthetic(cfg.n_runs, 3 if net else 2, 5)
    ref = io.make_cube(cfg, results, cfg.grid_shape)
    n_ic = cfg.grid_shape[-1]
    order = np.random.default_rng(1).permutation(store.n_chunks)
    for i, k in enumerate(order):
        lo, hi = store.bounds(k)
        store.write(int(k), {f: a[lo:hi] for f, a in results.items()})
        done = set(order[: i + 1].tolist())
        n_slices = cfg.n_runs // n_ic
        with zarrstore.open_zarr(store.path) as ds:  # as a reader would, while it grows
            dens = ds["density"].values.reshape(n_slices, -1)
        want = ref["density"].values.reshape(n_slices, -1)
        for j in range(n_slices):
            chunks = set(range(j * n_ic // chunk_size, ((j + 1) * n_ic - 1) // chunk_size + 1))
            if chunks <= done:
                np.testing.assert_array_equal(dens[j], want[j], err_msg=f"slice {j}")
            else:
                assert np.isnan(dens[j]).all(), f"slice {j} before its chunks {chunks}"
        assert zarrstore.is_partial(store.path) == (i + 1 < store.n_chunks)
    _, counts = store.finish({"wall_time_s": 1.0})
    want_counts = np.bincount(ref["status"].values.ravel(), minlength=len(reduce.STATUS))
    np.testing.assert_array_equal(counts, want_counts)
    _same_values(legjax.open_cube(store.path), ref)


def test_kill_after_the_first_chunk_then_rerun_equals_a_one_shot_run(tmp_path, capsys):
    """Bug class: a partial store unreadable, trusted as up to date, or resumed into a cube
    that differs from an uninterrupted one. A real `legjax sweep -o q.zarr` is SIGKILLed as
    soon as a reader sees its first chunk done; the partial store opens, with the runs of
    done chunks equal to the uninterrupted in-memory run (``sweep.run_sweep``, assembled by
    ``io.make_cube``) and every density that of all its runs or NaN, and info counts the
    statuses of those runs only (not the 0 fill of the others); the rerun resumes
    (never "up to date") and ends equal to the in-memory run in every value and coordinate."""
    q = _cfg(tmp_path, window=600.0)
    out = tmp_path / "q.zarr"
    cfg = config.load(q)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "legjax", "sweep", str(q), "-o", str(out), "-q"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=ROOT,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    # the mask's zarr chunk file appears with the first done chunk (zarr stores no chunk that
    # holds only the fill value): a cheap poll, so the kill lands right after that chunk
    while proc.poll() is None and not (out / "done" / "0").exists():
        assert time.monotonic() < deadline, "no chunk done in 120 s"
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    ref = sweep.run_sweep(cfg)
    part = legjax.open_cube(out)
    done = np.flatnonzero(part["done"].values)
    assert 1 <= len(done) < part.sizes["chunk"], "the kill came too late to test a resume"
    flat = part["phase"].values.ravel()
    for k in done:
        lo, hi = k * cfg.chunk_size, min((k + 1) * cfg.chunk_size, cfg.n_runs)
        np.testing.assert_array_equal(flat[lo:hi], ref["phase"].values.ravel()[lo:hi])
    dens = part["density"].values.reshape(-1, part.sizes["phi"])
    want = ref["density"].values.reshape(-1, part.sizes["phi"])
    for j in range(len(dens)):
        assert np.isnan(dens[j]).all() or np.array_equal(dens[j], want[j], equal_nan=True), j
    capsys.readouterr()
    assert cli.main(["info", str(out)]) == 0  # counts the statuses of finished runs only
    info = capsys.readouterr().out
    mine = np.concatenate([ref["status"].values.ravel()[k * 6 : (k + 1) * 6] for k in done])
    counts = np.bincount(mine, minlength=len(reduce.STATUS))
    assert f"chunks done: {len(done)} of 10 (partial" in info
    shown = ", ".join(f"{n} {c}" for n, c in zip(reduce.STATUS, counts, strict=True))
    assert f"status: {shown}" in info
    assert cli.main(["sweep", str(q), "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "up to date" not in captured.out and "resuming" in captured.err
    whole = legjax.open_cube(out)
    _same_values(whole, ref)
    assert whole["done"].values.all() and whole.attrs["resumed_chunks"] == len(done)
    assert len(whole.attrs["history"].splitlines()) == 2  # the killed run's and the rerun's
    assert sorted(p.name for p in tmp_path.iterdir()) == ["q.toml", "q.zarr"]


def test_a_zarr_store_of_another_legjax_build_is_refused(tmp_path, monkeypatch):
    """The zarr store (the cube itself, its attributes recording the build) refuses to resume
    under another build, as the NetCDF chunk store does (tests/cube/test_store.py)."""
    from legjax import _version
    from legjax.cube.store import StoreError

    cfg = config.from_dict(__import__("tomllib").loads(pair_sweep_toml()))
    out = tmp_path / "s.zarr"
    monkeypatch.setattr(_version, "build_id", lambda: "aaaa")
    zarrstore.ZarrSweepStore(out, cfg, cfg.n_runs, cfg.chunk_size).create()
    assert zarrstore.ZarrSweepStore(out, cfg, cfg.n_runs, cfg.chunk_size).done() == set()
    monkeypatch.setattr(_version, "build_id", lambda: "bbbb")
    with pytest.raises(StoreError, match=r"another legjax \(build aaaa; this is build bbbb\)"):
        zarrstore.ZarrSweepStore(out, cfg, cfg.n_runs, cfg.chunk_size)


def test_plot_of_a_growing_store_says_it_is_partial(tmp_path, capsys):
    """Bug caught: ``legjax plot`` of a store still growing (or stopped part way) drew its
    unfinished slices (density NaN) black, as zero density, with nothing saying so: the plot
    of a partial sweep read as a finished one. It warns, naming the chunks done; a complete
    store plots without the warning."""
    grid = {"vbar": [0.5, 0.7, 0.9], "alpha": [-0.6], "ic": {"num": 7, "start": ["retraction"]}}
    cfg = config.from_dict({"sweep": grid, "run": {"chunk_size": 10}})
    store = zarrstore.ZarrSweepStore(tmp_path / "s.zarr", cfg, cfg.n_runs, 10)
    store.create()
    results = _synthetic(cfg.n_runs, 2, 5)
    lo, hi = store.bounds(0)
    store.write(0, {f: a[lo:hi] for f, a in results.items()})  # 1 of 3 chunks
    assert cli.main(["plot", str(store.path), "-o", str(tmp_path / "p.png")]) == 0
    err = capsys.readouterr().err
    assert "chunks done: 1 of 3 (partial" in err and "drawn empty" in err
    for k in (1, 2):
        lo, hi = store.bounds(k)
        store.write(k, {f: a[lo:hi] for f, a in results.items()})
    store.finish({"wall_time_s": 1.0})
    assert cli.main(["plot", str(store.path), "-o", str(tmp_path / "p.png")]) == 0
    assert "partial" not in capsys.readouterr().err
