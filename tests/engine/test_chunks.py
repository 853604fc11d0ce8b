"""Balanced chunks (``simulate.balanced_chunk``): as many chunks as the configured size gives,
each as small as possible, so the padding of the last one is not computed for nothing."""

from typing import NamedTuple

import jax
import numpy as np

from legjax.engine import simulate


class _Out(NamedTuple):
    v: np.ndarray


def test_balanced_chunk_closed_form():
    """ceil(runs / ceil(runs / chunk)), worked by hand: the Fig. 4B grid's 20,000 runs in
    chunks of 16,384 become 2 x 10,000 (were 2 x 16,384 with the padding)."""
    assert simulate.balanced_chunk(20_000, 16_384) == 10_000
    assert simulate.balanced_chunk(16_384, 16_384) == 16_384
    assert simulate.balanced_chunk(16_385, 16_384) == 8_193
    assert simulate.balanced_chunk(7, 16_384) == 7
    assert simulate.balanced_chunk(10, 3) == 3  # 4 chunks of at most 3 either way


def test_map_chunks_pads_only_to_the_balanced_size():
    """A spy sees each chunk's padded size: 10 runs in chunks of 8 are 2 chunks of 5 rows
    (6 with the padding to a multiple of the devices), not 2 of 8; the rows come back in
    order. Catches padding every chunk to ``chunk_size`` again."""
    sizes = []

    def spy(a):
        sizes.append(a.shape[0])
        return _Out(np.asarray(a) * 2)

    out = simulate.map_chunks(spy, (np.arange(10.0),), chunk_size=8)
    ndev = len(jax.local_devices())
    assert sizes == [-(-5 // ndev) * ndev] * 2
    np.testing.assert_array_equal(out["v"], 2 * np.arange(10.0))


def test_a_cli_sweep_stores_balanced_chunks(tmp_path):
    """Bug: ``legjax sweep`` kept a store at the configured chunk size, so its last chunk was
    padded to it (20 runs in chunks of 16: 32 lanes). Expected by hand: 2 x 10, as
    ``balanced_chunk``'s closed form gives, in the manifest and in the dry-run plan."""
    import json

    from legjax import cli

    cfg = tmp_path / "q.toml"
    cfg.write_text(
        '[sweep]\nvbar = [0.5, 0.9]\nalpha = [-0.6]\nic = { num = 10, start = ["retraction"] }\n'
        "[integrate]\ntransient = 0.0\nwindow = 10.0\n[run]\nchunk_size = 16\n"
    )
    out = tmp_path / "q.nc"
    assert cli.main(["sweep", str(cfg), "-o", str(out), "--keep-chunks", "-q"]) == 0
    manifest = json.loads((tmp_path / "q.nc.parts" / "manifest.json").read_text())
    assert (manifest["n_runs"], manifest["chunk_size"]) == (20, 10)
