"""``legjax reproduce --gallery`` writes exactly the images the README shows (issue 15), so
the gallery is always drawn by the current code."""

import re
from pathlib import Path

from conftest import TINY_QUICK_CHART

from legjax import cli, reproduce

README = Path(__file__).resolve().parent.parent / "README.md"


def _readme_images() -> list[str]:
    """Every docs/img/ image the README embeds, in order (read from the README itself)."""
    return re.findall(r"!\[[^\]]*\]\(docs/img/([^)]+)\)", README.read_text())


def test_gallery_writes_every_readme_image_and_nothing_else(tmp_path, capsys, monkeypatch):
    """Catches a README image no builder draws (a stale picture in docs/img/) and a builder
    that writes stray files into the gallery; -o keeps the repository untouched."""
    shown = _readme_images()
    assert shown and list(reproduce.GALLERY) == shown
    before = {p.name: p.stat().st_mtime_ns for p in reproduce.DOCS_IMG.glob("*")}
    out = tmp_path / "img"
    monkeypatch.setattr(reproduce, "QUICK_CHART", TINY_QUICK_CHART)  # the images, not cells
    assert cli.main(["reproduce", "--gallery", "--quick", "-q", "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(shown)
    for name in shown:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert {p.name: p.stat().st_mtime_ns for p in reproduce.DOCS_IMG.glob("*")} == before
    assert f"wrote {len(shown)} gallery images" in capsys.readouterr().out
