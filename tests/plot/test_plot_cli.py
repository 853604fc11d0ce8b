"""``legjax plot`` (issue 15): one panel per alpha with one grey scale, slice selection, a
colour bar on every density image, and one-line errors for bad input."""

import matplotlib
import numpy as np
import pytest
import xarray as xr

from legjax import cli
from legjax.cube.io import CubeError
from legjax.plot import density

matplotlib.use("Agg")


def _cube(alphas=(0.1, 0.25, 0.5), starts=("retraction", "protraction"), nv=6, scale=1.0):
    """A small synthetic pair cube: density(start, alpha, vbar, phi) with one bright bin per
    slice whose height is ``scale`` x (alpha index + 1), so the panels' maxima differ."""
    phi = (np.arange(40) + 0.5) / 40
    d = np.zeros((len(starts), len(alphas), nv, len(phi)))
    for j in range(len(alphas)):
        d[:, j, :, 5 + j] = scale * (j + 1)
    return xr.Dataset(
        {"density": (("start", "alpha", "vbar", "phi"), d), "x0": (("ic",), np.zeros(3))},
        coords={"start": list(starts), "alpha": list(alphas),
                "vbar": np.linspace(0.1, 1.0, nv), "phi": phi},
        attrs={"mechanism": 2, "method": "euler", "dt": 0.01},
    )  # fmt: skip


@pytest.fixture
def figs(monkeypatch):
    """The figures ``plot_cube`` draws, kept open instead of saved."""
    got = []
    monkeypatch.setattr(density, "_save", lambda fig, out: got.append(fig) or out)
    return got


def _images(fig):
    return [(ax, m) for ax in fig.axes for m in ax.collections if hasattr(m, "get_clim")
            and ax.get_label() != "<colorbar>"]  # fmt: skip


def test_one_panel_per_alpha_and_start_with_one_scale(figs):
    """Catches the old behaviour (only the first alpha drawn) and per-panel scales that make
    facets incomparable: 3 alphas x 2 starts give 6 images sharing one colour limit and one
    colour bar; the shared top is the 0.99 quantile of all positive densities (numpy)."""
    ds = _cube()
    density.plot_cube(ds, "unused.png")
    (fig,) = figs
    ims = _images(fig)
    assert len(ims) == 6
    assert len({m.get_clim() for _, m in ims}) == 1
    d = ds["density"].values
    assert ims[0][1].get_clim()[1] == pytest.approx(np.quantile(d[d > 0], 0.99))
    assert sum(ax.get_label() == "<colorbar>" for ax in fig.axes) == 1
    for ax, _ in ims:  # axis labels with units
        assert "cycles" in ax.get_ylabel() and "speed" in ax.get_xlabel()


def test_select_picks_nearest_alpha_and_named_start(figs):
    """--alpha 0.26 is the grid's 0.25 (nearest within half a step), --start one family:
    one panel; catches selection by position instead of value."""
    sub = density.select(_cube(), alpha=[0.26], start=["protraction"])
    assert sub["alpha"].values.tolist() == [0.25]
    assert sub["start"].values.tolist() == ["protraction"]
    density.plot_cube(sub, "unused.png")
    assert len(_images(figs[0])) == 1
    assert density.select(_cube(), alpha=[0.1, 0.1])["alpha"].size == 1  # named twice: once


@pytest.mark.parametrize("kw, says", [
    ({"alpha": [7.0]}, "alpha 7 is not in the cube"),
    ({"leg": ["L1"]}, "no leg axis"),
    ({"start": ["sideways"]}, "start 'sideways' is not in the cube"),
])  # fmt: skip
def test_select_rejects_what_the_cube_lacks(kw, says):
    with pytest.raises(CubeError, match=says):
        density.select(_cube(), **kw)


def test_cli_plot_selection_and_bad_input(tmp_path, capsys):
    """End to end: a selection writes a PNG; a non-image -o (it used to write a PNG named
    x.nc), an alpha not in the cube and more than 3 speeds exit 2 with one line on stderr."""
    path = tmp_path / "c.nc"
    _cube().to_netcdf(path, engine="h5netcdf")
    out = tmp_path / "sel.png"
    assert cli.main(["plot", str(path), "--alpha", "0.1,0.5", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    for argv in (["-o", str(tmp_path / "x.nc")], ["--alpha", "7"], ["--vbar", "0.1,0.2,0.3,0.4"]):
        assert cli.main(["plot", str(path), *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("legjax: error:") and err.count("\n") == 1, err
    assert not (tmp_path / "x.nc").exists()
    # a negative value is read as a value, not as an option (argparse < 3.13 would refuse it)
    assert cli.main(["plot", str(path), "--alpha", "-0.6"]) == 2
    assert "alpha -0.6 is not in the cube" in capsys.readouterr().err


def test_theory_cube_without_ic_plots(figs):
    """A theory cube has no ``ic`` dim and no dt: its title used to raise KeyError('ic')."""
    ds = _cube().drop_vars("x0")
    ds.attrs.update(method="theory")
    density.plot_cube(ds, "unused.png")
    assert "theory" in figs[0].get_suptitle() and "ICs" not in figs[0].get_suptitle()
