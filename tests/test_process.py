"""legjax and the user's process (issue 12, items 4 and 5): importing legjax changes no
global state, float64 stays legjax's default (scoped to its own calls, in any thread and on
Dask workers), float32 stays selectable, and result files honour the umask.

The global-state checks run in a fresh interpreter (a subprocess): this test process has
imported jax long ago. One script does every in-Python run, so the interpreter, jax and the
LocalCluster start once.
"""

import json
import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import legjax
from legjax.cube import io, store

ROOT = Path(__file__).parent.parent
# A tiny pair sweep: 2 starts x 2 speeds x 5 ICs, 6000 steps (the slowest cycle is 6 long).
SETS = ["sweep.vbar=[0.5, 0.9]", "sweep.ic.num=5", "integrate.transient=20.0",
        "integrate.window=40.0"]  # fmt: skip
CONFIG = ROOT / "configs" / "quickstart.toml"

SCRIPT = """
import json, os, sys, threading

out = sys.argv[1]
sets = json.loads(sys.argv[2])
state = {"jax_before": "jax" in sys.modules}
import legjax
state["jax_after_legjax"] = "jax" in sys.modules
import jax
import jax.numpy as jnp

state["x64_after_import"] = bool(jax.config.jax_enable_x64)
state["xla_flags_after_import"] = os.environ.get("XLA_FLAGS")
state["num_cpu_devices"] = jax.config.jax_num_cpu_devices
cfg = legjax.load_config(sys.argv[3], sets)


def main():
    import numpy as np

    ds = legjax.run_sweep(cfg)
    state["numpy_results"] = all(type(v.data) is np.ndarray for v in ds.variables.values())
    legjax.write_cube(ds, out + "/local.nc")
    state["x64_after_sweep"] = bool(jax.config.jax_enable_x64)
    state["user_default_dtype"] = str(jnp.zeros(1).dtype)
    box = {}
    t = threading.Thread(target=lambda: box.update(ds=legjax.run_sweep(cfg)))
    t.start()
    t.join()
    legjax.write_cube(box["ds"], out + "/thread.nc")
    f32 = legjax.load_config(sys.argv[3], [*sets, 'integrate.dtype="float32"'])
    legjax.write_cube(legjax.run_sweep(f32), out + "/float32.nc")
    from legjax import cluster

    dask = legjax.run_sweep(cfg, executor=cluster.DaskExecutor("", workers=1))
    legjax.write_cube(dask, out + "/dask.nc")
    state["x64_at_end"] = bool(jax.config.jax_enable_x64)
    state["xla_flags_at_end"] = os.environ.get("XLA_FLAGS")
    print(json.dumps(state))


if __name__ == "__main__":  # LocalCluster workers re-import this file
    main()
"""


def _clean_env():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_ENABLE_X64")}
    env.pop("LEGJAX_CPU_DEVICES", None)
    return env


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """(state, folder): the fresh interpreter's observations and its cubes, plus the CLI's
    cube of the same config (``cli.nc``, written under umask 027)."""
    tmp = tmp_path_factory.mktemp("process")
    script = tmp / "fresh.py"
    script.write_text(textwrap.dedent(SCRIPT))
    env = _clean_env()
    r = subprocess.run([sys.executable, str(script), str(tmp), json.dumps(SETS), str(CONFIG)],
                       capture_output=True, text=True, env=env, cwd=tmp, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    sets = [a for s in SETS for a in ("--set", s)]
    c = subprocess.run([sys.executable, "-m", "legjax", "sweep", str(CONFIG), *sets, "-q",
                        "-o", str(tmp / "cli.nc")], capture_output=True, text=True, env=env,
                       cwd=tmp, timeout=300, umask=0o027)  # fmt: skip
    assert c.returncode == 0, c.stderr
    return json.loads(r.stdout.strip().splitlines()[-1]), tmp


def _same_data(a: xr.Dataset, b: xr.Dataset):
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_import_changes_no_global_state(fresh):
    """The bug: ``import legjax`` turned on jax_enable_x64 for all the user's JAX code and
    appended --xla_force_host_platform_device_count to an unset XLA_FLAGS. Expected: JAX's
    own defaults (x64 off, XLA_FLAGS unset, no device count), before and after a sweep."""
    state, _ = fresh
    assert state["jax_before"] is False
    assert state["x64_after_import"] is False
    assert state["xla_flags_after_import"] is None
    assert state["num_cpu_devices"] in (None, -1)  # jax's "not set"
    assert state["x64_after_sweep"] is False and state["x64_at_end"] is False
    assert state["xla_flags_at_end"] is None
    # the user's own arrays keep JAX's default precision after legjax computed in float64,
    # and the cube holds numpy arrays (a float64 jax array would turn float32 in user code)
    assert state["user_default_dtype"] == "float32"
    assert state["numpy_results"] is True


def test_python_sweep_is_float64_and_equals_the_cli(fresh):
    """The trap of scoping x64: a run outside the scope silently computes in float32. The
    cube from Python (this thread, another thread: the scope is thread-local) must be the
    CLI's float64 cube bit for bit (the CLI shards over one device per core, Python over
    one: a run's arithmetic does not depend on it)."""
    _, tmp = fresh
    cli = legjax.open_cube(tmp / "cli.nc")
    assert cli.attrs["dtype"] == "float64" and cli["phase"].dtype == np.float64
    assert cli.attrs["device_count"] == (os.cpu_count() or 1)  # cli.main split the host
    for name in ("local.nc", "thread.nc"):
        ds = legjax.open_cube(tmp / name)
        assert ds["phase"].dtype == np.float64, name
        assert ds.attrs["device_count"] == 1, name  # import legjax split nothing
        _same_data(ds, cli)


def test_dask_worker_sweep_is_float64_and_equals_the_cli(fresh):
    """The Dask workers relied on the import side effect for x64: each task must enter the
    scope itself (``simulate.run_chunk``), or the worker computes in float32 and the cube
    differs from the CLI's."""
    _, tmp = fresh
    ds = legjax.open_cube(tmp / "dask.nc")
    _same_data(ds, legjax.open_cube(tmp / "cli.nc"))


def test_float32_still_selectable_and_recorded(fresh):
    """integrate.dtype = "float32" inside legjax's x64 scope must still integrate in float32
    (explicit dtypes) and say so in the cube; the values differ from float64's (a float32
    run of 6000 steps cannot reproduce float64's positions bit for bit; the neutral
    stability amplifies the difference to phase shifts of up to ~0.08 cycles,
    docs/scale.md, so only "same statuses" is asserted beyond that)."""
    _, tmp = fresh
    f32, f64 = legjax.open_cube(tmp / "float32.nc"), legjax.open_cube(tmp / "cli.nc")
    assert f32.attrs["dtype"] == "float32"
    assert f32["phase"].dtype == np.float32 and f32["resultant"].dtype == np.float32
    assert not np.array_equal(f32["phase"].values, f64["phase"].values)
    np.testing.assert_array_equal(f32["status"].values, f64["status"].values)


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_result_files_honour_the_umask(umask, tmp_path):
    """The bug: cubes and chunk files came from ``mkstemp`` with mode 0600, unreadable to
    the group whatever the umask. Expected: the mode of a file the user creates with
    ``open`` under the same umask (POSIX: 0666 & ~umask), as PNGs get."""
    cube = xr.Dataset({"v": ("x", np.arange(3.0))})
    old = os.umask(umask)
    try:
        (tmp_path / "plain").write_text("")  # the oracle: an ordinary file
        io.write_cube(cube, tmp_path / "c.nc")
        cfg = legjax.load_config(CONFIG, SETS)
        st = store.SweepStore(tmp_path / "s.nc", cfg, 4, 2)
        st.write(0, {"x": np.zeros(2)})
    finally:
        os.umask(old)
    want = stat.S_IMODE((tmp_path / "plain").stat().st_mode)
    assert want == 0o666 & ~umask
    for p in (tmp_path / "c.nc", st.path(0), st.dir / "manifest.json"):
        assert stat.S_IMODE(p.stat().st_mode) == want, p
    assert not list(tmp_path.glob(".*.tmp")) and not list(st.dir.glob(".*.tmp"))


def test_cli_cube_honours_the_umask(fresh):
    """End to end: ``legjax sweep`` under umask 027 (the fixture's CLI run) writes a 0640
    cube (was 0600)."""
    _, tmp = fresh
    assert stat.S_IMODE((tmp / "cli.nc").stat().st_mode) == 0o640
