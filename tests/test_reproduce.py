"""`legjax reproduce --quick` regenerates every panel of the paper (issue 7)."""

from conftest import TINY_QUICK_CHART

from legjax import cli, reproduce


def test_reproduce_quick_writes_every_panel(tmp_path, capsys, monkeypatch):
    """Catches a panel not written (or not a PNG), a timing line missing or out of order,
    and a chart row store left behind."""
    monkeypatch.setattr(reproduce, "QUICK_CHART", TINY_QUICK_CHART)
    monkeypatch.setattr(reproduce, "QUICK_CHART_M3", TINY_QUICK_CHART)
    out = tmp_path / "repro"
    assert cli.main(["reproduce", "--quick", "-o", str(out), "-q"]) == 0
    names = reproduce.expected_files()
    assert len(names) == 24
    for name in names:
        png = out / name
        assert png.is_file(), name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 8000, name
    timings = (out / "timings.txt").read_text().splitlines()
    assert [line.split("\t")[0] for line in timings] == [n for n, _ in reproduce.panels(True)]
    assert "wrote 24 panels" in capsys.readouterr().out
    assert list(out.glob(".chart-*")) == []  # the charts' row stores go once the run is done
