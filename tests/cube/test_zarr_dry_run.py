"""``legjax sweep --dry-run`` on a zarr store part way says what the sweep would do with it,
as the sweep decides it (``ZarrSweepStore``: resume the same build's, refuse another's)."""

import tomllib

from conftest import pair_sweep_toml

from legjax import _version, cli, config
from legjax.cube import zarrstore


def test_dry_run_says_a_store_of_another_build_would_be_refused(tmp_path, monkeypatch, capsys):
    """Bug caught: a part-way zarr store that another legjax build started was announced
    as "the sweep would resume it" while the sweep itself refuses it (store.check_build).
    The reference: the same store under its own build (resumed) and under another."""
    text = pair_sweep_toml()
    cfg = config.from_dict(tomllib.loads(text))
    p, out = tmp_path / "s.toml", tmp_path / "s.zarr"
    p.write_text(text)
    monkeypatch.setattr(_version, "build_id", lambda: "aaaa")
    zarrstore.ZarrSweepStore(out, cfg, cfg.n_runs, cfg.chunk_size).create()
    capsys.readouterr()
    assert cli.main(["sweep", str(p), "-o", str(out), "--dry-run"]) == 0
    assert "the sweep would resume it" in capsys.readouterr().out
    monkeypatch.setattr(_version, "build_id", lambda: "bbbb")
    assert cli.main(["sweep", str(p), "-o", str(out), "--dry-run"]) == 0
    said = capsys.readouterr().out
    assert "from another legjax build: the sweep would be refused" in said, said
    assert "would resume" not in said
