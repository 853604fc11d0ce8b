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
    out = tmp_path / "b"
    assert cli.main(["reproduce", "--beyond", "--quick", "-o", str(out), "-q"]) == 0
    for name in ("beyond_a1a2_v05.png", "beyond_profiles.png"):
        png = out / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 8000
    import xarray as xr

    ds = xr.open_dataset(out / "beyond_a1a2_v05.nc")
    assert ds["n_stable"].dims == ("alpha1", "alpha2") and ds["vbar"].ndim == 0
    # alpha1 = 0 (last column) is M2 alone, neutral: no stable point; alpha1 < 0, alpha2 > 0
    # holds the one stable point of multiplier -vbar (tests/theory/test_combined.py)
    assert np.all(ds["n_stable"].values[-1] == 0)
    assert np.all(ds["n_stable"].values[:-1, 1:] == 1)
    assert "wrote 2 panels" in capsys.readouterr().out


def test_reproduce_gallery_and_beyond_exclude_each_other(capsys):
    """Bad input: one line on stderr naming the two flags, exit status 2."""
    assert cli.main(["reproduce", "--gallery", "--beyond", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gallery" in err[0] and "--beyond" in err[0]
