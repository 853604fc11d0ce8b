"""Cubes on disk and the command line."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import small_cfg

import legjax
from legjax import cli
from legjax.cube import io

ROOT = Path(__file__).parent.parent


@pytest.fixture(scope="module")
def cube():
    return legjax.run_sweep(
        small_cfg(sweep={"ic": {"num": 9, "start": ["retraction", "protraction"]}})
    )


def test_cube_schema(cube, tmp_path):
    path = legjax.write_cube(cube, tmp_path / "c.nc")
    ds = legjax.open_cube(path)
    assert list(ds["start"].values) == ["retraction", "protraction"]
    for name in ("phase", "resultant", "cycles", "undefined", "status", "chatter"):
        assert ds[name].dims == ("start", "alpha", "vbar", "ic"), name
    assert ds["density"].dims == ("start", "alpha", "vbar", "phi")
    assert ds["x0"].dims == ("ic",) and ds.sizes["phi"] == 134
    np.testing.assert_allclose(ds["density"].sum("phi") * ds.attrs["bin_width"], 1.0)
    p = ds["phase"].values
    assert np.all((p >= 0) & (p < 1))
    for key in ("config", "config_hash", "mechanism", "method", "dt", "dtype", "legjax_version",
                "jax_version", "backend", "created"):  # fmt: skip
        assert key in ds.attrs, key
    assert ds.attrs["method"] == "euler" and ds.attrs["dtype"] == "float64"
    assert (
        legjax.config.from_dict(__import__("tomllib").loads(ds.attrs["config"])).hash()
        == (ds.attrs["config_hash"])
    )
    np.testing.assert_array_equal(ds["phase"].values, cube["phase"].values)


def test_interrupted_write_leaves_no_file(cube, tmp_path, monkeypatch):
    target = tmp_path / "out" / "cube.nc"

    def broken(self, path, **kw):
        Path(path).write_bytes(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(type(cube), "to_netcdf", broken)
    with pytest.raises(KeyboardInterrupt):
        io.write_cube(cube, target)
    assert not target.exists()
    assert list(target.parent.iterdir()) == []


def test_cli_sweep_info_plot(tmp_path, capsys):
    out = tmp_path / "q.nc"
    rc = cli.main(["sweep", str(ROOT / "configs/quickstart.toml"), "-o", str(out), "-q",
                   "--set", "sweep.vbar.num=3", "--set", "sweep.ic.num=5"])  # fmt: skip
    assert rc == 0 and out.exists()
    assert "wrote" in capsys.readouterr().out
    ds = legjax.open_cube(out)
    assert ds.sizes["vbar"] == 3 and ds.sizes["ic"] == 5
    assert cli.main(["info", str(out)]) == 0
    assert "config_hash" in capsys.readouterr().out
    assert cli.main(["plot", str(out), "-o", str(tmp_path / "q.png")]) == 0
    assert (tmp_path / "q.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "args, needle",
    [
        (["sweep", "nope.toml"], "not found"),
        (["sweep", "{cfg}", "--set", "sweep.vbarr=3"], "sweep.vbarr"),
        (["sweep", "{bad}"], "malformed TOML"),
        (["info", "nope.nc"], "no such cube"),
        (["plot", "{cfg}"], "not a readable NetCDF4 cube"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\n")
    cfg = ROOT / "configs/quickstart.toml"
    args = [a.format(cfg=cfg, bad=bad) for a in args]
    env = {**os.environ, "LEGJAX_CPU_DEVICES": "1"}
    r = subprocess.run([sys.executable, "-m", "legjax", *args], capture_output=True, text=True,
                       env=env, cwd=tmp_path)  # fmt: skip
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr
