"""Bad chart configs and ``--set`` values: one line naming the input, exit 2, nothing
computed (``legjax chart``, as ``legjax sweep`` refuses the same inputs)."""

from pathlib import Path

import pytest

from legjax import cli
from legjax.theory import chart

ROOT = Path(__file__).parent.parent.parent
SMALL = ["--set", "chart.vbar=[0.5]", "--set", "chart.alpha=[-0.5]", "--set", "chart.nx=11"]


def _chart(tmp_path, capsys, config, *sets):
    out = tmp_path / "c.nc"
    rc = cli.main(["chart", str(config), "-q", "-o", str(out), *SMALL, *sets])
    err = capsys.readouterr().err
    return rc, err, out


def test_binary_chart_config_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "bin.toml"
    cfg.write_bytes(b"\x00\x01\xff\xfe")  # not UTF-8: was a UnicodeDecodeError traceback
    rc, err, out = _chart(tmp_path, capsys, cfg)
    assert rc == 2 and not out.exists()
    assert err.count("\n") == 1 and "bin.toml" in err and "UTF-8" in err


@pytest.mark.parametrize("key", ["chart.nmax=100", "chart.foo=1", "foo.bar=1", "output.pth='x'"])
def test_unknown_set_key_is_refused_as_in_the_file(tmp_path, capsys, key):
    """A misspelt ``--set`` key was silently ignored (the chart computed without it)."""
    rc, err, out = _chart(tmp_path, capsys, ROOT / "configs/chart_m1.toml", "--set", key)
    assert rc == 2 and not out.exists()
    name = key.split("=")[0]
    assert err.count("\n") == 1 and "unknown" in err
    assert name.split(".")[-1] in err or f"[{name.split('.')[0]}]" in err


def test_nx_below_three_is_refused(tmp_path, capsys):
    """nx = 2 leaves no start position (linspace(IPEP, IAEP, nx) less its ends): the cells
    failed with a traceback; the validation said >= 2."""
    rc, err, out = _chart(tmp_path, capsys, ROOT / "configs/chart_m1.toml", "--set", "chart.nx=2")
    assert rc == 2 and not out.exists()
    assert err.count("\n") == 1 and "chart.nx" in err and ">= 3" in err
    # the smallest nx allowed has one start position per family and computes
    cfg = chart.load_chart_config(ROOT / "configs/chart_m1.toml", [*SMALL[1::2], "chart.nx=3"])
    assert cfg.nx == 3


def test_float_mechanism_reads_as_the_integer(tmp_path, capsys):
    """``chart.mechanism = 1.0`` passed ``in (1, 2, 3)`` and then crashed in every cell (a
    float indexed a list); it now reads as 1, as ``network.mechanism = 1.0`` does in a sweep:
    the chart equals that of ``chart.mechanism = 1``."""
    import xarray as xr

    cfg = ROOT / "configs/chart_m1.toml"
    outs = []
    for m in ("1.0", "1"):
        out = tmp_path / f"c{m}.nc"
        argv = ["chart", str(cfg), "-q", "-o", str(out), *SMALL, "--set", "chart.workers=1"]
        assert cli.main([*argv, "--set", f"chart.mechanism={m}"]) == 0
        outs.append(xr.load_dataset(out))
    assert outs[0].attrs["mechanism"] == 1
    for k in ("iterations", "status", "pieces_first", "signature", "compression"):
        assert outs[0][k].equals(outs[1][k]), k
