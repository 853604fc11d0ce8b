"""``legjax info`` prints each cube's own status flags (issue 15)."""

import numpy as np
import xarray as xr

from legjax import cli
from legjax.theory import chart


def test_info_uses_the_files_flag_meanings(tmp_path, capsys):
    """A chart's status 3 is "none" (``legjax.theory.chart.STATUS``), not a sweep's
    "non_finite": the bug printed every file's statuses with the sweep's names. Expected
    counts: the synthetic array's own (two 3s, one 0, one 4)."""
    st = xr.DataArray(np.array([[3, 3], [0, 4]], "i1"), dims=("vbar", "alpha"),
                      attrs={"flag_values": np.arange(5, dtype="i1"),
                             "flag_meanings": " ".join(chart.STATUS)})  # fmt: skip
    ds = xr.Dataset({"status": st}, coords={"vbar": [0.5, 0.9], "alpha": [-1.0, -0.5]},
                    attrs={"kind": "chart"})  # fmt: skip
    path = tmp_path / "chart.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    assert cli.main(["info", str(path)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("status:"))
    assert line == "status: finite 1, limit 0, periodic 0, none 2, chatter 1"
