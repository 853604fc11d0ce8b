"""The side-by-side comparison figure of two cubes (Fig. 4 B1 | B2 style): the slice is
picked and checked by ``legjax.cube.compare``, drawn by ``legjax.plot.density``."""

from __future__ import annotations

import os
from pathlib import Path

import xarray as xr

from legjax.cube.compare import _key, align, distances, is_network
from legjax.cube.io import CubeError
from legjax.plot.density import plot_comparison


def plot_side_by_side(
    a: xr.Dataset,
    b: xr.Dataset,
    out: str | os.PathLike,
    start: str | None = None,
    alpha: float | None = None,
    leg: str | None = None,
) -> Path:
    """Write a PNG like the paper's Fig. 4 B1 | B2: the densities of ``a`` and ``b`` at one
    (start, alpha) of pair cubes, or one (alpha, leg) of network cubes, vbar across and phi up,
    and a thin panel of W1 against vbar.

    ``start`` (pairs), ``leg`` (networks) and ``alpha`` default to the first common ones; an
    ``alpha`` is matched to 12 decimals. A ``start`` for network cubes or a ``leg`` for pair
    cubes is a ``CubeError``.
    """
    a2, b2 = align(a, b)
    if is_network(a2):
        if start is not None:
            raise CubeError(f"network cubes have no start (got start {start!r}); pick a leg")
        legs = [str(v) for v in a2["leg"].values]
        leg = legs[0] if leg is None else str(leg)
        if leg not in legs:
            raise CubeError(f"leg {leg!r} is not common to both cubes (common: {legs})")
    else:
        if leg is not None:
            raise CubeError(f"pair cubes have no leg (got leg {leg!r})")
        start = str(a2["start"].values[0]) if start is None else start
        if start not in [str(s) for s in a2["start"].values]:
            raise CubeError(f"start {start!r} is not common to both cubes")
    if alpha is None:
        alpha = float(a2["alpha"].values[0])
    hit = [v for v in a2["alpha"].values if _key(v) == _key(alpha)]
    if not hit:
        raise CubeError(f"alpha {alpha:g} is not common to both cubes")
    return plot_comparison(a2, b2, distances(a, b), out, start=start, alpha=hit[0], leg=leg)
