"""``legjax theory`` cubes: the sweep's schema, and held against Euler sweeps of the same
config (small grids, all three mechanisms) with ``legjax.cube.compare``."""

import numpy as np
import pytest
from conftest import drift_free_speeds

import legjax
from legjax import cli, config
from legjax.cube import compare
from legjax.theory.cube import run_theory

# Speeds where the sender never lands on its thresholds (criterion (D3), legjax.cube.drift):
# where it does (vbar = 0.5, 0.8, 1 at dt = 0.01) Euler drifts (docs/numerics.md, "Euler drift").
GRID = {"vbar": drift_free_speeds(3), "ic": {"num": 80, "start": ["retraction", "protraction"]}}


@pytest.mark.parametrize("mech,alpha", [(1, -0.6), (2, 0.25), (3, 0.5)])
def test_theory_matches_euler_on_small_grid(mech, alpha):
    """W1 <= 0.01 per slice (Euler at dt = 0.01, the paper's 50 s + 100 s window). Measured on
    the paper's grids: median 0.001-0.004, the excess at vbar = 1 is Euler drift (docs)."""
    cfg = config.from_dict({
        "network": {"mechanism": mech},
        "sweep": {**GRID, "alpha": [alpha]},
        "integrate": {"dt": 0.01, "transient": 50.0, "window": 100.0},
    })  # fmt: skip
    th, eu = run_theory(cfg), legjax.run_sweep(cfg)
    assert th.attrs["method"] == "theory" and eu.attrs["method"] == "euler"
    assert th["density"].dims == eu["density"].dims
    d = compare.distances(eu, th)
    assert float(d["w1"].max()) <= 0.01, d["w1"].values


def test_theory_cli_writes_a_cube(tmp_path, capsys):
    out = tmp_path / "t.nc"
    rc = cli.main(["theory", "configs/quickstart.toml", "-o", str(out), "-q",
                   "--set", "sweep.vbar=[0.6, 0.9]"])  # fmt: skip
    assert rc == 0 and out.is_file()
    ds = legjax.open_cube(out)
    s = ds["density"].sum("phi") * ds.attrs["bin_width"]
    assert np.allclose(s.values, 1.0)
    assert set(ds["density"].dims) == {"start", "alpha", "vbar", "phi"}
    assert cli.main(["theory", str(tmp_path / "missing.toml")]) == 2
    assert "legjax: error" in capsys.readouterr().err
