"""Resumable chunked sweeps (issue 6): SIGKILL a real `legjax sweep` halfway, rerun the same
command, and get the uninterrupted cube without recomputing the finished chunks."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import legjax
from legjax import cli, config, sweep
from legjax.cube import store
from legjax.engine import simulate

CONFIG = """
[network]
mechanism = 1
[sweep]
vbar = { start = 0.3, stop = 1.0, num = 10 }
alpha = [-0.6]
ic = { num = 40, start = ["retraction"] }
[integrate]
transient = 50.0
window = 2000.0
[run]
chunk_size = 10
"""


def _same_data(a, b):
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    for name in ("config_hash", "method", "dtype"):  # config text differs in [run] only
        assert a.attrs[name] == b.attrs[name], name


def test_sigkill_then_rerun_resumes_and_matches_uninterrupted(tmp_path, monkeypatch, capsys):
    cfg_path = tmp_path / "kill.toml"
    cfg_path.write_text(CONFIG)
    out = tmp_path / "cube.nc"
    parts = store.parts_dir(out)
    proc = subprocess.Popen(
        [sys.executable, "-m", "legjax", "sweep", str(cfg_path), "-o", str(out), "-q"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while len(list(parts.glob("chunk-*.npz"))) < 3:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no chunks written in 120 s"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert not out.exists()
    before = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in parts.glob("chunk-*.npz")}
    n_chunks = json.loads((parts / "manifest.json").read_text())["n_chunks"]
    assert 3 <= len(before) < n_chunks == 40  # killed halfway, with whole chunk files only

    calls = []
    real = simulate.run_chunk
    monkeypatch.setattr(simulate, "run_chunk", lambda *a: calls.append(a[2]) or real(*a))
    capsys.readouterr()
    # no -q: the resume note is status (the legjax logger's INFO), which -q silences
    assert cli.main(["sweep", str(cfg_path), "-o", str(out), "--keep-chunks"]) == 0
    assert f"{len(before)} of 40 chunks already done" in capsys.readouterr().err
    assert len(calls) == 40 - len(before)  # only the missing chunks were computed
    cfg = config.load(cfg_path)
    finished_rows = {int(name[6:12]) * cfg.chunk_size for name in before}
    assert finished_rows.isdisjoint(calls)
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in parts.glob("chunk-*.npz")}
    assert all(after[name] == before[name] for name in before)  # not rewritten either
    assert len(after) == 40

    monkeypatch.undo()
    resumed = legjax.open_cube(out)
    assert resumed.attrs["resumed_chunks"] == len(before)
    _same_data(resumed, sweep.run_sweep(cfg))  # uninterrupted, in memory, one process


def _write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


SMALL = CONFIG.replace("window = 2000.0", "window = 60.0")


def test_changed_config_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "cube.nc"
    p = _write(tmp_path, SMALL)
    assert cli.main(["sweep", str(p), "-o", str(out), "-q"]) == 0
    assert not store.parts_dir(out).exists()  # removed once the cube is written
    capsys.readouterr()
    assert cli.main(["sweep", str(p), "-o", str(out), "-q"]) == 0
    assert "up to date" in capsys.readouterr().out
    changed = _write(tmp_path, SMALL.replace("alpha = [-0.6]", "alpha = [-0.5]"))
    assert cli.main(["sweep", str(changed), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "another config" in err and "--overwrite" in err and err.count("\n") == 1
    assert cli.main(["sweep", str(changed), "-o", str(out), "-q", "--overwrite"]) == 0
    assert legjax.open_cube(out)["alpha"].values.tolist() == [-0.5]
    # chunking settings do not change the config's identity: same cube, up to date
    capsys.readouterr()
    assert cli.main(["sweep", str(changed), "-o", str(out), "-q", "--set", "run.chunk_size=7"]) == 0
    assert "up to date" in capsys.readouterr().out


def test_leftover_chunks_of_another_config_are_refused(tmp_path, capsys):
    out = tmp_path / "cube.nc"
    cfg = config.from_dict(__import__("tomllib").loads(SMALL))
    s = store.SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size)
    assert s.n_chunks == 40 and not s.done()
    assert not s.dir.exists()  # created with its first chunk (issue 12: failed starts)
    s.write(0, {"phase": np.zeros(10)})  # a leftover chunk; refused before it is read
    other = _write(tmp_path, SMALL.replace("num = 10 }", "num = 5 }"))
    assert cli.main(["sweep", str(other), "-o", str(out), "-q"]) == 2
    assert "holds chunks of another config" in capsys.readouterr().err
    assert cli.main(["sweep", str(other), "-o", str(out), "-q", "--overwrite"]) == 0


def test_resume_keeps_the_stores_chunk_size(tmp_path):
    cfg = config.from_dict(__import__("tomllib").loads(SMALL))
    out = tmp_path / "cube.nc"
    s = store.SweepStore(out, cfg, cfg.n_runs, 25)
    lo, hi = s.bounds(0)
    state, params, _ = simulate.pair_grid(cfg)
    fn = simulate.Kernel(
        "legjax.engine.simulate", "compiled_batch", (cfg.n_transient, cfg.n_window, 0)
    )
    s.write(0, simulate.run_chunk(fn, (state, params), lo, hi, 26))  # padded: 2 devices
    again = store.SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size)  # config says 10
    assert again.chunk_size == 25 and again.resumed_from == 10 and again.done() == {0}
    _same_data(sweep.run_sweep(cfg, store=again), sweep.run_sweep(cfg))


def test_chunk_write_checks_rows(tmp_path):
    cfg = config.from_dict(__import__("tomllib").loads(SMALL))
    s = store.SweepStore(tmp_path / "c.nc", cfg, cfg.n_runs, 10)
    with pytest.raises(ValueError, match="rows"):
        s.write(0, {"phase": np.zeros(3)})
    assert not s.done() and not list(s.dir.glob("*.tmp"))


def test_auto_chunk_size_follows_max_memory():
    small = config.from_dict({"run": {"max_memory": "8MiB"}})
    large = config.from_dict({"run": {"max_memory": "1GiB"}})
    per_run = config.bytes_per_run(2, 3)
    assert small.chunk_size == 8 * 2**20 // per_run
    assert large.chunk_size == config.AUTO_CHUNK_MAX < 2**30 // per_run  # capped
    net = config.from_dict({"network": {"preset": "hexapod"}, "run": {"max_memory": "8MiB"}})
    assert net.chunk_size == 8 * 2**20 // config.bytes_per_run(6, 5) < small.chunk_size
    # exact pairs are capped higher (their run queue gains from bigger chunks), by memory too
    exact = {"integrate": {"method": "exact"}}
    large_exact = config.from_dict({**exact, "run": {"max_memory": "1GiB"}})
    assert large_exact.chunk_size == config.AUTO_CHUNK_MAX_EXACT_PAIR < 2**30 // per_run
    small_exact = config.from_dict({**exact, "run": {"max_memory": "8MiB"}})
    assert small_exact.chunk_size == small.chunk_size


def test_same_config_same_cube_and_provenance():
    """Determinism: the same config gives the same cube on the same backend, whatever the
    chunking, and the cube records what produced it."""
    cfg = config.from_dict(__import__("tomllib").loads(SMALL))
    a = sweep.run_sweep(cfg)
    b = sweep.run_sweep(config.from_dict({**cfg.data, "run": {"chunk_size": 400}}))
    _same_data(a, b)
    for key in ("config", "config_hash", "seed", "legjax_version", "jax_version",
                "numpy_version", "xarray_version", "python_version", "backend", "device_kind",
                "device_count", "executor", "created"):  # fmt: skip
        assert key in a.attrs, key
    assert a.attrs["seed"] == -1 and a.attrs["executor"] == "local"


def _build(monkeypatch, name: str) -> None:
    from legjax import _version

    monkeypatch.setattr(_version, "build_id", lambda: name)


def test_chunks_of_another_legjax_build_are_refused_unless_overwrite(tmp_path, monkeypatch,
                                                                     capsys):  # fmt: skip
    """Bug caught: a sweep interrupted under one version of the code and resumed under another
    mixed both versions' chunks into one cube, which names one ``legjax_version`` (that stays
    0.1.0 across changes). Chunks written under build "aaaa" are refused under "bbbb" in one
    line naming both and --overwrite, as is a store that recorded no build; --overwrite
    computes them again; the same build resumes (tests above)."""
    cfg = config.from_dict(__import__("tomllib").loads(SMALL))
    out, p = tmp_path / "cube.nc", _write(tmp_path, SMALL)
    _build(monkeypatch, "aaaa")
    store.SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size).write(0, {"phase": np.zeros(10)})
    assert store.SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size).done() == {0}
    _build(monkeypatch, "bbbb")
    capsys.readouterr()
    assert cli.main(["sweep", str(p), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "(build aaaa; this is build bbbb)" in err, err
    assert "--overwrite" in err
    manifest = store.parts_dir(out) / "manifest.json"
    meta = json.loads(manifest.read_text())
    del meta["legjax_build"]  # a store written before builds were recorded
    manifest.write_text(json.dumps(meta))
    with pytest.raises(store.StoreError, match="a build that did not record itself"):
        store.SweepStore(out, cfg, cfg.n_runs, cfg.chunk_size)
    assert cli.main(["sweep", str(p), "-o", str(out), "-q", "--overwrite"]) == 0
    assert legjax.open_cube(out).attrs["legjax_build"] == "bbbb"


def test_build_id_follows_the_package_sources(tmp_path):
    """``build_id`` hashes every .py file of the package it sits in: a copy of the package
    module in another folder changes its id when a source byte changes or a file is added,
    and keeps it otherwise (the reference: the same function on edited copies)."""
    import importlib.util
    import shutil

    from legjax import _version

    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    shutil.copy(_version.__file__, pkg / "_version.py")
    (pkg / "sub" / "a.py").write_text("x = 1\n")

    def build() -> str:
        spec = importlib.util.spec_from_file_location("v_copy", pkg / "_version.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)  # a fresh module: a fresh cache
        return mod.build_id()

    first = build()
    assert build() == first and len(first) == 16
    (pkg / "sub" / "a.py").write_text("x = 2\n")
    second = build()
    (pkg / "b.py").write_text("")
    assert len({first, second, build()}) == 3
