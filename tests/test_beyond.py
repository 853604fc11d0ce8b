"""`legjax reproduce --beyond` draws the panels of docs/beyond.md (issue 17 item 4)."""

import numpy as np

from legjax import cli, reproduce


def test_reproduce_beyond_writes_its_panels(tmp_path, monkeypatch, capsys):
    """One chart and the profiles, on tiny grids (the real lists are exercised by the docs'
    own run): every builder of beyond_panels writes a PNG and the chart its dataset, whose
    dims are the swept couplings with vbar a scalar coordinate. Catches a builder that drops
    its file, a chart whose dims are not the swept parameters, or a broken --beyond flag."""
    monkeypatch.setattr(reproduce, "BEYOND", {
        "beyond_a1a2_v05": ({"alpha1": (-1.0, 0.0), "alpha2": (0.0, 1.0)}, {"vbar": 0.5},
                            (-0.6, 0.25))})  # fmt: skip
    monkeypatch.setattr(reproduce, "PROFILES", {"M1 -0.6 + M2 0.25": {1: -0.6, 2: 0.25}})
    monkeypatch.setitem(reproduce.BEYOND_GRID, True, (3, 4, dict(nx=11, n_max=60)))
    monkeypatch.setitem(reproduce.BEYOND_NET, True,
                        dict(fig2=((0.706,), 3), two_way=((0.5,), (-0.5, 0.5), 6)))  # fmt: skip
    out = tmp_path / "b"
    assert cli.main(["reproduce", "--beyond", "--quick", "-o", str(out), "-q"]) == 0
    for name in ("beyond_a1a2_v05.png", "beyond_profiles.png", "beyond_fig2_states.png",
                 "beyond_two_way.png"):  # fmt: skip
        png = out / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 8000
    import xarray as xr

    ds = xr.open_dataset(out / "beyond_a1a2_v05.nc")
    assert ds["n_stable"].dims == ("alpha1", "alpha2") and ds["vbar"].ndim == 0
    # alpha1 = 0 (last column) is M2 alone, neutral: no stable point; alpha1 < 0, alpha2 > 0
    # holds the one stable point of multiplier -vbar (tests/theory/test_combined.py)
    assert np.all(ds["n_stable"].values[-1] == 0)
    assert np.all(ds["n_stable"].values[:-1, 1:] == 1)
    _check_network_panels(out)
    assert "wrote 4 panels" in capsys.readouterr().out


def _check_network_panels(out):
    """The network panels' datasets (docs/beyond.md "Networks"), against closed forms: at
    vbar = 0.706 the hexapod has one stable state, left-right antiphase (R3 = 1/2 by the
    mirror symmetry) with L2 and L1 on the discussion's curves vbar/(vbar+1) and
    2 vbar/(vbar+1) mod 1 (legjax.plot.density.discussion_curves, the paper's sect. 6); the
    symmetric M3 <-> M3 pair at vbar = 0.5 locks in antiphase (1/2) for alpha3 = 0.5 and in
    phase (0) for alpha3 = -0.5, where the antiphase state is the unstable one checked in
    rationals by tests/theory/test_netmap.py. Catches a panel that drops its dataset, a
    sweep run on the wrong config, grid or legs, or states mislabelled by class."""
    import xarray as xr

    fig2 = xr.open_dataset(out / "beyond_fig2_states.nc").isel(alpha=0, vbar=0)
    v = float(fig2["vbar"])
    assert int(fig2["n_stable"]) == 1 and int(fig2["n_unstable"]) == 0
    ph = fig2["phase"].isel(state=0)
    np.testing.assert_allclose(float(ph.sel(leg="R3")), 0.5, atol=1e-6)
    np.testing.assert_allclose(float(ph.sel(leg="L2")), v / (v + 1), atol=1e-6)
    np.testing.assert_allclose(float(ph.sel(leg="L1")), (2 * v / (v + 1)) % 1, atol=1e-6)
    pair = xr.open_dataset(out / "beyond_two_way_pair.nc").isel(vbar=0)
    assert list(pair["alpha"].values) == [-0.5, 0.5]
    assert list(pair["n_stable"].values) == [1, 1] and list(pair["n_unstable"].values) == [1, 0]
    stable = pair["phase"].sel(leg="L2").where(pair["classification"] == "stable")
    np.testing.assert_allclose(stable.max("state").values, [0.0, 0.5], atol=1e-6)
    assert (out / "beyond_two_way_mixed.nc").stat().st_size > 0


def test_reproduce_gallery_and_beyond_exclude_each_other(capsys):
    """Bad input: one line on stderr naming the two flags, exit status 2."""
    assert cli.main(["reproduce", "--gallery", "--beyond", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gallery" in err[0] and "--beyond" in err[0]
