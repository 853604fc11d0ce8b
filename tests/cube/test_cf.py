"""CF-1.11 conformance of every kind of file legjax writes, and files written by legjax 0.1.

Oracles: the IOOS compliance-checker (an independent implementation of the CF rules), h5py's
raw view of the file (what any NetCDF reader sees, independent of xarray's decoding), and
cubes that legjax 0.1 wrote (tests/data/v0.1, made by ``legjax sweep``/``theory`` at commit
5e6c73c with the ``--set`` lines in tests/data/README.md), which carry 0.1's own config hash.
"""

import json
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest
from compliance_checker.runner import CheckSuite, ComplianceChecker

import legjax
from legjax import cli, config
from legjax.cube import cf, compare
from legjax.plot import plot_cube

ROOT = Path(__file__).resolve().parents[2]
V01 = ROOT / "tests" / "data" / "v0.1"
TINY = ["--set", "sweep.vbar.num=2", "--set", "sweep.ic.num=3"]
KINDS = {  # kind -> CLI arguments (output appended)
    "euler": ["sweep", "configs/quickstart.toml", *TINY],
    "exact": ["sweep", "configs/quickstart.toml", *TINY, "--set", 'integrate.method="exact"'],
    "theory": ["theory", "configs/quickstart.toml", *TINY],
    "network": ["sweep", "configs/fig2.toml", *TINY, "--set", "sweep.vbar=[0.5, 0.9]"],
    "chart": ["chart", "configs/chart_m1.toml", "--set", "chart.vbar.num=3",
              "--set", "chart.alpha.num=3", "--set", "chart.nx=11", "--set", "chart.workers=1"],
}  # fmt: skip


@pytest.fixture(scope="module")
def cubes(tmp_path_factory):
    out = tmp_path_factory.mktemp("cf")
    paths = {}
    for kind, args in KINDS.items():
        args = [a.replace("configs/", f"{ROOT}/configs/") for a in args]
        paths[kind] = out / f"{kind}.nc"
        assert cli.main([*args, "-o", str(paths[kind])]) == 0
    return paths


def _cf_report(path: Path, tmp: Path) -> dict:
    CheckSuite.load_all_available_checkers()
    report = tmp / f"{path.stem}.json"
    ComplianceChecker.run_checker(
        str(path), ["cf:1.11"], 0, "strict", output_filename=str(report), output_format="json"
    )
    return json.loads(report.read_text())["cf:1.11"]


@pytest.mark.parametrize("kind", list(KINDS))
def test_every_kind_of_file_passes_compliance_checker_cf_1_11(cubes, kind, tmp_path):
    """Catches the 0.1 defects (``_FillValue`` on coordinates and bounds, no Conventions, no
    history, variables without long_name) and any regression of them: errors and warnings."""
    r = _cf_report(cubes[kind], tmp_path)
    msgs = [m for p in ("high_priorities", "medium_priorities") for c in r[p] for m in c["msgs"]]
    assert (r["high_count"], r["medium_count"]) == (0, 0), msgs
    assert r["scored_points"] == r["possible_points"]


@pytest.mark.parametrize("kind", list(KINDS))
def test_raw_file_has_cf_metadata_on_every_variable(cubes, kind):
    """Read with h5py, not xarray: no fill value on coordinates or bounds, no variable-length
    strings, units and long_name on every variable but flags and cell bounds, the history line
    naming the verb that wrote the file."""
    with h5py.File(cubes[kind]) as f:
        assert f.attrs["Conventions"] == "CF-1.11"
        assert f.attrs["history"].split(": ", 1)[1].startswith(f"legjax {KINDS[kind][0]} ")
        for name, var in f.items():
            if not isinstance(var, h5py.Dataset) or var.attrs.get("NAME", b"").startswith(
                b"This is a netCDF dimension but not a netCDF variable"
            ):
                continue  # a bare dimension (bound, string length) holds no data
            bounds = name.endswith("_bounds")
            if var.attrs.get("CLASS") == b"DIMENSION_SCALE" or bounds:
                assert "_FillValue" not in var.attrs, name
            string = h5py.check_string_dtype(var.dtype)
            assert string is None or string.length is not None, f"{name}: vlen strings"
            flag = "flag_values" in var.attrs or var.dtype.kind in "Sb"
            assert flag or bounds or "units" in var.attrs, name  # CF 7.1: bounds need none
            assert bounds or "long_name" in var.attrs, name


def test_history_records_the_command_and_keeps_earlier_lines():
    ds = legjax.open_cube(V01 / "quickstart.nc")
    once = cf.annotate(ds, ["legjax", "sweep", "a b.toml"])
    twice = cf.annotate(once, ["legjax", "compare", "x"])
    assert once.attrs["history"].endswith("legjax sweep 'a b.toml' (legjax 0.1.0)")
    first, second = twice.attrs["history"].split("\n")
    assert "legjax compare x" in first and second == once.attrs["history"]


def test_a_cube_written_by_legjax_0_1_opens_plots_compares_and_keeps_its_hash(tmp_path):
    """Catches a schema change that 0.1 files cannot follow, and a change of the config hash
    (a resumed or "up to date" check against an old cube would break): the expected hash is
    the one legjax 0.1 stored in the file."""
    for name in ("quickstart.nc", "quickstart-theory.nc", "fig2.nc"):
        ds = legjax.open_cube(V01 / name)
        assert cf.schema_version(ds) == 1
        cfg = config.from_dict(tomllib.loads(ds.attrs["config"]))
        assert cfg.hash() == ds.attrs["config_hash"], name
        assert plot_cube(ds, tmp_path / f"{name}.png").stat().st_size > 0
    sim, th = (legjax.open_cube(V01 / n) for n in ("quickstart.nc", "quickstart-theory.nc"))
    d = compare.distances(sim, th)
    assert np.isfinite(d.w1.values).all() and d.w1.shape == (1, 1, 3)
    # rewritten by this version, it gains the CF attributes and the data stay the same
    new = legjax.open_cube(legjax.write_cube(sim, tmp_path / "new.nc"))
    assert cf.schema_version(new) == cf.SCHEMA_VERSION > 1
    np.testing.assert_array_equal(new.density.values, sim.density.values)
    assert list(new.start.values) == list(sim.start.values)
